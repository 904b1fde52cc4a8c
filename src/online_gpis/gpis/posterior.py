"""What a GPIS query returns (:class:`Posterior`) and the factor cache every query reads."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import torch

from online_gpis.gpis.kernels import aug_train, grad_const

VarMode = Literal["none", "screen", "fast", "all", "local"]
VAR_MODES = ("none", "screen", "fast", "all", "local")


@dataclass
class Posterior:
    """GPIS posterior at queries of shape (..., 3).

    Attributes:
        mean: (...) posterior mean (prior included).
        var: (...) latent posterior variance (no observation noise), or None.
        grad: (..., 3) gradient of the mean w.r.t. the query, or None.
        upper: (...) mu + Z sigma, or None.
        var_exact: (...) bool, where ``var`` is exact (all True unless var="screen", "fast"
            or "local"); elsewhere ``var`` is an upper bound of the exact variance (the prior
            variance or a local variance), except for var="fast"'s float32 solves.
        mean_err: (...) a bound on |mean - float64 mean| (0 where the mean is float64), or None
            (all float64).
    """

    mean: torch.Tensor
    var: torch.Tensor | None = None
    grad: torch.Tensor | None = None
    upper: torch.Tensor | None = None
    var_exact: torch.Tensor | None = None
    mean_err: torch.Tensor | None = None

    def reshaped(self, lead: torch.Size, dtype: torch.dtype) -> Posterior:
        """This posterior of flat (M,) queries with the leading shape ``lead``, floats in ``dtype``."""

        def f(t: torch.Tensor | None, tail: tuple[int, ...] = ()) -> torch.Tensor | None:
            return None if t is None else t.reshape(*lead, *tail).to(dtype)

        return Posterior(
            mean=f(self.mean), var=f(self.var), grad=f(self.grad, (3,)), upper=f(self.upper),
            var_exact=None if self.var_exact is None else self.var_exact.reshape(lead),
            mean_err=f(self.mean_err),
        )


@dataclass
class FactorCache:
    x: torch.Tensor  # (N, 3)
    chol: torch.Tensor  # (N, N) lower
    alpha: torch.Tensor  # (N,)
    #: L^T (upper, contiguous) in float32 for the "fast" solves, made on first use
    chol32: torch.Tensor | None
    nu: float
    lengthscale: float
    outputscale: float
    noise: float
    #: the diagonal actually added to s2 K_u (noise plus any jitter of the factorisation)
    diag: float = 0.0
    #: obstacle sets keyed by use_uncertainty, computed once per update
    obstacles: dict[bool, tuple[torch.Tensor, torch.Tensor]] = field(default_factory=dict)
    # --- the fused query path (see kernels.matern_unit), built once per factorisation
    #: sqrt(2 nu) / l: inputs in these units give a = scale r
    scale: float = 0.0
    #: (3,) centroid of the data: distances are taken from centred coordinates, which keeps the
    #: cancellation error of the matmul form (~1e-16 |x - c|^2 / l^2 in a^2) small far from the origin
    centre: torch.Tensor | None = None
    #: (N, 5) right factor of a^2 (kernels.aug_train)
    x_aug: torch.Tensor | None = None
    #: (N,) s2 alpha: mean = k_u @ alpha_s
    alpha_s: torch.Tensor | None = None
    #: (N, 4) (s2 h0 / l^2) [alpha (x - c), alpha]: G = h @ grad_op, grad = G[:, :3] - (q - c) G[:, 3]
    grad_op: torch.Tensor | None = None
    #: float32 operands of GPIS._residual32, made on first use: (3, N) scaled centred training
    #: coordinates, (N, 2) [s2 alpha, |s2 alpha|], the largest |coordinate|, ||s2 alpha||_1
    x32: torch.Tensor | None = None
    w32: torch.Tensor | None = None
    r32: float = 0.0
    alpha_l1: float = 0.0
    #: (3, N) float64 scaled centred training coordinates of the compiled mean recheck (_mean64)
    x64t: torch.Tensor | None = None

    def __post_init__(self) -> None:
        nu = self.nu
        self.scale = math.sqrt(2.0 * nu) / self.lengthscale
        self.centre = self.x.mean(0)
        xc = self.x - self.centre
        self.x_aug = aug_train(xc, self.scale)
        self.alpha_s = self.outputscale * self.alpha
        c = self.outputscale * grad_const(nu) / self.lengthscale**2
        self.grad_op = c * torch.cat([self.alpha[:, None] * xc, self.alpha[:, None]], -1)
