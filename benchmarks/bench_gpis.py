"""GPIS speed at the paper's scales, against the straightforward GPyTorch path, in one run.

    OMP_NUM_THREADS=1 python benchmarks/bench_gpis.py            # CPU, 1 thread (+ CUDA if present)
    OMP_NUM_THREADS=1 python benchmarks/bench_gpis.py --quick    # smaller subsets

For each scale (peg: N 1,000 training points, M 10,000 queries, n 1 component; rope: N 3,000,
M 187,500, n 25) it prints:

* update: add one step's points (2 n) + refit (fit_steps Adam steps) + refactor;
* full query, as the controller issues it: mean + gradient + screened variance (exact wherever the
  indicator mu + Z sigma <= 0 can fire) for all M, and the variance of the exploration
  component s (M / n queries), exact ("all") and "fast" (float32 solves, float64 where the
  indicator can fire: the controller's default for J_e); with one component (n = 1) a single
  call, whose variance serves both;
* the exact variance everywhere (for reference: what "screen" saves);
* the straightforward GPyTorch path (``model(x)`` in eval mode, exact Cholesky forced,
  autograd for the gradient), timed on a subset and extrapolated linearly in M (which flatters
  it: its cost grows faster than linearly, see upstream issue 2736);
* the maximum errors of both against an independent dense float64 posterior on a subset.

The data are a synthetic GPIS problem of the right shape: labelled points along trajectories that
meet a box obstacle (labels in [-1, 1]) and queries spread like MPPI rollouts around them.
"""

from __future__ import annotations

import argparse
import math
import time

import gpytorch
import torch

from online_gpis.gpis.kernels import matern, sq_dist
from online_gpis.gpis.model import GPIS, GPISConfig


def make_problem(n_train: int, n_query: int, seed: int = 0) -> tuple[torch.Tensor, ...]:
    """Training points (N, 3), labels (N,), queries (M, 3) around a box obstacle."""
    g = torch.Generator().manual_seed(seed)
    x = (torch.rand(n_train, 3, generator=g, dtype=torch.float64) - 0.5) * torch.tensor(
        [0.6, 0.6, 0.2], dtype=torch.float64
    )
    sdf = (x.abs() - torch.tensor([0.1, 0.05, 0.05], dtype=torch.float64)).max(-1).values
    y = (sdf / 0.03).clamp(-1, 1)
    centre = x[torch.randint(0, n_train, (n_query,), generator=g)]
    q = centre + 0.05 * torch.randn(n_query, 3, generator=g, dtype=torch.float64)
    return x, y, q


def timeit(fn, repeat: int = 3) -> float:
    fn()
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def reference(gpis: GPIS, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Independent dense float64 posterior: solve with the full matrices (no caching)."""
    x, y = gpis.data.points, gpis.data.labels - gpis.prior(gpis.data.points)
    k, _ = matern(sq_dist(x, x), gpis.cfg.nu, gpis.lengthscale, gpis.outputscale)
    k = k + gpis.noise * torch.eye(x.shape[0], dtype=torch.float64)
    ks, _ = matern(sq_dist(q, x), gpis.cfg.nu, gpis.lengthscale, gpis.outputscale)
    sol = torch.linalg.solve(k, torch.cat([y[:, None], ks.T], 1))
    mean = gpis.prior(q) + ks @ sol[:, 0]
    var = gpis.outputscale - (ks * sol[:, 1:].T).sum(-1)
    return mean, var


def gpytorch_model(gpis: GPIS, device: torch.device) -> gpytorch.models.ExactGP:
    x = gpis.data.points.to(device)
    y = (gpis.data.labels - gpis.prior(gpis.data.points)).to(device)

    class M(gpytorch.models.ExactGP):
        def __init__(self) -> None:
            lik = gpytorch.likelihoods.GaussianLikelihood(
                noise_constraint=gpytorch.constraints.GreaterThan(1e-8)
            )
            super().__init__(x, y, lik)
            self.mean_module = gpytorch.means.ZeroMean()
            self.covar_module = gpytorch.kernels.ScaleKernel(gpytorch.kernels.MaternKernel(nu=gpis.cfg.nu))

        def forward(self, z):
            return gpytorch.distributions.MultivariateNormal(self.mean_module(z), self.covar_module(z))

    m = M().to(device=device, dtype=torch.float64)
    m.covar_module.base_kernel.lengthscale = gpis.lengthscale
    m.covar_module.outputscale = gpis.outputscale
    m.likelihood.noise = gpis.noise
    m.eval()
    return m


def gpytorch_query(model, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    q = q.clone().requires_grad_(True)
    with gpytorch.settings.max_cholesky_size(1 << 30), gpytorch.settings.fast_pred_var(False):
        out = model(q)
        mean, var = out.mean, out.variance
    (grad,) = torch.autograd.grad(mean.sum(), q)
    return mean.detach(), var.detach(), grad


def bench_scale(name: str, n_train: int, n_query: int, n_comp: int, device: torch.device,
                subset: int, fit_steps: int) -> None:
    x, y, q = make_problem(n_train, n_query)
    q = q.to(device)
    cfg = GPISConfig(nu=1.5, d_max=n_train + 10 * n_comp, fit_steps=fit_steps)
    gpis = GPIS(cfg, device=device)
    gpis.add(x[:-2 * n_comp], y[:-2 * n_comp])
    gpis.fit(steps=20)  # realistic hyperparameters before timing
    rest_x, rest_y = x[-2 * n_comp:], y[-2 * n_comp:]

    def update() -> None:
        gpis.data.points, gpis.data.labels = gpis.data.points[: n_train - 2 * n_comp], \
            gpis.data.labels[: n_train - 2 * n_comp]
        gpis.data.pinned = gpis.data.pinned[: n_train - 2 * n_comp]
        gpis.data.stamps = gpis.data.stamps[: n_train - 2 * n_comp]
        gpis.update(rest_x, rest_y)

    t_update = timeit(update, repeat=2)
    assert len(gpis) == n_train
    q_s = q[: n_query // n_comp]  # the exploration component's queries

    def full_query(mode: str = "all") -> None:
        if n_comp == 1:  # as the controller does: the one component's variance serves J_e and the bound
            gpis.posterior(q, var=mode, grad=True)
            return
        gpis.posterior(q, var="screen", grad=True)
        gpis.posterior(q_s, var=mode)

    t_query = timeit(full_query, repeat=2)
    t_fast = timeit(lambda: full_query("fast"), repeat=2)
    post = gpis.posterior(q, var="screen", grad=True)
    frac = float(post.var_exact.double().mean())
    # exact variance everywhere, on a subset when large
    n_exact = min(n_query, max(subset, 10_000 if n_query <= 10_000 else subset))
    t_all = timeit(lambda: gpis.posterior(q[:n_exact], var="all", grad=True), repeat=1)
    t_all *= n_query / n_exact
    # straightforward GPyTorch path on a subset, extrapolated linearly
    model = gpytorch_model(gpis, device)
    n_sub = min(subset, n_query)
    t_gp = timeit(lambda: gpytorch_query(model, q[:n_sub]), repeat=1) * n_query / n_sub
    # errors on the subset
    ref_m, ref_v = reference(gpis, q[:n_sub].double())
    ours = gpis.posterior(q[:n_sub], var="all", grad=True)
    fast = gpis.posterior(q[:n_sub], var="fast")
    gm, gv, _ = gpytorch_query(model, q[:n_sub])
    rel = lambda a, b: float(((a - b).abs() / b.abs().clamp_min(1e-12)).max())  # noqa: E731
    surf = ref_m.abs() < 0.5  # "where it matters": near the surface, where mu + Z sigma ~ 0
    print(f"\n== {name}: N {n_train}, M {n_query}, n {n_comp}, device {device}, "
          f"threads {torch.get_num_threads()}")
    print(f"  hyperparameters: lengthscale {gpis.lengthscale:.4f}, outputscale {gpis.outputscale:.3f},"
          f" noise {gpis.noise:.2e}")
    print(f"  update (add {2 * n_comp} + {fit_steps} Adam steps + refactor): {t_update * 1e3:9.1f} ms")
    what = ("mean+grad+exact var on M (n = 1)" if n_comp == 1
            else "mean+grad+screened var on M, exact var on M/n")
    print(f"  full query ({what}): {t_query * 1e3:9.1f} ms"
          f"   [variance solved for {frac * 100:.1f} % of M by the screen]")
    print(f"  same with the 'fast' J_e variance:                          {t_fast * 1e3:9.1f} ms")
    print(f"  exact variance on all M (+mean+grad), extrapolated:       {t_all * 1e3:9.1f} ms")
    print(f"  GPyTorch model(x) exact path, extrapolated from {n_sub}:   {t_gp * 1e3:9.1f} ms")
    print(f"  ratio GPyTorch / ours (full query): {t_gp / t_query:6.1f}x exact, {t_gp / t_fast:6.1f}x fast")
    err_m = float((ours.mean - ref_m).abs().max())
    print(f"  errors vs dense float64 on {n_sub} queries:  ours mean {err_m:.1e}"
          f", var rel {rel(ours.var, ref_v):.1e} (near surface {rel(ours.var[surf], ref_v[surf]):.1e})"
          f" | fast var abs {float((fast.var - ref_v).abs().max()):.1e} (rel to s2 "
          f"{float((fast.var - ref_v).abs().max()) / gpis.outputscale:.1e}), exact where indicator can fire: "
          f"{rel(fast.var[fast.var_exact], ref_v[fast.var_exact]) if fast.var_exact.any() else 0:.1e}"
          f" | GPyTorch mean {float((gm - ref_m).abs().max()):.1e}, var rel {rel(gv, ref_v):.1e}")
    flops_mean = n_query * n_train * 20
    flops_var = n_query / n_comp * n_train**2 + (frac * n_query * n_train**2 if n_comp > 1 else 0)
    print(f"  floor: mean+grad ~{flops_mean / 1e9:.2f} GFLOP, variance solves ~{flops_var / 1e9:.1f}"
          f" GFLOP (exact everywhere: {n_query * n_train**2 / 1e9:.1f} GFLOP)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller subsets for the slow paths")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--fit-steps", type=int, default=GPISConfig().fit_steps)
    parser.add_argument("--scales", default="peg,rope")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])
    scales = {"peg": (1000, 10_000, 1), "rope": (3000, 187_500, 25)}
    for dev in devices:
        for name in args.scales.split(","):
            n, m, nc = scales[name]
            subset = (500 if args.quick else 2000) if name == "rope" else (2000 if args.quick else 10_000)
            bench_scale(name, n, m, nc, dev, subset, args.fit_steps)


if __name__ == "__main__":
    main()
