"""Controller time per control step (GPIS update + plan; physics excluded) at Table II scale.

    OMP_NUM_THREADS=1 python benchmarks/bench_controller.py --tasks peg-u,peg-i,peg-t --seeds 0,1

Runs real episodes with the given method and reports, per episode, the median / p90 controller
time per step (labels + GPIS update + refit + MPPI plan, from ``steps.csv``), its split into
update and plan, the mean physics time per step, the whole-episode wall time and the final GPIS
size N; then per task the median over all steps of all its episodes ("pooled") and the median of
the episodes' medians.
"""

from __future__ import annotations

import argparse
import csv
import tempfile
from pathlib import Path

import numpy as np

from online_gpis.experiments.run import make_config, run_episode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="peg-u,peg-i,peg-t")
    parser.add_argument("--method", default="gpis")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--max-steps", type=int, default=500)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    print(f"method {args.method}, {args.threads} thread(s)")
    print(f"{'task':8s} {'seed':>4s} {'ok':>3s} {'steps':>5s} {'ctrl med ms':>11s} {'p90':>7s} "
          f"{'update':>7s} {'plan':>7s} {'physics':>8s} {'wall s':>7s} {'N':>5s}")
    for task in args.tasks.split(","):
        pooled: list[np.ndarray] = []
        medians: list[float] = []
        wins = 0
        seeds = [int(s) for s in args.seeds.split(",")]
        for seed in seeds:
            cfg = make_config(task, args.method, seed,
                              [f"max_steps={args.max_steps}", f"threads={args.threads}", "figure=false"])
            with tempfile.TemporaryDirectory() as tmp:
                s = run_episode(cfg, Path(tmp), progress=False)
                with (Path(tmp) / "steps.csv").open() as f:
                    rows = list(csv.DictReader(f))
            ctrl = np.array([float(r["controller_s"]) for r in rows]) * 1e3
            upd = np.array([float(r.get("gpis_update_s") or 0) for r in rows]) * 1e3
            plan = np.array([float(r.get("plan_s") or 0) for r in rows]) * 1e3
            env = np.array([float(r["env_s"]) for r in rows]) * 1e3
            print(f"{task:8s} {seed:4d} {int(s['success']):3d} {s['steps']:5d} {np.median(ctrl):11.1f} "
                  f"{np.percentile(ctrl, 90):7.1f} {np.median(upd):7.1f} {np.median(plan):7.1f} "
                  f"{env.mean():8.1f} {s['wall_s']:7.1f} {s.get('gpis_size', 0):5d}", flush=True)
            pooled.append(ctrl)
            medians.append(float(np.median(ctrl)))
            wins += int(s["success"])
        allc = np.concatenate(pooled)
        print(f"{task:8s} summary: {wins}/{len(seeds)} succeeded; pooled median {np.median(allc):.1f} ms "
              f"over {allc.size} steps (p90 {np.percentile(allc, 90):.1f}); median of episode "
              f"medians {np.median(medians):.1f} ms (max {max(medians):.1f})", flush=True)


if __name__ == "__main__":
    main()
