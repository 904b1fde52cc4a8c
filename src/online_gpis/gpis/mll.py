"""The exact Gaussian marginal likelihood with a closed-form gradient, for the per-step refit.

GPyTorch builds the kernel matrix (its ``MaternKernel``/``ScaleKernel``, constraints and
``GaussianLikelihood`` noise stay the model); this module replaces only the last link, the
negative log density of ``y ~ N(0, K)`` and its gradient with respect to ``K``.

Why by hand: ``ExactMarginalLogLikelihood`` on the Cholesky path differentiates *through* the
factorisation (torch's ``cholesky`` backward: two N x N triangular solves, ``tril`` copies and
a product per Adam step, plus linear_operator bookkeeping). The gradient has a closed form,

    d nll / dK = 0.5 (K^-1 - alpha alpha^T),   alpha = K^-1 y,

which costs one ``cholesky_inverse`` (N^3 / 3 multiply-adds after the factor). A refit of 3 Adam
steps plus the refactor, one thread: 31 against 47 ms at N = 440, 182 against 364 ms at
N = 1,000 (``benchmarks/bench_refit.py``). The value and the gradient equal GPyTorch's to
rounding (``tests/gpis/test_mll.py``), so the optimiser follows the same path;
``GPISConfig.fit_backend="gpytorch"`` keeps the library's own path selectable.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch.autograd.function import once_differentiable

#: jitter tried, in units of K's mean diagonal, when K is not numerically positive definite
#: (growing jitter in the spirit of GPyTorch's psd_safe_cholesky, whose steps are absolute; with
#: the noise bounded below it is almost never needed, and the backward treats it as a constant)
_JITTERS = (1e-10, 1e-8, 1e-6)


def _safe_cholesky(k: torch.Tensor) -> torch.Tensor:
    chol, info = torch.linalg.cholesky_ex(k)
    if int(info) == 0:
        return chol
    scale = float(k.diagonal().mean())
    for jitter in _JITTERS:
        chol, info = torch.linalg.cholesky_ex(
            k + (jitter * scale) * torch.eye(k.shape[-1], dtype=k.dtype, device=k.device)
        )
        if int(info) == 0:
            return chol
    raise RuntimeError("the kernel matrix of the refit is not positive definite even with jitter")


class GaussianNLL(torch.autograd.Function):
    """``-log N(y; 0, K + s_n^2 I)`` for one (N, N) kernel matrix ``K``, noise variance ``s_n^2``
    (a tensor of one element) and (N,) target ``y``; differentiable (once) in all three."""

    @staticmethod
    def forward(ctx: Any, k: torch.Tensor, noise: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        if noise.numel() != 1:
            raise ValueError(f"noise must hold one value, got shape {tuple(noise.shape)}")
        kn = k.clone()
        kn.diagonal().add_(noise.reshape(()))
        chol = _safe_cholesky(kn)
        alpha = torch.cholesky_solve(y.unsqueeze(-1), chol).squeeze(-1)  # (N,)
        n = y.shape[-1]
        nll = 0.5 * (y @ alpha) + chol.diagonal().log().sum() + 0.5 * n * math.log(2.0 * math.pi)
        ctx.save_for_backward(chol, alpha)
        ctx.noise_shape = noise.shape
        return nll

    @staticmethod
    @once_differentiable  # the closed form is a first derivative only
    def backward(
        ctx: Any, grad_out: torch.Tensor
    ) -> tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor | None]:
        chol, alpha = ctx.saved_tensors
        need_k, need_noise, need_y = ctx.needs_input_grad
        g_k = g_noise = g_y = None
        if need_k or need_noise:
            h = 0.5 * grad_out
            g = torch.cholesky_inverse(chol)  # K^-1, (N, N)
            g.addr_(alpha, alpha, beta=h, alpha=-h)  # 0.5 (K^-1 - alpha alpha^T), one pass
            g_noise = g.diagonal().sum().reshape(ctx.noise_shape) if need_noise else None
            g_k = g if need_k else None
        if need_y:
            g_y = grad_out * alpha  # d nll / dy = K^-1 y
        return g_k, g_noise, g_y


def exact_mll_loss(model: Any, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """The loss GPyTorch's ``-ExactMarginalLogLikelihood(lik, model)(model(x), y)`` returns
    (for a zero-mean ``ExactGP`` with a homoskedastic ``GaussianLikelihood`` and no priors),
    with the closed-form gradient.

    Args:
        model: a GPyTorch ``ExactGP`` with ``covar_module`` and ``likelihood.noise``.
        x: (N, d) training inputs; y: (N,) targets (the residual).

    Returns:
        () the negative log marginal likelihood divided by N.
    """
    k = model.covar_module(x).to_dense()  # (N, N), differentiable in the kernel hyperparameters
    return GaussianNLL.apply(k, model.likelihood.noise.reshape(()), y) / y.shape[-1]
