"""The rope's partial-SDF baseline: one planning step (K 3000 x T 150 MLP rollouts + the SDF
cost), float32 rollouts against bfloat16-autocast rollouts, grid_sample's field look-up
against the compiled one, and autocast's bfloat16 MLP against the MLP's cached-weight path
(the same bits), in the same run, with the flop floor.

    OMP_NUM_THREADS=1 python benchmarks/bench_partial_sdf.py --plans 3 --threads 1
    OMP_NUM_THREADS=2 python benchmarks/bench_partial_sdf.py --plans 3 --threads 2

Builds the rope task (seed ``--seed``), its partial-SDF controller once per rollout mode, and
times ``--plans`` calls of ``command`` from the start state (after one warm-up call): the whole
plan, the MLP rollouts, and the rest (the SDF look-ups, the goal cost, MPPI's sampling and
weights). The floor of the rollouts is their flops (2 x the MLP's weights per sample and step)
at the matrix unit's peak. It also rolls the same 300 random control sequences through both
modes and reports how far the bfloat16 links drift from the float32 ones over the horizon.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from online_gpis.control.mppi import autocast_dynamics
from online_gpis.dynamics.mlp import MLPDynamics
from online_gpis.experiments.run import make_config
from online_gpis.tasks.registry import task_room


def mlp_flops(model: torch.nn.Module) -> int:
    """Multiply-adds x 2 of one evaluation: every Linear layer's weight matrix."""
    return 2 * sum(m.weight.numel() for m in model.modules() if isinstance(m, torch.nn.Linear))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--plans", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--samples", type=int, default=None, help="K (default: the task's 3000)")
    p.add_argument("--horizon", type=int, default=None, help="T (default: the task's 150)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    extra = [f"mppi.samples={args.samples}"] if args.samples else []
    extra += [f"mppi.horizon={args.horizon}"] if args.horizon else []
    base = make_config("rope", "partial-sdf", args.seed, ["figure=false", *extra])
    binding = task_room("rope").bind(base)
    obs, _ = binding.env.reset(seed=args.seed)
    x0 = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
    from online_gpis.methods import METHODS

    k, t = base.mppi.samples, base.mppi.horizon
    model = binding.dynamics.__self__
    flops = mlp_flops(model) * k * t
    print(f"partial SDF, K {k} x T {t}, {args.threads} thread(s); MLP rollouts "
          f"{flops / 1e9:.0f} GFLOP per plan")
    results = {}
    # (rollouts, compiled look-up, the MLP's cached bfloat16 path); "autocast" is torch's own
    # bfloat16 path (weights cast on every call), "cached" MLPDynamics._bfloat16_net (same bits)
    variants = [("none", False, False), ("bfloat16", False, False), ("bfloat16", True, False),
                ("bfloat16", True, True)]
    actions = {}
    for mode, compiled, cached in variants:
        for m in model.modules():
            if isinstance(m, MLPDynamics):
                m.cached_bfloat16 = cached
        cfg = make_config("rope", "partial-sdf", args.seed,
                          ["figure=false", f"mppi.rollout_autocast={mode}", *extra])
        ctl = METHODS["partial-sdf"].make(cfg, binding)
        ctl.sdf.compiled = compiled
        ctl.reset(x0)
        ctl.command(x0)  # warm-up
        plan, roll = [], []
        for i in range(args.plans):
            torch.manual_seed(i)
            ctl.reset(x0)
            actions[mode, compiled, cached, i] = ctl.command(x0)
            plan.append(ctl.diagnostics["plan_s"])
            roll.append(ctl.diagnostics["rollout_s"])
        results[mode, compiled, cached] = (float(np.median(plan)), float(np.median(roll)))
        pl, ro = results[mode, compiled, cached]
        look = "compiled" if compiled else "grid_sample"
        name = mode if mode == "none" else f"{mode} ({'cached' if cached else 'autocast'})"
        print(f"  rollouts {name:19s}, look-up {look:11s}: plan {pl:6.2f} s = rollouts {ro:6.2f} s "
              f"({flops / ro / 1e9:5.0f} GFLOP/s) + the rest {pl - ro:5.2f} s")
    for m in model.modules():
        if isinstance(m, MLPDynamics):
            m.cached_bfloat16 = True
    (p32, r32), (p16, r16), (pc, rc), (pf, rf) = (results[v] for v in variants)
    same = all(torch.equal(actions["bfloat16", True, False, i], actions["bfloat16", True, True, i])
               for i in range(args.plans))
    print(f"  bfloat16 / float32: plan {p32 / p16:.2f}x faster, rollouts {r32 / r16:.2f}x faster; "
          f"compiled look-up: plan {p16 / pc:.2f}x faster again; cached bfloat16 weights: plan "
          f"{pc / pf:.2f}x, rollouts {rc / rf:.2f}x faster again, same actions: {same} "
          f"({p32 / pf:.2f}x in all)")

    # the field look-up of one plan's K x T x n points: compiled loop against grid_sample
    import time

    from online_gpis.baselines.partial_sdf import _trilinear_lib

    sdf = ctl.sdf
    n_comp = int(ctl.components(x0[None]).shape[-2])
    gen = torch.Generator().manual_seed(1)
    lo, hi = sdf.origin.float(), (sdf.origin + (sdf.dims - 1) * sdf.voxel_size).float()
    pts = lo + (hi - lo + 0.1) * torch.rand(k, t, n_comp, 3, generator=gen) - 0.05
    timing = {}
    for compiled in (False, True):
        if compiled and _trilinear_lib() is None:
            print("  compiled look-up not available")
            break
        sdf.compiled = compiled
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            vals = sdf(pts)
            best = min(best, time.perf_counter() - t0)
        timing[compiled] = (best, vals)
    sdf.compiled = True
    if len(timing) == 2:
        (tg, vg), (tc, vc) = timing[False], timing[True]
        margin = ctl.margin
        flips = int(((vg <= margin) != (vc <= margin)).sum())
        print(f"  SDF look-up of {pts[..., 0].numel() / 1e6:.2f} M points: grid_sample {tg:.2f} s, "
              f"compiled {tc:.2f} s ({tg / tc:.1f}x); collision indicator (sdf <= {margin} m) "
              f"differs at {flips} points")

    # the rollouts' drift: the same controls through both modes
    gen = torch.Generator().manual_seed(0)
    lim = float(base.mppi.u_max[0])
    u = (torch.rand(300, t, 6, generator=gen) * 2 - 1) * lim * 0.5
    f32 = binding.dynamics
    f16 = autocast_dynamics(binding.dynamics, "bfloat16")
    xa = x0.expand(300, -1).clone()
    xb = xa.clone()
    drift = []
    with torch.inference_mode():
        for i in range(t):
            xa, xb = f32(xa, u[:, i]), f16(xb, u[:, i])
            d = (xa - xb)[:, :75].reshape(300, 25, 3).norm(dim=-1)
            drift.append((float(d.mean()), float(d.max())))
    for i in sorted({0, min(24, t - 1), t - 1}):
        print(f"  bfloat16 link drift after {i + 1:3d} steps: mean {drift[i][0] * 1e3:6.2f} mm, "
              f"max {drift[i][1] * 1e3:6.2f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
