"""The fused (unit-form) Matern path against the plain one and against autograd."""

from __future__ import annotations

import math

import pytest
import torch

from online_gpis.gpis.kernels import aug_query, aug_train, grad_const, matern, matern_unit, sq_dist


@pytest.mark.parametrize("nu", [0.5, 1.5, 2.5])
def test_unit_kernel_and_gradient_match_plain_matern_and_autograd(nu):
    g = torch.Generator().manual_seed(1)
    q = torch.rand(7, 3, generator=g, dtype=torch.float64)
    x = torch.rand(11, 3, generator=g, dtype=torch.float64)
    x[0] = q[0]  # a coincident pair (r = 0)
    ls, s2 = 0.3, 0.7
    scale = math.sqrt(2 * nu) / ls
    a2 = aug_query(q, scale) @ aug_train(x, scale).T
    assert torch.allclose(a2.clamp_min(0), sq_dist(q, x) * scale**2, atol=1e-12)
    ku, h = matern_unit(a2, nu, grad=True)
    k_ref, c_ref = matern(sq_dist(q, x), nu, ls, s2, grad=True)
    assert torch.allclose(s2 * ku, k_ref, atol=1e-14)
    assert torch.allclose(s2 * grad_const(nu) / ls**2 * h, c_ref, atol=1e-12)
    # dk/dq by autograd (away from r = 0, where nu = 0.5 is not differentiable)
    qq = q[1:].clone().requires_grad_(True)
    a = math.sqrt(2 * nu) * (qq - x[3]).norm(dim=-1) / ls
    poly = {0.5: 1.0, 1.5: 1.0 + a, 2.5: 1.0 + a + a * a / 3.0}[nu]
    (dq,) = torch.autograd.grad((s2 * poly * torch.exp(-a)).sum(), qq)
    fused = -(s2 * grad_const(nu) / ls**2) * h[1:, 3:4] * (q[1:] - x[3])
    assert torch.allclose(fused, dq, atol=1e-10)
