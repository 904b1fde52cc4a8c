"""The per-step hyperparameter refit: closed-form gradient (gpis.mll) against GPyTorch's autograd.

    OMP_NUM_THREADS=1 python benchmarks/bench_refit.py --sizes 110,220,440,1000

For each N, a synthetic GPIS data set of the peg shape (points along a path near a wall, labels
in [0, 1]) is refit with ``fit_steps`` Adam steps by both backends, in the same run; reported:
the median time of one ``GPIS.fit()`` (Adam steps + the refactor), the ratio, and the largest
difference of the fitted hyperparameters after 5 refits (the two follow the same path). The
floor per Adam step is one float64 Cholesky (N^3 / 3 multiply-adds) plus one ``cholesky_inverse``
(about N^3 / 3 more) for the closed form, against a Cholesky and its backward (about 2 N^3) for
autograd.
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="110,220,440,1000")
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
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
