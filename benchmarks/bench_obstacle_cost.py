"""Eq. 5 (the obstacle cost) on rollouts captured from real episodes: time and accuracy.

    OMP_NUM_THREADS=1 python benchmarks/bench_obstacle_cost.py --tasks peg-i,peg-u --steps 150

Runs ``gpis`` episodes, keeps every 7th obstacle-cost call's inputs (float32 rollouts
(K, T+1, n, 3), obstacle points and gradients), then times on them, interleaved in one process:
``obstacle_cost`` (matmul-form squared distances, near pairs recomputed), the pure matmul form
(no recompute) and the straightforward broadcast ``|x - o|^2``; errors are relative to the
broadcast form in float64.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

import online_gpis.control.gpis_mppi as gpis_mppi
from online_gpis.control.costs import obstacle_alignment, obstacle_cost
from online_gpis.experiments.run import make_config, run_episode


def _align(traj: torch.Tensor, grads: torch.Tensor) -> torch.Tensor:
    return obstacle_alignment(traj[:, 1:] - traj[:, :-1], grads)  # (K, T, n, |O|)


def broadcast(traj: torch.Tensor, obs: torch.Tensor, grads: torch.Tensor) -> torch.Tensor:
    """The straightforward eq. 5: every pair's difference vector."""
    d2 = (traj[:, 1:, :, None, :] - obs).square().sum(-1).clamp_min(1e-6)
    return (_align(traj, grads) / d2).sum(dim=(1, 2, 3)) / obs.shape[0]


def matmul_only(traj: torch.Tensor, obs: torch.Tensor, grads: torch.Tensor) -> torch.Tensor:
    """|x|^2 + |o|^2 - 2 x.o on centred coordinates, without the near-pair recompute."""
    c = obs.mean(0)
    x, o = traj[:, 1:] - c, obs - c
    d2 = torch.addmm((o * o).sum(-1), x.reshape(-1, 3), o.T, alpha=-2.0).reshape(*x.shape[:-1], -1)
    d2.add_((x * x).sum(-1, keepdim=True)).clamp_min_(1e-6)
    return (_align(traj, grads) / d2).sum(dim=(1, 2, 3)) / obs.shape[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="peg-i,peg-u")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--steps", type=int, default=150)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    captured: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
    calls = 0

    def capture(traj: torch.Tensor, obs: torch.Tensor, grads: torch.Tensor, *a, **k) -> torch.Tensor:
        nonlocal calls
        calls += 1
        if calls % 7 == 0 and obs.shape[0] > 0:
            captured.append((traj.clone(), obs.clone(), grads.clone()))
        return obstacle_cost(traj, obs, grads, *a, **k)

    gpis_mppi.obstacle_cost = capture  # the controller looks the name up at call time
    for task in args.tasks.split(","):
        cfg = make_config(task, "gpis", args.seed, [f"max_steps={args.steps}", "threads=1", "figure=false"])
        with tempfile.TemporaryDirectory() as tmp:
            run_episode(cfg, Path(tmp), progress=False)
    gpis_mppi.obstacle_cost = obstacle_cost
    if not captured:
        raise SystemExit("no obstacle-cost call with obstacles was captured; run more steps")
    k, t1, n, _ = captured[0][0].shape
    sizes = sorted(o.shape[0] for _, o, _ in captured)
    print(f"{len(captured)} calls captured ({captured[0][0].dtype}, K={k}, T+1={t1}, n={n}, "
          f"|O| median {sizes[len(sizes) // 2]})")

    fns = {"obstacle_cost": obstacle_cost, "matmul only": matmul_only, "broadcast": broadcast}
    errors = dict.fromkeys(fns, 0.0)
    for traj, obs, grads in captured:
        ref = broadcast(traj.double(), obs.double(), grads.double())
        for name, fn in fns.items():
            got = fn(traj, obs, grads).double()
            errors[name] = max(errors[name], float(((got - ref).abs() / ref.abs().clamp_min(1e-30)).max()))
    times = dict.fromkeys(fns, 0.0)
    for _ in range(args.repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for traj, obs, grads in captured:
                fn(traj, obs, grads)
            times[name] += time.perf_counter() - t0
    base = times["broadcast"]
    for name in fns:
        ms = times[name] / args.repeats / len(captured) * 1e3
        print(f"{name:14s} {ms:6.2f} ms/call  {base / times[name]:4.1f}x vs broadcast  "
              f"max rel error {errors[name]:.1e}")


if __name__ == "__main__":
    main()
