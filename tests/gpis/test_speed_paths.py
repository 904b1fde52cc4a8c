"""The rope's speed options (GPISConfig.mean_precision / screen / local_points / fit_subset and
var="local") keep every decision of the exact dense float64 posterior."""

from __future__ import annotations

import math

import pytest
import torch

from online_gpis.gpis.mll import exact_mll_loss
from online_gpis.gpis.model import GPIS, GPISConfig, _HyperGP
from online_gpis.gpis.prior import VoxelGridPrior

FAST = dict(mean_precision="float32", screen="bounds", local_points=24, local_block=16)


def _problem(seed: int = 0, n: int = 300, m: int = 6000):
    """Points along a few paths near a box (labels 1 visited, ratio-like elsewhere, <= 0 at the
    box), a voxel prior of the box (-1 inside, +1 free), queries scattered around the data."""
    g = torch.Generator().manual_seed(seed)
    t = torch.rand(n, generator=g, dtype=torch.float64)
    x = torch.stack([0.4 * t - 0.2, 0.1 * torch.sin(9 * t), 0.05 + 0.1 * t], -1)
    x = x + 0.01 * torch.randn(n, 3, generator=g, dtype=torch.float64)
    sdf = (x - torch.tensor([0.0, 0.0, 0.16], dtype=torch.float64)).abs().sub(0.05).max(-1).values
    noise = torch.randn(n, generator=g, dtype=torch.float64).abs()
    y = torch.minimum(1 - 0.3 * noise, (sdf / 0.02).clamp(-1, 1))
    y[::2] = 1.0
    cloud = torch.cartesian_prod(*[torch.linspace(-0.05, 0.05, 11, dtype=torch.float64)] * 3)
    cloud = cloud + torch.tensor([0.0, 0.0, 0.16], dtype=torch.float64)
    prior = VoxelGridPrior.from_point_cloud(cloud, 0.02, bounds=((-0.4, -0.4, -0.2), (0.4, 0.4, 0.4)))
    q = x[torch.randint(0, n, (m,), generator=g)] + 0.04 * torch.randn(m, 3, generator=g, dtype=torch.float64)
    return x, y, prior, q


def _pair(nu: float, zeta: float, x, y, prior, **fast):
    out = []
    for extra in ({}, fast):
        g = GPIS(GPISConfig(nu=nu, zeta=zeta, prior="voxel", fit_steps=0, **extra), prior=prior)
        g.add(x, y)
        g.set_hyperparameters(0.05, 0.6, 5e-4)
        out.append(g)
    return out


@pytest.mark.parametrize("nu", [0.5, 1.5, 2.5])
@pytest.mark.parametrize("zeta", [0.75, 0.95])
def test_screen_decisions_equal_the_dense_float64_ones(nu: float, zeta: float) -> None:
    x, y, prior, q = _problem()
    ref, fast = _pair(nu, zeta, x, y, prior, **FAST)
    exact = ref.posterior(q, var="all")  # dense float64, exact variance everywhere
    got = fast.posterior(q, var="screen")
    # J_c: the same rollout points fire
    assert torch.equal(got.upper <= 0, exact.upper <= 0)
    assert (exact.upper <= 0).any() and not (exact.upper <= 0).all()
    # the float32 rows are where the bound proves mu > 0; their error is within the bound (the
    # float64 rows differ from the dense path's by rounding: ~1e-12 between the matmul-form
    # distances there and the coordinate-wise ones of the compiled kernel)
    assert (got.mean - exact.mean).abs().le(got.mean_err + 1e-10).all()
    assert (got.mean_err > 0).any()
    # near the threshold (a candidate whose decision depends on its variance): float64
    near = (exact.mean <= 0.0) & (exact.mean + fast.z * math.sqrt(fast.outputscale) > 0)
    assert near.any() and (got.mean_err[near] == 0).all()
    assert (got.mean - exact.mean)[got.mean_err == 0].abs().max() <= 1e-6
    # exact variances where solved; upper bounds elsewhere
    ex = got.var_exact
    torch.testing.assert_close(got.var[ex], exact.var[ex], rtol=1e-9, atol=1e-12)
    assert (got.var >= exact.var * (1 - 1e-9)).all()
    assert ex.sum() < (exact.mean <= 0).sum()  # the bounds decided some candidates
    # O: the training points with mu + Z sigma <= 0, with their gradients
    (o_r, og_r), (o_f, og_f) = ref.obstacle_set(), fast.obstacle_set()
    assert torch.equal(o_r, o_f) and o_r.shape[0] > 0
    torch.testing.assert_close(og_f, og_r, rtol=0, atol=1e-12)


def test_float64_mean_with_bounds_screen_alone() -> None:
    x, y, prior, q = _problem(seed=1)
    ref, fast = _pair(0.5, 0.75, x, y, prior, screen="bounds", local_points=24)
    exact, got = ref.posterior(q, var="all"), fast.posterior(q, var="screen")
    assert torch.equal(got.upper <= 0, exact.upper <= 0)
    torch.testing.assert_close(got.mean, exact.mean, rtol=0, atol=1e-12)
    assert got.mean_err is None


@pytest.mark.parametrize("nu", [0.5, 1.5])
def test_local_variance_is_an_upper_bound_and_exact_with_all_points(nu: float) -> None:
    x, y, prior, q = _problem(seed=2, n=200, m=2000)
    ref, loc = _pair(nu, 0.75, x, y, prior, local_points=16, local_block=32)
    exact = ref.posterior(q, var="all").var
    got = loc.posterior(q, var="local")
    assert (got.var >= exact * (1 - 1e-9) - 1e-15).all()
    assert ((got.var - exact) / exact).median() < 0.1
    assert torch.equal(got.upper <= 0, ref.posterior(q, var="all").upper <= 0)
    torch.testing.assert_close(got.var[got.var_exact], exact[got.var_exact], rtol=1e-9, atol=1e-12)
    # conditioning on every training point is the exact posterior
    _, full = _pair(nu, 0.75, x, y, prior, local_points=10_000, local_block=32)
    # (nu = 0.5 keeps ~1e-7 relative near data points: the sqrt of the rounding in a^2)
    torch.testing.assert_close(full.posterior(q, var="local").var, exact, rtol=1e-6, atol=1e-10)


def test_local_mode_keeps_shapes_dtypes_and_empty_model() -> None:
    x, y, prior, q = _problem(seed=3, n=80, m=300)
    _, g = _pair(1.5, 0.75, x, y, prior, **FAST)
    post = g.posterior(q.reshape(10, 30, 3).float(), var="local")
    assert post.mean.shape == (10, 30) and post.var.dtype == torch.float32
    assert post.var_exact.shape == (10, 30)
    empty = GPIS(GPISConfig(prior_value=1.0, **FAST))
    e = empty.posterior(q[:5], var="local")
    assert torch.allclose(e.var, torch.full((5,), empty.outputscale, dtype=torch.float64))
    assert e.var_exact.all()


def test_defaults_take_the_dense_path() -> None:
    """With the default options a screened query is the dense float64 one: the mean in float64
    (no error bound), the variance solved exactly at every candidate mu <= max(-Z, 0) sigma_max
    and nowhere else; screen="bounds" (an opt-in speed path) leaves some candidates unsolved."""
    x, y, prior, q = _problem(seed=5, n=200, m=2000)
    g = GPIS(GPISConfig(prior="voxel", fit_steps=0), prior=prior)
    g.add(x, y)
    g.set_hyperparameters(0.05, 0.6, 5e-4)
    exact, got = g.posterior(q, var="all"), g.posterior(q, var="screen")
    assert got.mean_err is None and torch.equal(got.mean, exact.mean)
    cand = exact.mean <= max(-g.z, 0.0) * math.sqrt(g.outputscale)
    assert cand.any() and not cand.all()
    assert torch.equal(got.var_exact, cand)
    torch.testing.assert_close(got.var[cand], exact.var[cand], rtol=1e-9, atol=1e-12)
    assert (got.var[~cand] == g.outputscale).all()  # the prior variance elsewhere
    _, bounds = _pair(1.5, GPISConfig().zeta, x, y, prior, screen="bounds", local_points=24)
    assert bounds.posterior(q, var="screen").var_exact.sum() < cand.sum()
    with pytest.raises(Exception, match="mean_precision"):
        GPISConfig(mean_precision="float16")  # type: ignore[arg-type]
    with pytest.raises(Exception, match="screen"):
        GPISConfig(screen="none")  # type: ignore[arg-type]


def test_fit_subset_gradient_error_and_determinism() -> None:
    """The subset refit's gradient approximates the full one (measured: the error is reported
    in docs/gpis.md at N = 3,000); fit_subset >= N is the full refit, bit for bit."""
    x, y, prior, _ = _problem(seed=4, n=1200)
    cfg = GPISConfig(nu=0.5, prior="voxel", lengthscale_init=0.05, outputscale_init=0.6, noise_init=5e-4)
    res = y - prior(x)
    # private _HyperGP: the refit's own model, the only handle on its loss gradient (no public API)
    model = _HyperGP(x, res, cfg).double()
    model.train()
    params = list(model.parameters())
    full = torch.cat([t.reshape(-1) for t in torch.autograd.grad(exact_mll_loss(model, x, res), params)])
    gen = torch.Generator().manual_seed(0)
    cos = []
    for _ in range(5):
        sub = torch.randperm(1200, generator=gen)[:600]
        gs = torch.autograd.grad(exact_mll_loss(model, x[sub], res[sub]), params)
        gs = torch.cat([t.reshape(-1) for t in gs])
        cos.append(float(gs @ full / (gs.norm() * full.norm())))
    assert min(cos) > 0.8, cos
    runs = []
    for subset in (0, 5000, 600, 600):
        g = GPIS(GPISConfig(nu=0.5, prior="voxel", fit_steps=3, fit_subset=subset), prior=prior)
        g.add(x, y)
        g.fit()
        runs.append((g.lengthscale, g.outputscale, g.noise))
    assert runs[0] == runs[1]  # a subset as large as the data is the full refit
    assert runs[2] == runs[3]  # seeded: the same subsets, the same refit
    assert all(math.isclose(a, b, rel_tol=0.2) for a, b in zip(runs[0], runs[2], strict=True))
