"""GPIS speed at the paper's scales, against the straightforward GPyTorch path, in one run.

    OMP_NUM_THREADS=1 python benchmarks/bench_gpis.py --scales peg     # CPU, 1 thread (+ CUDA if present)
    OMP_NUM_THREADS=1 python benchmarks/bench_gpis.py --quick          # smaller subsets
    python benchmarks/bench_gpis.py --scales rope --threads 1,2        # the rope control step, A/B

Peg (N 1,000 training points, M 10,000 queries, n 1 component; ``bench_scale``) prints:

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

The peg data are a synthetic GPIS problem of the right shape: labelled points along
trajectories that meet a box obstacle (labels in [-1, 1]) and queries spread like MPPI rollouts
around them.

Rope (``bench_rope``; N 3,000, K 300 x T 25 x n 25 = 187,500 rollout points; Table II's rope
GPIS: nu 0.5, zeta 0.75, voxel prior; the problem of ``online_gpis.gpis.synthetic``) times the
GPIS work of one control step as the controller does it, for today's defaults ("before") and
the speed options (``ROPE_FAST``, "after"), interleaved in one process for each thread count:
update (add 25 points + 3 Adam steps + refactor), the obstacle set O, the screened call on all
rollout points, the J_e variance of one component (M / n points), and eq. 5 on the rollouts;
then checks that the J_c set and O are identical, the mean error where float64 is required,
and the local variance against the exact one.
"""

from __future__ import annotations

import argparse
import math
import time

import gpytorch
import torch

from online_gpis.gpis import fused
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


#: the rope's speed options (GPISConfig fields); the controller's J_e call uses var="local"
ROPE_FAST = dict(mean_precision="float32", screen="bounds", local_points=64, fit_subset=750,
                 kernel_rows="compiled")


def _best(fn, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _timer(fn, label: str, acc: dict[str, float]):
    """``fn`` that adds its wall time to ``acc[label]``."""

    def timed(*a, **k):
        t0 = time.perf_counter()
        out = fn(*a, **k)
        acc[label] += time.perf_counter() - t0
        return out

    return timed


def _query_parts(g: GPIS, q: torch.Tensor, repeat: int) -> dict[str, float]:
    """Seconds of one screened query (the best of ``repeat``) in the tiered path's parts: the
    float32 mean pass, the float64 mean rechecks, the local variances, the exact variance rows
    (instance-level timers around GPIS's own methods), and the rest."""
    names = {"_residual32": "float32 mean", "_mean64": "float64 rechecks",
             "_local_var": "local variance", "_exact_var_rows": "exact variance"}
    best: dict[str, float] = {}
    for _ in range(repeat):
        acc = dict.fromkeys(names.values(), 0.0)
        for meth, label in names.items():
            setattr(g, meth, _timer(getattr(g, meth), label, acc))
        try:
            t0 = time.perf_counter()
            g.posterior(q, var="screen")
            total = time.perf_counter() - t0
        finally:
            for meth in names:
                delattr(g, meth)
        acc["the rest"] = total - sum(acc.values())
        if not best or total < sum(best.values()):
            best = acc
    return best


def bench_rope(threads: list[int], repeat: int, fast: dict) -> None:

    from online_gpis.control.costs import obstacle_cost
    from online_gpis.gpis.synthetic import make_rope_problem

    p = make_rope_problem()
    x, y, traj, prior = p["x"], p["y"], p["traj"], p["prior"]
    roll = traj[:, 1:]
    k, t, n = roll.shape[:3]
    base = dict(nu=0.5, zeta=0.75, prior="voxel", d_max=3000, fit_steps=3)
    torch.set_num_threads(1)
    pre = GPIS(GPISConfig(**base), prior=prior)
    pre.add(x, y)
    pre.fit(steps=10)  # realistic hyperparameters before timing
    warm = dict(lengthscale_init=pre.lengthscale, outputscale_init=pre.outputscale, noise_init=pre.noise)
    cfgs = {
        "before": GPISConfig(**base, **warm),
        "eager": GPISConfig(**base, **warm, **{**fast, "fused_kernels": False, "kernel_rows": "matmul"}),
        "matmul rows": GPISConfig(**base, **warm, **{**fast, "kernel_rows": "matmul"}),
        "after": GPISConfig(**base, **warm, **fast),
    }
    if not fused.available():
        print(f"  (the compiled kernel is not available: {fused.unavailable_reason()}; 'after' = 'eager')")
    je_var = {"before": "fast", "eager": "local", "matmul rows": "local", "after": "local"}
    models = {}
    for name, cfg in cfgs.items():
        g = GPIS(cfg, prior=prior)
        g.add(x[:-n], y[:-n])
        g.fit(steps=1)
        models[name] = g

    def update(g: GPIS) -> None:
        keep = len(x) - n
        d = g.data
        d.points, d.labels = d.points[:keep], d.labels[:keep]
        d.pinned, d.stamps = d.pinned[:keep], d.stamps[:keep]
        g.update(x[-n:], y[-n:])

    def obstacles(g: GPIS):
        g._cache.obstacles.clear()
        return g.obstacle_set()

    print(f"\n== rope: N {len(x)}, K {k} x T {t} x n {n} = {k * t * n} rollout points, "
          f"labels <= 0: {int((y <= 0).sum())}, < 1: {int((y < 1).sum())}; speed options {fast}")
    print("   (before: the dense defaults; eager: the speed options with torch's eager chunks; "
          "after: the same with the compiled kernels, gpis/fused.py; matmul rows: after, but K and "
          "the exact-variance rows from torch's matmul form; best of --repeat, interleaved)")
    rows: dict[str, dict[str, float]] = {}
    for th in threads:
        torch.set_num_threads(th)
        for name, g in models.items():
            r = rows.setdefault(f"{name}, {th} thread(s)", {})
            r["update"] = _best(lambda g=g: update(g), repeat)
            r["obstacle set"] = _best(lambda g=g: obstacles(g), repeat)
            r["screened query (M)"] = _best(lambda g=g: g.posterior(roll, var="screen"), repeat)
            r["J_e variance (M/n)"] = _best(
                lambda g=g, v=je_var[name]: g.posterior(roll[:, :, 0], var=v), repeat
            )
            o, og = g.obstacle_set()
            tr32, o32, og32 = traj.float(), o.float(), og.float()
            r["obstacle cost (eq. 5)"] = _best(lambda a=(tr32, o32, og32): obstacle_cost(*a), repeat)
            r["GPIS step total"] = sum(r.values())
    cols = list(next(iter(rows.values())))
    print(f"  {'':24s}" + "".join(f"{c:>22s}" for c in cols))
    for name, r in rows.items():
        print(f"  {name:24s}" + "".join(f"{r[c] * 1e3:19.0f} ms" for c in cols))
    # the split of "after": the update's refactor alone, and the screened query's four parts
    for th in threads:
        torch.set_num_threads(th)
        g = models["after"]
        fac = _best(g.factorize, repeat)
        upd = rows[f"after, {th} thread(s)"]["update"]
        parts = _query_parts(g, roll, repeat)
        print(f"  after, {th} thread(s): update = refactor (K + Cholesky + alpha) {fac * 1e3:.0f} ms + "
              f"add and 3 Adam steps on {g.cfg.fit_subset} points {max(upd - fac, 0) * 1e3:.0f} ms; "
              "screened query = " + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in parts.items()))
    for th in threads:
        a = rows[f"after, {th} thread(s)"]
        for ref in ("before", "eager", "matmul rows"):
            b = rows[f"{ref}, {th} thread(s)"]
            print(f"  after / {ref} at {th} thread(s): " + ", ".join(f"{c} {b[c] / a[c]:.1f}x" for c in cols))
    # exactness: the same hyperparameters in both (set from the fitted ones, no refit)
    torch.set_num_threads(1)
    ref, new = (GPIS(GPISConfig(**{**base, "fit_steps": 0}), prior=prior),
                GPIS(GPISConfig(**{**base, "fit_steps": 0, **fast}), prior=prior))
    for g in (ref, new):
        g.add(x, y)
        g.set_hyperparameters(pre.lengthscale, pre.outputscale, pre.noise)
    pr, pn = ref.posterior(roll, var="screen"), new.posterior(roll, var="screen")
    no_c = {"fused_kernels": False, "kernel_rows": "matmul"}
    eager = GPIS(GPISConfig(**{**base, "fit_steps": 0, **fast, **no_c}), prior=prior)
    eager.add(x, y)
    eager.set_hyperparameters(pre.lengthscale, pre.outputscale, pre.noise)
    pe = eager.posterior(roll, var="screen")
    print(f"  compiled against eager kernels: same J_c set {torch.equal(pe.upper <= 0, pn.upper <= 0)}, "
          f"same float64 set {torch.equal(pe.mean_err == 0, pn.mean_err == 0)}, max mean difference "
          f"{float((pe.mean - pn.mean).abs().max()):.1e}")
    same_jc = torch.equal(pr.upper <= 0, pn.upper <= 0)
    (o_r, og_r), (o_n, og_n) = ref.obstacle_set(), new.obstacle_set()
    f64 = pn.mean_err == 0 if pn.mean_err is not None else torch.ones_like(pn.mean, dtype=torch.bool)
    err64 = float((pn.mean - pr.mean)[f64].abs().max())
    rel = (pn.mean - pr.mean).abs() / pn.mean_err.clamp_min(1e-300)
    ratio = float(rel[~f64].max()) if (~f64).any() else 0.0
    print(f"  hyperparameters: lengthscale {pre.lengthscale:.4f}, outputscale {pre.outputscale:.3f}, "
          f"noise {pre.noise:.2e}")
    if o_r.shape != o_n.shape:
        o_text = f"False (|O| {o_r.shape[0]} and {o_n.shape[0]})"
    else:
        dg = (og_n - og_r).norm(dim=-1) / og_r.norm(dim=-1).clamp_min(1e-300)
        rel_g = float(dg.max()) if len(o_r) else 0.0
        o_text = (f"{torch.equal(o_r, o_n)} (|O| = {o_r.shape[0]}), its gradients "
                  + ("bit-identical" if torch.equal(og_r, og_n) else f"within {rel_g:.1e} (relative)"))
    print(f"  J_c set (mu + Z sigma <= 0) identical to the exact float64 screen: {same_jc} "
          f"({int((pr.upper <= 0).sum())} of {pr.upper.numel()} points); O identical: {o_text}")
    print(f"  float64 mean on {float(f64.double().mean()) * 100:.1f} % of M (every point with mu <= 0 "
          f"and the band its float32 bound leaves), max error there {err64:.1e}; float32 elsewhere: "
          f"max bound {float(pn.mean_err.max()):.2f}, max error / bound {ratio:.1e}")
    print(f"  exact variance solves: {float(pn.var_exact.double().mean()) * 100:.2f} % of M (before: "
          f"{float(pr.var_exact.double().mean()) * 100:.2f} %)")
    s_pts = roll[:, :, 0]
    ex = ref.posterior(s_pts, var="all").var
    for lp in sorted({16, 32, fast.get("local_points", 64), 128, 256}):
        gl = GPIS(GPISConfig(**{**base, "fit_steps": 0, "local_points": lp}), prior=prior)
        gl.add(x, y)
        gl.set_hyperparameters(pre.lengthscale, pre.outputscale, pre.noise)
        tl = _best(lambda gl=gl: gl.posterior(s_pts, var="local"), 2)
        lv = gl.posterior(s_pts, var="local").var
        rel = (lv - ex) / ex
        je = ((lv.sum(-1) - ex.sum(-1)) / ex.sum(-1)).abs()
        print(f"  local variance, {lp:3d} points: {tl * 1e3:6.1f} ms; local - exact >= 0: "
              f"{bool((lv >= ex * (1 - 1e-9)).all())}; relative error median {float(rel.median()):.1e}, "
              f"max {float(rel.max()):.1e}; J_e per sample: max relative error {float(je.max()):.1e}")
    fv = ref.posterior(s_pts, var="fast").var
    print(f"  ('fast' float32 variance for comparison: relative error median "
          f"{float(((fv - ex) / ex).abs().median()):.1e}, max {float(((fv - ex) / ex).abs().max()):.1e})")
    print(f"  floor: mean {k * t * n * len(x) * 20 / 1e9:.0f} GFLOP (~20 flops/pair; float32 here "
          f"~2 ns/pair/thread), exact variance {pn.var_exact.sum().item() * len(x) ** 2 / 1e9:.0f} GFLOP "
          "of float64 triangular solves (all candidates: "
          f"{pr.var_exact.sum().item() * len(x) ** 2 / 1e9:.0f}), "
          f"refactor N^3/3 = {len(x) ** 3 / 3e9:.0f} GFLOP")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller subsets for the slow paths")
    parser.add_argument("--threads", default="1", help="comma-separated thread counts")
    parser.add_argument("--fit-steps", type=int, default=GPISConfig().fit_steps)
    parser.add_argument("--scales", default="peg,rope")
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    threads = [int(t) for t in args.threads.split(",")]
    devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])
    for name in args.scales.split(","):
        if name == "rope":
            bench_rope(threads, args.repeat, ROPE_FAST)
            continue
        for th in threads:
            torch.set_num_threads(th)
            for dev in devices:
                bench_scale(name, 1000, 10_000, 1, dev, 2000 if args.quick else 10_000, args.fit_steps)


if __name__ == "__main__":
    main()
