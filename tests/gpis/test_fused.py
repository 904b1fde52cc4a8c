"""The compiled one-pass kernel sums (gpis/fused.py): values against float64 references, the
row split across threads, input errors, the switch-off, and the GPIS's decisions with and
without it."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

from online_gpis.gpis import fused
from online_gpis.gpis.model import GPIS, GPISConfig

needs_fused = pytest.mark.skipif(
    not fused.available(), reason=f"no compiled kernel: {fused.unavailable_reason()}"
)


def _ref(q: torch.Tensor, x: torch.Tensor, w: torch.Tensor, nu: float) -> tuple[torch.Tensor, torch.Tensor]:
    a = torch.cdist(q.double(), x.double())
    e = torch.exp(-a)
    k = {0.5: e, 1.5: (1 + a) * e, 2.5: (1 + a + a * a / 3) * e}[nu]
    return k @ w.double().T, k @ w.double().abs().T


@needs_fused
@pytest.mark.parametrize("nu", [0.5, 1.5, 2.5])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("c", [1, 2])
@pytest.mark.parametrize("threads", [1, 3])
def test_kernel_sums_match_float64(nu: float, dtype: torch.dtype, c: int, threads: int) -> None:
    g = torch.Generator().manual_seed(1)
    m, n = 1001, 333  # m not a multiple of the thread split, n not of the vector width
    q = (torch.randn(m, 3, generator=g, dtype=torch.float64) * 2).to(dtype)
    x = (torch.randn(n, 3, generator=g, dtype=torch.float64) * 2).to(dtype)
    w = torch.randn(c, n, generator=g, dtype=torch.float64).to(dtype)
    got = fused.kernel_sums(q, x.T.contiguous(), w, nu, threads=threads)
    ref, mag = _ref(q, x, w, nu)
    assert got.shape == (m, c) and got.dtype == dtype
    u = 2.0**-24 if dtype == torch.float32 else 2.0**-53
    # within a few hundred u of the sum of |terms| (the error bound's form), far inside n u
    assert ((got.double() - ref).abs() <= 200 * u * mag + 1e-300).all()


@needs_fused
def test_kernel_sums_threads_give_the_same_rows() -> None:
    g = torch.Generator().manual_seed(2)
    q, x, w = (
        torch.randn(5000, 3, generator=g),
        torch.randn(700, 3, generator=g),
        torch.randn(2, 700, generator=g),
    )
    one = fused.kernel_sums(q, x.T.contiguous(), w, 1.5, threads=1)
    two = fused.kernel_sums(q, x.T.contiguous(), w, 1.5, threads=2)
    assert torch.equal(one, two)  # each row is summed by one thread in the same order


@needs_fused
def test_kernel_sums_reject_bad_input() -> None:
    q, xt, w = torch.zeros(4, 3), torch.zeros(3, 5), torch.zeros(2, 5)
    with pytest.raises(ValueError, match="nu must be"):
        fused.kernel_sums(q, xt, w, 1.0)
    with pytest.raises(ValueError, match="one dtype"):
        fused.kernel_sums(q.double(), xt, w, 0.5)
    with pytest.raises(ValueError, match="expected q"):
        fused.kernel_sums(q, xt.T, w, 0.5)
    with pytest.raises(ValueError, match="expected q"):
        fused.kernel_sums(q, xt, torch.zeros(3, 5), 0.5)


def test_switch_off_and_denormals() -> None:
    """ONLINE_GPIS_FUSED=0 gives a reason and the GPIS falls back; loading the library does not
    flush float denormals to zero for the process (no -ffast-math at link time)."""
    code = (
        "import torch; from online_gpis.gpis import fused; "
        "print(fused.available(), fused.unavailable_reason()); "
        "print(float(torch.tensor(1e-40, dtype=torch.float32) * 1.0) > 0)"
    )
    env = {**os.environ, "ONLINE_GPIS_FUSED": "0"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.splitlines()[0] == "False switched off by ONLINE_GPIS_FUSED=0"
    if fused.available():
        assert float(torch.tensor(1e-40, dtype=torch.float32) * 1.0) > 0


@needs_fused
@pytest.mark.parametrize("nu", [0.5, 2.5])
def test_gpis_decisions_equal_with_and_without_the_compiled_kernel(nu: float) -> None:
    g = torch.Generator().manual_seed(3)
    x = torch.rand(400, 3, generator=g, dtype=torch.float64) * 0.3
    y = torch.where(x[:, 2] < 0.1, -0.5, 1.0) + 0.05 * torch.randn(400, generator=g, dtype=torch.float64)
    q = torch.rand(20_000, 3, generator=g, dtype=torch.float64) * 0.36 - 0.03
    fast = dict(nu=nu, zeta=0.75, fit_steps=0, mean_precision="float32", screen="bounds", local_points=24)
    posts = []
    for on in (True, False):
        gp = GPIS(GPISConfig(**fast, fused_kernels=on))
        gp.add(x, y)
        gp.set_hyperparameters(0.05, 0.6, 1e-3)
        posts.append(gp.posterior(q, var="screen"))
    a, b = posts
    assert torch.equal(a.upper <= 0, b.upper <= 0) and (a.upper <= 0).any()
    both64 = (a.mean_err == 0) & (b.mean_err == 0)
    assert both64.any() and (a.mean - b.mean)[both64].abs().max() <= 1e-10
    assert ((a.mean - b.mean).abs() <= a.mean_err + b.mean_err + 1e-10).all()


# ----------------------------------------------------------------------------- float64 kernel rows


def _direct(q: torch.Tensor, x: torch.Tensor, nu: float) -> torch.Tensor:
    """k_u from coordinate-wise differences (no matmul form), in float64."""
    a = ((q[:, None, :] - x[None, :, :]) ** 2).sum(-1).sqrt()
    e = torch.exp(-a)
    return {0.5: e, 1.5: (1 + a) * e, 2.5: (1 + a + a * a / 3) * e}[nu]


@needs_fused
@pytest.mark.parametrize("nu", [0.5, 1.5, 2.5])
@pytest.mark.parametrize("threads", [1, 3])
def test_kernel_rows_match_the_direct_float64_kernel(nu: float, threads: int) -> None:
    g = torch.Generator().manual_seed(4)
    q = torch.randn(301, 3, generator=g, dtype=torch.float64) * 2
    x = torch.randn(157, 3, generator=g, dtype=torch.float64) * 2
    got = fused.kernel_rows(q, x.T.contiguous(), nu, 0.7, threads=threads)
    assert got.shape == (301, 157) and got.dtype == torch.float64
    assert (got - 0.7 * _direct(q, x, nu)).abs().max() <= 1e-15


@needs_fused
def test_kernel_rows_gram_is_symmetric_with_the_outputscale_on_its_diagonal() -> None:
    g = torch.Generator().manual_seed(5)
    x = torch.rand(500, 3, generator=g, dtype=torch.float64)
    x[7] = x[3] + 1e-9  # near-duplicates, where the matmul form's distance is rounding noise
    k = fused.kernel_rows(x, x.T.contiguous(), 0.5, 0.45, threads=2)
    assert torch.equal(k, k.T) and torch.equal(k.diagonal(), torch.full((500,), 0.45, dtype=torch.float64))
    assert abs(float(k[3, 7]) - 0.45 * (1 - 3**0.5 * 1e-9)) <= 1e-15


@needs_fused
def test_kernel_rows_reject_bad_input() -> None:
    q, xt = torch.zeros(4, 3, dtype=torch.float64), torch.zeros(3, 5, dtype=torch.float64)
    with pytest.raises(ValueError, match="float64"):
        fused.kernel_rows(q.float(), xt, 0.5)
    with pytest.raises(ValueError, match="expected q"):
        fused.kernel_rows(q, xt.T, 0.5)
    with pytest.raises(ValueError, match="nu must be"):
        fused.kernel_rows(q, xt, 2.0)
    with pytest.raises(ValueError, match="outputscale"):
        fused.kernel_rows(q, xt, 0.5, float("nan"))


@needs_fused
@pytest.mark.parametrize("nu", [0.5, 1.5])
def test_gpis_compiled_kernel_rows_give_the_same_posterior(
    nu: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """kernel_rows="compiled" (K and the exact-variance rows from gpis/fused.py) and "matmul"
    give the same posterior to the matmul form's rounding, and the same J_c decisions."""
    calls: list[int] = []
    real = fused.kernel_rows

    def counted(q, *a, **k):
        calls.append(q.shape[0])
        return real(q, *a, **k)

    monkeypatch.setattr(fused, "kernel_rows", counted)
    g = torch.Generator().manual_seed(6)
    x = torch.rand(400, 3, generator=g, dtype=torch.float64) * 0.3
    y = torch.where(x[:, 2] < 0.1, -0.5, 1.0) + 0.05 * torch.randn(400, generator=g, dtype=torch.float64)
    q = torch.rand(20_000, 3, generator=g, dtype=torch.float64) * 0.36 - 0.03
    fast = dict(nu=nu, zeta=0.75, fit_steps=0, mean_precision="float32", screen="bounds", local_points=24)
    posts, exact = [], []
    for rows in ("compiled", "matmul"):
        gp = GPIS(GPISConfig(**fast, kernel_rows=rows))
        gp.add(x, y)
        gp.set_hyperparameters(0.05, 0.6, 1e-3)
        posts.append(gp.posterior(q, var="screen"))
        exact.append(gp.posterior(q[:2000], var="all"))
    a, b = posts
    # the compiled setting built K (400 rows) and the exact-variance rows through gpis/fused.py
    assert 400 in calls and sum(calls) > 400
    assert torch.equal(a.upper <= 0, b.upper <= 0) and (a.upper <= 0).any()
    assert a.var_exact.any() and torch.equal(a.var_exact, b.var_exact)
    both = a.var_exact & b.var_exact
    assert (a.var[both] - b.var[both]).abs().max() <= 1e-6 * 0.6
    ea, eb = exact
    assert (ea.mean - eb.mean).abs().max() <= 1e-6 and (ea.var - eb.var).abs().max() <= 1e-6 * 0.6
