"""The rope's visual labels under both visibility rules and both contact readings, on one episode.

Runs the paper's method (``gpis``, tracked state) on the rope and, at every step, labels the same
estimated link positions with the same camera frame four ways:

- visibility ``scene`` (the paper's: z < D(u, v), D without robot and rope) and ``frame`` (also
  nothing nearer in the current frame);
- contact ``centre`` (a link centre within r_c of the scene cloud P, the paper's words) and
  ``surface`` (the centre's distance minus the rope radius within r_c).

The controller itself runs on the configuration given (by default the paper's rules), so the
four counts describe the same states. Prints per seed the mean labels per step, the steps on which
the two visibility rules differ and by how many links, and how many contact labels each reading
gives; ``--out`` writes them as JSON.

    python scripts/rope_label_rules.py --seeds 3 --steps 150 --out results/label_rules.json
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
import torch

os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is first imported

from online_gpis.experiments.run import bind_task, make_config, make_controller  # noqa: E402
from online_gpis.gpis.labels import VisualLabeller  # noqa: E402
from online_gpis.tracking.registry import make_estimator  # noqa: E402


def run_seed(seed: int, steps: int, overrides: tuple[str, ...]) -> dict:
    cfg = make_config("rope", "gpis", seed, (f"max_steps={steps}", *overrides))
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    binding = bind_task(cfg)
    env = binding.env
    rc = env.config
    r_c = cfg.gpis.r_c
    labellers = {
        (vis, contact): VisualLabeller(binding.camera, binding.scene_depth, binding.scene_cloud, r_c,
                                       visibility=vis,
                                       contact_offset=rc.rope_radius_m if contact == "surface" else 0.0)
        for vis in ("scene", "frame") for contact in ("centre", "surface")
    }
    obs, info = env.reset(seed=seed)
    estimator = make_estimator(cfg.estimator, cfg, binding)
    sensors = binding.sense(info)
    est = estimator.reset(obs, sensors)
    ctrl = make_controller(cfg, binding)
    x = torch.as_tensor(est, dtype=cfg.mppi.torch_dtype)
    ctrl.reset(x)
    u = ctrl.command(x)
    counts = {f"{v}/{c}": {"visible": [], "contact": []} for v, c in labellers}
    differ = []
    success = False
    done = 0
    for _ in range(steps):
        done += 1
        obs, _, terminated, _, info = env.step(u.cpu().numpy().astype(np.float64))
        sensors = binding.sense(info)
        frame = sensors.frame
        est = estimator.update(sensors, obs if estimator.reads_true_state else None)
        links = np.asarray(est[: 3 * rc.n_links]).reshape(rc.n_links, 3)
        labs = {k: lab(links, frame) for k, lab in labellers.items()}
        for (v, c), lab in labs.items():
            counts[f"{v}/{c}"]["visible"].append(int(lab.visible.sum()))
            counts[f"{v}/{c}"]["contact"].append(int(lab.contact.sum()))
        d = int((labs[("scene", "centre")].visible != labs[("frame", "centre")].visible).sum())
        differ.append(d)
        x_next = torch.as_tensor(est, dtype=cfg.mppi.torch_dtype)
        ctrl.observe(x, u, x_next, frame)
        if info.get("success", terminated):
            success = True
            break
        u = ctrl.command(x_next)
        x = x_next
    env.close()
    differ_a = np.array(differ)
    return {
        "seed": seed, "steps": done, "success": success, "overrides": list(overrides),
        "mean_visible_per_step": {k: float(np.mean(v["visible"])) for k, v in counts.items()},
        "contact_labels": {k: int(np.sum(v["contact"])) for k, v in counts.items()},
        "steps_with_contact": {k: int((np.array(v["contact"]) > 0).sum()) for k, v in counts.items()},
        "steps_where_visibility_rules_differ": int((differ_a > 0).sum()),
        "links_differing_per_such_step": (
            float(differ_a[differ_a > 0].mean()) if (differ_a > 0).any() else 0.0),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--set", action="append", default=[], help="a run config override")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    results = []
    for s in range(args.first_seed, args.first_seed + args.seeds):
        results.append(run_seed(s, args.steps, tuple(args.set)))
        print(json.dumps(results[-1]), flush=True)
        if args.out is not None:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
