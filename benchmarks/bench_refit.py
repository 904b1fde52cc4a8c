"""The per-step hyperparameter refit: closed-form gradient (gpis.mll) against GPyTorch's autograd.

    OMP_NUM_THREADS=1 python benchmarks/bench_refit.py --sizes 110,220,440,1000

For each N, a synthetic GPIS data set of the peg shape (points along a path near a wall, labels
in [0, 1]) is refit with ``fit_steps`` Adam steps by both backends, in the same run; reported:
the median time of one ``GPIS.fit()`` (Adam steps + the refactor), the ratio, and the largest
difference of the fitted hyperparameters after 5 refits (the two follow the same path). The
floor per Adam step is one float64 Cholesky (N^3 / 3 multiply-adds) plus one ``cholesky_inverse``
(about N^3 / 3 more) for the closed form, against a Cholesky and its backward (about 2 N^3) for
autograd.

``--subset 750`` (the rope's ``GPISConfig.fit_subset``) instead measures, on the rope problem of
``online_gpis.gpis.synthetic`` at N = 3,000 (nu 0.5, voxel prior): one ``fit()`` (3 Adam steps +
the refactor, which always uses all points) with and without the subset, in the same run; the
subset NLL's gradient against the full one at the fitted hyperparameters (relative error of the
gradient vector, cosine, over 10 random subsets); and the hyperparameters after 10 refits.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from online_gpis.gpis.model import GPIS, GPISConfig


def _data(n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    s = torch.linspace(0.0, 1.0, n, dtype=torch.float64)
    path = torch.stack([0.3 * s, 0.1 * torch.sin(6 * s), 0.02 * torch.cos(3 * s)], -1)
    x = path + 0.01 * torch.randn(n, 3, generator=g, dtype=torch.float64)
    y = (x[:, 1] + 0.05).clamp(0.0, 1.0) * 5
    return x, y.clamp(0.0, 1.0)


def _time_fit(backend: str, x: torch.Tensor, y: torch.Tensor, reps: int) -> tuple[float, tuple]:
    gp = GPIS(GPISConfig(fit_backend=backend))
    gp.add(x, y)
    gp.fit()  # builds the GPyTorch model and the optimiser
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        gp.fit()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), (gp.lengthscale, gp.outputscale, gp.noise)


def subset_report(subset: int, reps: int) -> None:

    from online_gpis.gpis.mll import exact_mll_loss
    from online_gpis.gpis.model import _HyperGP
    from online_gpis.gpis.synthetic import make_rope_problem

    p = make_rope_problem()
    x, y, prior = p["x"], p["y"], p["prior"]
    base = dict(nu=0.5, zeta=0.75, prior="voxel", d_max=3000, fit_steps=3)
    pre = GPIS(GPISConfig(**base), prior=prior)
    pre.add(x, y)
    pre.fit(steps=10)
    warm = dict(lengthscale_init=pre.lengthscale, outputscale_init=pre.outputscale, noise_init=pre.noise)
    gps = {s: GPIS(GPISConfig(**base, **warm, fit_subset=s), prior=prior) for s in (0, subset)}
    for g in gps.values():
        g.add(x, y)
        g.fit()
    ts = {s: [] for s in gps}
    for _ in range(reps):
        for s, g in gps.items():
            t = time.perf_counter()
            g.fit()
            ts[s].append(time.perf_counter() - t)
    t_full, t_sub = (float(np.median(ts[s])) for s in (0, subset))
    print(f"N {len(x)}: fit() (3 Adam steps + refactor) full {t_full * 1e3:.0f} ms, "
          f"subset {subset} {t_sub * 1e3:.0f} ms ({t_full / t_sub:.1f}x)")
    cfg = GPISConfig(**base, **warm)
    res = y - prior(x)
    model = _HyperGP(x, res, cfg).double()
    model.train()
    params = list(model.parameters())
    flat = lambda gs: torch.cat([t.reshape(-1) for t in gs])  # noqa: E731
    full = flat(torch.autograd.grad(exact_mll_loss(model, x, res), params))
    gen = torch.Generator().manual_seed(0)
    errs, coss = [], []
    for _ in range(10):
        sub = torch.randperm(len(x), generator=gen)[:subset]
        gs = flat(torch.autograd.grad(exact_mll_loss(model, x[sub], res[sub]), params))
        errs.append(float((gs - full).norm() / full.norm()))
        coss.append(float(gs @ full / (gs.norm() * full.norm())))
    print(f"gradient of the NLL / N (raw lengthscale, outputscale, noise): full {full.tolist()}")
    print(f"subset gradient over 10 subsets: relative error median {np.median(errs):.2f}, max "
          f"{max(errs):.2f}; cosine min {min(coss):.3f}, median {np.median(coss):.3f}")
    for g in gps.values():
        for _ in range(10):
            g.fit()
    (a, b) = ((g.lengthscale, g.outputscale, g.noise) for g in gps.values())
    print("after 10 more refits: full " + ", ".join(f"{v:.4g}" for v in a) + "; subset "
          + ", ".join(f"{v:.4g}" for v in b) + "; max rel diff "
          + f"{max(abs(u - v) / abs(u) for u, v in zip(a, b, strict=True)):.2e}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="110,220,440,1000")
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--subset", type=int, default=0, help="measure GPISConfig.fit_subset (rope, N 3000)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.subset:
        subset_report(args.subset, args.reps)
        return
    print(f"{args.threads} thread(s), fit_steps {GPISConfig().fit_steps}, float64")
    print(f"{'N':>5s} {'closed form ms':>15s} {'gpytorch ms':>12s} {'ratio':>6s} {'max rel diff':>13s}")
    for n in (int(s) for s in args.sizes.split(",")):
        x, y = _data(n)
        t_c, h_c = _time_fit("closed_form", x, y, args.reps)
        t_g, h_g = _time_fit("gpytorch", x, y, args.reps)
        diff = max(abs(a - b) / abs(b) for a, b in zip(h_c, h_g, strict=True))
        print(f"{n:5d} {t_c * 1e3:15.1f} {t_g * 1e3:12.1f} {t_g / t_c:6.1f} {diff:13.1e}", flush=True)


if __name__ == "__main__":
    main()
