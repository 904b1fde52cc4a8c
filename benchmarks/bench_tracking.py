"""Rope tracking accuracy and speed: CDCPD2 against the simulator on scripted episodes.

    MUJOCO_GL=egl python benchmarks/bench_tracking.py --seeds 3
    MUJOCO_GL=egl python benchmarks/bench_tracking.py --seeds 1 --set tracker.constraint_solver=projection
    MUJOCO_GL=egl python benchmarks/bench_tracking.py --seeds 3 --set tracker.visibility_prior=distance \
        prediction=none                                   # the tracker before CDCPD2's two terms
    python benchmarks/bench_tracking.py --from results/rope_tracked     # closed-loop episodes

For each seed and each scripted motion (the escape under the hook and the straight lift of
``online_gpis.tasks.rope.checks``, and fast free-space motion at the 2 cm step limit), the
estimator starts from the true state and then sees only
the camera frames and the tool positions. Per step and link it records the error of the tracked
link centre against the simulator's, and whether the link is *visible*: its centre projects into
the image and, within the rope's pixel radius around that pixel, some rope-mask pixel has a depth
between ``z - 2 r`` and ``z + r`` (z the centre's depth, r the rope radius): the camera sees this
link's own surface, not another link's or nothing. Prints the error (mean, p90, max; cm) of
visible and occluded links, the signed error along the camera ray of visible links (the surface
bias), the events, and the time per frame (median, p90; ms) of the tracker and of the whole
update (point extraction included).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Iterator

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from online_gpis.config import apply_overrides  # noqa: E402
from online_gpis.perception import Frame, Sensors  # noqa: E402
from online_gpis.tasks.rope.checks import ESCAPE_LEGS  # noqa: E402
from online_gpis.tasks.rope.env import RopeEnv  # noqa: E402
from online_gpis.tracking.rope_estimator import CDCPDEstimator, RopeTrackingConfig  # noqa: E402


def escape_actions(env: RopeEnv) -> Iterator[np.ndarray]:
    """The scripted escape's actions (6,), leg by leg (see ``checks.scripted_escape``)."""
    for n, target in ESCAPE_LEGS:
        goal = target(env.commanded_tools)
        for k in range(n):
            yield ((goal - env.commanded_tools) / (n - k)).ravel()


def lift_actions(env: RopeEnv, steps: int = 60, dz_m: float = 0.01) -> Iterator[np.ndarray]:
    """Both tools up by ``dz_m`` per step (``checks.straight_lift``), then sideways back and forth."""
    for _ in range(steps):
        yield np.array([0.0, 0.0, dz_m, 0.0, 0.0, dz_m])
    for k in range(40):  # swing the held rope: both tools along +x then -x
        s = 0.01 if (k // 10) % 2 == 0 else -0.01
        yield np.array([s, 0.0, 0.0, s, 0.0, 0.0])


#: fast free-space motion: (control steps, per-step tool displacement in units of 2 cm), clear of
#: the hook (the tools first move out to x ~0.51, beyond the hook's tip at x 0.6)
FAST_LEGS = (
    (12, (-1, 0, 0, -1, 0, 0)), (10, (0, 0, 1, 0, 0, -1)), (20, (0, 0, -1, 0, 0, 1)),
    (10, (0, 0, 1, 0, 0, -1)), (10, (0, 1, 0, 0, 1, 0)), (10, (0, -1, 0, 0, -1, 0)),
    (10, (0, 1, 0, 0, -1, 0)), (10, (0, -1, 0, 0, 1, 0)),
)


def fast_actions(env: RopeEnv, step_m: float = 0.02) -> Iterator[np.ndarray]:
    """Both tools at the 2 cm per-step limit in free space (:data:`FAST_LEGS`, 92 steps): out
    from under the hook, then up and down against each other, sideways together and apart."""
    for n, d in FAST_LEGS:
        for _ in range(n):
            yield step_m * np.asarray(d, dtype=np.float64)


MOTIONS = {"escape": escape_actions, "lift": lift_actions, "fast": fast_actions}


def link_visibility(frame: Frame, links: np.ndarray, radius_m: float) -> np.ndarray:
    """Visible links (n,) bool (see the module doc)."""
    cam = frame.camera
    u, v, z = cam.project(links)
    px = max(1, math.ceil(cam.intrinsics[0, 0] * radius_m / np.max(z)))  # rope radius in pixels
    vis = np.zeros(len(links), dtype=bool)
    depth = np.where(frame.mask & np.isfinite(frame.depth), frame.depth, np.nan)
    for i in range(len(links)):
        if not (z[i] > 0 and 0 <= u[i] < cam.width and 0 <= v[i] < cam.height):
            continue
        ui, vi = int(u[i]), int(v[i])
        win = depth[max(vi - px, 0): vi + px + 1, max(ui - px, 0): ui + px + 1]
        with np.errstate(invalid="ignore"):
            vis[i] = bool(((win >= z[i] - 2 * radius_m) & (win <= z[i] + radius_m)).any())
    return vis


def run_episode(env: RopeEnv, cfg: RopeTrackingConfig, seed: int, motion: str) -> dict[str, np.ndarray]:
    rc = env.config
    est = CDCPDEstimator(rc.n_links, rc.link_length_m, rc.rope_radius_m, cfg)
    obs, info = env.reset(seed=seed)
    est.reset(obs, Sensors(env.render_frame(), {"tools": info["grippers"]}))
    origin = env.camera.origin
    errs, vis, ray_err, tan_err, t_track, t_update, events, contact = [], [], [], [], [], [], [], []
    for u in MOTIONS[motion](env):
        obs, _, _, _, info = env.step(u)
        frame = env.render_frame()
        t0 = time.perf_counter()
        x = est.update(Sensors(frame, {"tools": info["grippers"]}))
        t_update.append(time.perf_counter() - t0)
        t_track.append(est.diagnostics["time_s"])
        contact.append(bool(info["in_contact"]))
        events.append(est.diagnostics["event"])
        true = env.link_positions()
        e = x[: 3 * rc.n_links].reshape(rc.n_links, 3) - true
        ray = true - origin
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        errs.append(np.linalg.norm(e, axis=1))
        ray_err.append((e * ray).sum(1))  # > 0: the estimate lies behind the truth
        tan = np.gradient(true, axis=0)  # (n, 3) the rope's tangents
        tan /= np.linalg.norm(tan, axis=1, keepdims=True)
        tan_err.append(np.abs((e * tan).sum(1)))  # sliding along the rope
        vis.append(link_visibility(frame, true, rc.rope_radius_m))
    return {"err": np.array(errs), "vis": np.array(vis), "ray": np.array(ray_err),
            "tan": np.array(tan_err),
            "t_track": np.array(t_track), "t_update": np.array(t_update), "events": np.array(events),
            "contact": np.array(contact)}


def summarise(name: str, runs: list[dict[str, np.ndarray]]) -> None:
    err = np.concatenate([r["err"].ravel() for r in runs]) * 100
    vis = np.concatenate([r["vis"].ravel() for r in runs])
    ray = np.concatenate([r["ray"].ravel() for r in runs]) * 100
    tan = np.concatenate([r["tan"].ravel() for r in runs]) * 100
    ev = np.concatenate([r["events"] for r in runs])
    tt = np.concatenate([r["t_track"] for r in runs]) * 1e3
    tu = np.concatenate([r["t_update"] for r in runs]) * 1e3
    frames = len(ev)
    touch = np.concatenate([np.repeat(r["contact"], r["err"].shape[1]) for r in runs])
    print(f"{name}: {frames} frames, {vis.mean():.1%} of link-frames visible, "
          f"{touch.mean():.1%} in rope-hook contact")
    for label, sel in (("visible", vis), ("occluded", ~vis), ("all", np.ones_like(vis)),
                       ("free", ~touch), ("contact", touch)):
        if sel.any():
            e = err[sel]
            print(f"  {label:8s} error cm: mean {e.mean():.2f}  p90 {np.percentile(e, 90):.2f}  "
                  f"max {e.max():.2f}")
    if vis.any():
        print(f"  visible, error along the camera ray cm: mean {ray[vis].mean():+.2f}; "
              f"along the rope (|.|): mean {tan[vis].mean():.2f}")
    worst = max(float(r["err"].max(1).mean()) for r in runs) * 100
    print(f"  worst episode's mean over frames of the max link error: {worst:.2f} cm")
    kinds, counts = np.unique(ev, return_counts=True)
    print("  events:", dict(zip(kinds.tolist(), counts.tolist(), strict=True)))
    print(f"  tracker ms/frame: median {np.median(tt):.1f}  p90 {np.percentile(tt, 90):.1f}; "
          f"whole update: median {np.median(tu):.1f}  p90 {np.percentile(tu, 90):.1f}")


def from_runs(folder: str) -> int:
    """Tracking error over the closed-loop episodes under ``folder``: every run folder whose
    steps.csv has both the true state (x*) and the estimate (xe*) and whose estimator is not the
    true state. Per link and step, the distance of the estimated link centre from the simulator's
    (cm), and the tracker's time per frame (ms) and events. (Visibility is not in steps.csv, so
    this view has no visible / occluded split; the scripted episodes above have it.)"""
    import csv
    import json
    from pathlib import Path

    from online_gpis.experiments.run import step_states

    errs, times, events, runs = [], [], {}, 0
    for p in sorted(Path(folder).rglob("steps.csv")):
        conf = json.loads((p.parent / "config.json").read_text())["config"]
        if conf.get("estimator", "true") == "true" or conf.get("task") != "rope":
            continue
        rows = list(csv.DictReader(p.open()))
        if not rows or "xe0" not in rows[0]:
            continue
        n = 3 * int(conf["env"].get("n_links", 25))
        x = step_states(rows, n).reshape(len(rows), -1, 3)
        xe = step_states(rows, n, "xe").reshape(len(rows), -1, 3)
        errs.append(np.linalg.norm(x - xe, axis=-1).ravel() * 100)
        times += [float(r["est_time_s"]) * 1e3 for r in rows if r.get("est_time_s")]
        for r in rows:
            events[r.get("est_event", "")] = events.get(r.get("est_event", ""), 0) + 1
        runs += 1
    if not runs:
        raise SystemExit(f"no tracked rope runs (steps.csv with x* and xe*) under {folder}")
    e = np.concatenate(errs)
    print(f"{runs} tracked episodes under {folder}, {e.size} link-steps")
    print(f"  link error cm: mean {e.mean():.2f}  p90 {np.percentile(e, 90):.2f}  max {e.max():.2f}")
    print(f"  tracker time per frame ms: median {np.median(times):.1f}  p90 {np.percentile(times, 90):.1f}")
    print(f"  events: {dict(sorted(events.items()))}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--from", dest="source", default=None,
                    help="instead of scripted episodes: the tracked closed-loop runs under this folder")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--motions", nargs="+", default=list(MOTIONS), choices=list(MOTIONS))
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="RopeTrackingConfig overrides, e.g. tracker.kernel_scale_m=0.5")
    args = ap.parse_args(argv)
    if args.source is not None:
        return from_runs(args.source)
    cfg = apply_overrides(RopeTrackingConfig(), list(args.set)) if args.set else RopeTrackingConfig()
    print("overrides:", args.set or "none")
    env = RopeEnv()
    try:
        all_runs = []
        for motion in args.motions:
            runs = [run_episode(env, cfg, seed, motion) for seed in range(args.seeds)]
            summarise(f"{motion} (seeds 0-{args.seeds - 1})", runs)
            all_runs += runs
        if len(args.motions) > 1:
            summarise("all", all_runs)
    finally:
        env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
