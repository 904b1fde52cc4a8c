"""One rope controller call replayed from a finished run folder: the same GPIS and the same state
for every variant, so thread counts and kernels compare like for like.

    OMP_NUM_THREADS=2 python benchmarks/bench_rope_replay.py results/rope_tracked/rope/gpis/seed-005 \
        --threads 1,2 --calls 3

The run folder's ``config.json`` rebuilds the task and the controller (its voxel prior from the
camera, its MPPI and cost settings); its ``gpis.npz`` (the data set and hyperparameters the run
ended with) replaces the controller's GPIS, and the last state of ``steps.csv`` (the tracker's
estimate where the run was tracked) is the state the controller plans from. A failed episode's
folder is the worst case: the rope caught on the hook, many rollout points near the surface.
Per variant (threads x compiled kernel on/off) it prints the median over ``--calls`` calls of the
plan and its parts (GPIS queries, eq. 5, rollouts), and the sizes that drive them (N, |O|).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from online_gpis.config import from_dict
from online_gpis.experiments.run import RunConfig, bind_task, make_controller, step_states
from online_gpis.gpis.model import GPIS


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", help="a finished rope run folder (config.json, steps.csv, gpis.npz)")
    p.add_argument("--threads", default="1,2")
    p.add_argument("--calls", type=int, default=3)
    p.add_argument("--fused", default="true,false", help="gpis.fused_kernels settings to compare")
    p.add_argument("--obstacle-kernel", default="compiled,torch", help="cost.obstacle_kernel settings")
    p.add_argument("--kernel-rows", default="compiled",
                   help="gpis.kernel_rows settings (K and the exact-variance rows; runs before it: matmul)")
    args = p.parse_args(argv)
    run = Path(args.run)
    for name in ("config.json", "steps.csv", "gpis.npz"):
        if not (run / name).exists():
            raise SystemExit(f"{run} has no {name}: pass a finished run folder")
    cfg = from_dict(RunConfig, {**json.loads((run / "config.json").read_text())["config"], "figure": False})
    if not cfg.method.startswith("gpis"):
        raise SystemExit(f"{run} ran {cfg.method}; the replay is for the GPIS methods")
    rows = list(csv.DictReader(open(run / "steps.csv")))
    binding = bind_task(cfg)
    binding.env.reset(seed=cfg.seed)
    nx = sum(1 for k in rows[0] if k.startswith("x") and not k.startswith("xe") and k[1:].isdigit())
    prefix = "xe" if any(k.startswith("xe") for k in rows[0]) else "x"
    state = torch.as_tensor(step_states(rows, nx, prefix)[-1], dtype=torch.float32)
    print(f"{run}: {cfg.task} / {cfg.method} / seed {cfg.seed}, state of step {len(rows)} ({prefix}), "
          f"K {cfg.mppi.samples} x T {cfg.mppi.horizon}")
    print("| threads | GPIS mean loop | eq. 5 | kernel rows | N | \\|O\\| | plan (ms) | GPIS queries | eq. 5 "
          "| rollouts |\n|---:|---|---|---|---:|---:|---:|---:|---:|---:|")
    variants = [
        (int(th), fu.strip().lower() == "true", ok.strip(), kr.strip())
        for th in args.threads.split(",")
        for fu in args.fused.split(",")
        for ok in args.obstacle_kernel.split(",")
        for kr in args.kernel_rows.split(",")
    ]
    for th, fused, kernel, rows_kind in variants:
        torch.set_num_threads(th)
        gcfg = dataclasses.replace(cfg.gpis, fused_kernels=fused, kernel_rows=rows_kind)
        vcfg = dataclasses.replace(cfg, cost=dataclasses.replace(cfg.cost, obstacle_kernel=kernel))
        ctrl = make_controller(vcfg, binding)
        ctrl.gpis = GPIS.load_npz(str(run / "gpis.npz"), cfg=gcfg, prior=ctrl.gpis.prior)
        parts: dict[str, list[float]] = {"plan": [], "q": [], "o": [], "r": []}
        for i in range(args.calls + 1):
            torch.manual_seed(i)
            ctrl.reset(state)
            ctrl._t = 1  # as after an observation: s is chosen from the state
            t0 = time.perf_counter()
            ctrl.command(state)
            dt = time.perf_counter() - t0
            if i == 0:
                continue  # warm-up (the obstacle set, the kernel's first build)
            d = ctrl.diagnostics
            parts["plan"].append(dt)
            parts["q"].append(d.get("gpis_query_s", float("nan")))
            parts["o"].append(d.get("obstacle_cost_s", float("nan")))
            parts["r"].append(d.get("rollout_s", float("nan")))
        n_o = int(ctrl._obstacles[0].shape[0]) if ctrl._obstacles is not None else 0
        med = {k: float(np.median(v)) * 1e3 for k, v in parts.items()}
        print(f"| {th} | {'compiled' if fused else 'eager'} | {kernel} | {rows_kind} | {len(ctrl.gpis)} "
              f"| {n_o} | "
              f"{med['plan']:.0f} | "
              f"{med['q']:.0f} | {med['o']:.0f} | {med['r']:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
