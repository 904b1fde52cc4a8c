"""Matern kernels with analytic input gradients, for the GPIS's own batched posterior code.

GPyTorch's ``MaternKernel`` is used to *fit* the hyperparameters (see :mod:`online_gpis.gpis.model`);
these functions evaluate the same kernel, fused with its gradient, on query chunks without autograd.

With ``a = sqrt(2 nu) r / l`` and ``r = ||x - x'||``:

* nu = 0.5: ``k = s2 exp(-a)``
* nu = 1.5: ``k = s2 (1 + a) exp(-a)``
* nu = 2.5: ``k = s2 (1 + a + a^2 / 3) exp(-a)``

and ``dk/dx = -c(r) (x - x')`` with

* nu = 0.5: ``c = s2 exp(-a) / (l r)`` (undefined at r = 0, where it is set to 0)
* nu = 1.5: ``c = s2 (3 / l^2) exp(-a)``
* nu = 2.5: ``c = s2 (5 / (3 l^2)) (1 + a) exp(-a)``
"""

from __future__ import annotations

import math

import torch

SUPPORTED_NU = (0.5, 1.5, 2.5)


def check_nu(nu: float) -> float:
    if nu not in SUPPORTED_NU:
        raise ValueError(f"Matern nu must be one of {SUPPORTED_NU}, got {nu}")
    return nu


def sq_dist(x1: torch.Tensor, x2: torch.Tensor) -> torch.Tensor:
    """Squared distances (m, N) between x1 (m, 3) and x2 (N, 3).

    Uses the matmul form, which is exact enough in float64 (errors ~1e-16 |x|^2); callers keep
    float64 here because in float32 the form loses the small distances that matter at the surface.
    """
    d2 = (x1 * x1).sum(-1, keepdim=True) + (x2 * x2).sum(-1) - 2.0 * (x1 @ x2.T)
    return d2.clamp_min_(0.0)


def matern(
    d2: torch.Tensor, nu: float, lengthscale: float, outputscale: float, grad: bool = False
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Kernel values k (same shape as d2) and, if ``grad``, the gradient coefficient c.

    Args:
        d2: squared distances, any shape.
        nu: 0.5, 1.5 or 2.5.
        lengthscale, outputscale: the kernel hyperparameters (l, s2).
        grad: also return ``c`` with ``dk/dx = -c (x - x')``.
    """
    # in place where possible: these (m, N) passes are the query's memory traffic
    a = d2.sqrt().mul_(math.sqrt(2.0 * nu) / lengthscale)
    if nu == 0.5:
        r = a * (lengthscale / math.sqrt(2.0 * nu)) if grad else None
        e = a.neg_().exp_()
        k = e.mul(outputscale) if grad else e.mul_(outputscale)
        if not grad:
            return k, None
        c = torch.where(r > 0, e / (lengthscale * r.clamp_min(1e-300)), torch.zeros_like(r))
        return k, c.mul_(outputscale)
    e = torch.exp(-a)
    if nu == 1.5:
        k = a.add_(1.0).mul_(e).mul_(outputscale)
        if not grad:
            return k, None
        return k, e.mul_(3.0 * outputscale / lengthscale**2)
    if nu == 2.5:
        poly = a + 1.0
        k = a.mul_(a).div_(3.0).add_(poly).mul_(e).mul_(outputscale)
        if not grad:
            return k, None
        return k, poly.mul_(e).mul_(5.0 * outputscale / (3.0 * lengthscale**2))
    raise ValueError(f"Matern nu must be one of {SUPPORTED_NU}, got {nu}")


# ----------------------------------------------------------------------------- fused query path
# The posterior's hot loop works in "unit" form: inputs scaled by sqrt(2 nu) / l so that one
# small matmul gives a^2 directly, and the output scale and gradient constants folded into the
# weight vectors, so each (m, N) chunk sees ~7 elementwise passes instead of ~14.


_CUSP_A = 1e-5


def aug_train(x: torch.Tensor, scale: float) -> torch.Tensor:
    """Right factor (..., N, d + 2) of the squared distance: ``aug_query(q, s) @ aug_train(x, s)^T``
    equals ``|s (q - x)|^2`` (up to rounding; clamp at 0). x: (..., N, d); column d + 1 holds
    ``|s x|^2``."""
    xs = x * scale
    return torch.cat([-2.0 * xs, torch.ones_like(xs[..., :1]), (xs * xs).sum(-1, keepdim=True)], -1)


def aug_query(q: torch.Tensor, scale: float) -> torch.Tensor:
    """Left factor (..., m, d + 2) of the squared distance for queries q (..., m, d); column d
    holds ``|s q|^2``. See :func:`aug_train`."""
    qs = q * scale
    return torch.cat([qs, (qs * qs).sum(-1, keepdim=True), torch.ones_like(qs[..., :1])], -1)


def grad_const(nu: float) -> float:
    """The constant h0 in ``dk/dx = -(s2 / l^2) h0 h(a) (x - x')`` (see :func:`matern_unit`)."""
    return {0.5: 1.0, 1.5: 3.0, 2.5: 5.0 / 3.0}[check_nu(nu)]


def matern_unit(
    a2: torch.Tensor, nu: float, grad: bool = False
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Unit Matern kernel from scaled squared distances, consuming ``a2`` in place.

    Args:
        a2: (m, N) values of ``a^2 = 2 nu r^2 / l^2`` (overwritten).
        nu: 0.5, 1.5 or 2.5.
        grad: also return h.

    Returns:
        ``k_u`` with ``k = s2 k_u``, and (if grad) ``h`` with
        ``dk/dx = -(s2 / l^2) grad_const(nu) h (x - x')``:
        nu 0.5: ``k_u = e^-a``, ``h = e^-a / a`` (0 at a = 0);
        nu 1.5: ``k_u = (1 + a) e^-a``, ``h = e^-a``;
        nu 2.5: ``k_u = (1 + a + a^2 / 3) e^-a``, ``h = (1 + a) e^-a``.
    """
    a = a2.clamp_min_(0.0).sqrt_()
    e = a.neg().exp_()
    if nu == 0.5:
        # The gradient has a cusp at r = 0; below a = 1e-5 (r < 1e-5 l, where the matmul-form
        # distance is rounding noise: ~1.5e-8 |x - c| / l) it is set to 0 rather than divided by noise.
        h = torch.where(a > _CUSP_A, e / a.clamp_min(_CUSP_A), torch.zeros_like(a)) if grad else None
        return e, h
    if nu == 1.5:
        # k_u = a e + e, in the storage of a; e itself is h
        return a.mul_(e).add_(e), (e if grad else None)
    if nu == 2.5:
        h = (a + 1.0).mul_(e)
        k = a.mul_(a).mul_(e).div_(3.0).add_(h)
        return k, (h if grad else None)
    raise ValueError(f"Matern nu must be one of {SUPPORTED_NU}, got {nu}")
