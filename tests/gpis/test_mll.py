"""The closed-form refit loss equals GPyTorch's ExactMarginalLogLikelihood, value and gradient."""

from __future__ import annotations

import gpytorch
import pytest
import torch

from online_gpis.gpis.mll import GaussianNLL, exact_mll_loss
from online_gpis.gpis.model import GPIS, GPISConfig


def _data(n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 3, generator=g, dtype=torch.float64) * 0.3
    y = torch.tanh((x.norm(dim=-1) - 0.2) / 0.05) + 0.01 * torch.randn(n, generator=g, dtype=torch.float64)
    return x, y


class _ZeroMeanGP(gpytorch.models.ExactGP):
    """The model exact_mll_loss is documented for: zero mean, a scaled Matern kernel and a
    Gaussian likelihood, its hyperparameters bounded as the GPIS's refit bounds them."""

    def __init__(self, x: torch.Tensor, y: torch.Tensor, nu: float) -> None:
        bounds = gpytorch.constraints.Interval
        super().__init__(x, y, gpytorch.likelihoods.GaussianLikelihood(noise_constraint=bounds(1e-6, 0.1)))
        self.mean_module = gpytorch.means.ZeroMean()
        base = gpytorch.kernels.MaternKernel(nu=nu, lengthscale_constraint=bounds(5e-3, 1.0))
        self.covar_module = gpytorch.kernels.ScaleKernel(base, outputscale_constraint=bounds(0.01, 10.0))
        self.covar_module.base_kernel.lengthscale = 0.07
        self.covar_module.outputscale = 0.8
        self.likelihood.noise = 2e-3

    def forward(self, x: torch.Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


def _grads(loss: torch.Tensor, model: torch.nn.Module) -> list[torch.Tensor]:
    return list(torch.autograd.grad(loss, [p for p in model.parameters()]))


@pytest.mark.parametrize("nu", [0.5, 1.5, 2.5])
def test_loss_and_gradient_equal_gpytorch(nu: float) -> None:
    x, y = _data(60)
    model = _ZeroMeanGP(x, y, nu).double()
    model.train()
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
    with gpytorch.settings.max_cholesky_size(1 << 30):
        ref = -mll(model(x), y)
    ours = exact_mll_loss(model, x, y)
    torch.testing.assert_close(ours, ref, rtol=1e-10, atol=0.0)
    with gpytorch.settings.max_cholesky_size(1 << 30):
        g_ref = _grads(-mll(model(x), y), model)
    g_ours = _grads(exact_mll_loss(model, x, y), model)
    assert len(g_ref) == 3
    for a, b in zip(g_ours, g_ref, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("noise_shape", [(), (1,), (1, 1)])
def test_gradient_matches_finite_differences(noise_shape: tuple[int, ...]) -> None:
    """In K, the noise (a 0-d or one-element tensor) and y."""
    g = torch.Generator().manual_seed(1)
    a = torch.randn(6, 6, generator=g, dtype=torch.float64)
    k = a @ a.T + 6 * torch.eye(6, dtype=torch.float64)
    y = torch.randn(6, generator=g, dtype=torch.float64)
    noise = torch.full(noise_shape, 0.3, dtype=torch.float64)
    assert torch.autograd.gradcheck(
        lambda m, s, t: GaussianNLL.apply(0.5 * (m + m.T), s, t),
        (k.requires_grad_(), noise.requires_grad_(), y.requires_grad_()),
    )


def test_second_derivatives_are_refused_not_wrong() -> None:
    x, y = _data(20)
    k = torch.exp(-torch.cdist(x, x) / 0.1).requires_grad_()
    noise = torch.tensor(1e-2, dtype=torch.float64, requires_grad=True)
    (gk,) = torch.autograd.grad(GaussianNLL.apply(k, noise, y), [k], create_graph=True)
    with pytest.raises(RuntimeError, match="once_differentiable|does not require grad"):
        torch.autograd.grad(gk.sum(), [noise])


def test_refit_paths_agree_step_by_step() -> None:
    """Both backends give the same hyperparameters after the same Adam steps."""
    x, y = _data(80, seed=2)
    fitted = []
    for backend in ("closed_form", "gpytorch"):
        gp = GPIS(GPISConfig(fit_steps=5, fit_backend=backend))
        gp.add(x, y)
        gp.fit()
        gp.add(x[:5] + 0.01, y[:5])
        gp.fit()
        fitted.append((gp.lengthscale, gp.outputscale, gp.noise, gp.last_loss))
    torch.testing.assert_close(torch.tensor(fitted[0]), torch.tensor(fitted[1]), rtol=1e-7, atol=0.0)
    assert fitted[0][0] != GPISConfig().lengthscale_init


def test_unknown_backend_is_rejected() -> None:
    with pytest.raises(ValueError, match="fit_backend"):
        GPISConfig(fit_backend="cg")  # type: ignore[arg-type]


def test_singular_kernel_gets_jitter_not_a_crash() -> None:
    k = torch.ones(5, 5, dtype=torch.float64, requires_grad=True)  # rank 1: duplicated points
    noise = torch.tensor(0.0, dtype=torch.float64, requires_grad=True)
    y = torch.linspace(-1.0, 1.0, 5, dtype=torch.float64)
    nll = GaussianNLL.apply(k, noise, y)
    nll.backward()
    assert torch.isfinite(nll) and torch.isfinite(k.grad).all() and torch.isfinite(noise.grad)
