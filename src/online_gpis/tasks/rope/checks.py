"""Scripted rollouts and the measurements that ``docs/rope_task.md`` reports.

    python -m online_gpis.tasks.rope.checks --seeds 5

prints, per seed, the straight lift (closest approach of the rope centre to the goal), the
scripted escape (step of success), the force-limit check (highest rope centre with the workspace
opened to z 1.4), the camera fractions, and timings per control step.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from online_gpis.tasks.rope import scene  # noqa: E402
from online_gpis.tasks.rope.env import RopeEnv, make_rope_env  # noqa: E402

#: the escape's legs: (control steps, tool targets (2, 3) as a function of the commanded tools)
ESCAPE_LEGS = (
    (30, lambda p: np.array([[0.45, p[0, 1], 0.70], [0.45, p[1, 1], 0.70]])),
    (48, lambda p: np.array([[0.45, 0.45, 1.15], [0.45, -0.45, 1.15]])),
    (30, lambda p: np.array([[0.75, 0.45, 1.15], [0.75, -0.45, 1.15]])),
)


def scripted_escape(env: RopeEnv, seed: int, frame_every: int = 0) -> tuple[int | None, list[dict]]:
    """Reset with ``seed`` and run the escape: -x to x 0.45 at z 0.70 (30 steps), up to z 1.15
    spreading to y +-0.45 (48 steps), +x to 0.75 (30 steps), in equal increments.

    Returns the step of success (``None``: never) and the step infos; with ``frame_every > 0``
    each ``frame_every``-th info holds ``"visible_rope"``, the visible fraction of the rope.
    """
    env.reset(seed=seed)
    infos: list[dict[str, Any]] = []
    step = 0
    for n, target in ESCAPE_LEGS:
        goal = target(env.commanded_tools)
        for k in range(n):
            u = (goal - env.commanded_tools) / (n - k)
            _, _, terminated, _, info = env.step(u.ravel())
            step += 1
            if frame_every and step % frame_every == 0:
                info["visible_rope"] = rope_visibility(env)
            infos.append(info)
            if terminated:
                return step, infos
    return None, infos


def straight_lift(env: RopeEnv, seed: int, steps: int = 150, dz_m: float = 0.01,
                  frame_every: int = 0) -> list[dict]:
    """Reset with ``seed`` and raise both tools by ``dz_m`` per step; the step infos."""
    env.reset(seed=seed)
    infos = []
    for k in range(1, steps + 1):
        _, _, _, _, info = env.step(np.array([0.0, 0.0, dz_m, 0.0, 0.0, dz_m]))
        if frame_every and k % frame_every == 0:
            info["visible_rope"] = rope_visibility(env)
        infos.append(info)
    return infos


def rope_visibility(env: RopeEnv, with_robot: bool = True) -> float:
    """Fraction of the rope's pixels (rendered alone) that the fixed camera sees in the scene."""
    alone = np.isin(env.render_depth_and_segmentation((scene.GROUP_ROPE,))[1], env.ids.link_geoms)
    groups = [scene.GROUP_STATIC, scene.GROUP_ROPE, scene.GROUP_BARRIER, scene.GROUP_ARM_TOP]
    if with_robot:
        groups.append(scene.GROUP_ROBOT)
    seen = np.isin(env.render_depth_and_segmentation(tuple(groups))[1], env.ids.link_geoms)
    return float((seen & alone).sum() / max(alone.sum(), 1))


def barrier_hidden_fractions(env: RopeEnv) -> dict[str, float]:
    """Fraction of the arm-top and tip pixels (seen without the barrier) hidden by the barrier."""
    import mujoco

    without = env.render_depth_and_segmentation((scene.GROUP_STATIC, scene.GROUP_ARM_TOP))[1]
    with_b = env.render_depth_and_segmentation(
        (scene.GROUP_STATIC, scene.GROUP_BARRIER, scene.GROUP_ARM_TOP))[1]
    out = {}
    for name in (scene.ARM_TOP_GEOM, scene.TIP_GEOM, "hook/pole"):
        gid = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, name)
        seen = without == gid
        out[name] = float((with_b[seen] != gid).mean()) if seen.any() else float("nan")
        out[name + " pixels"] = int(seen.sum())
    return out


def force_limit_check(seed: int, z_m: float = 1.3, steps: int = 60, **overrides: Any) -> dict[str, float]:
    """Hold the hooked rope and command the tools up to ``z_m`` with the workspace opened to 1.4.

    Returns the highest rope-centre z, the deepest rope-hook penetration (m), the final
    commanded and actual tool heights and the largest stretch.
    """
    env = make_rope_env(workspace_high=(0.90, 0.55, 1.40), **overrides)
    try:
        env.reset(seed=seed)
        highest, deepest, stretch = -np.inf, 0.0, 0.0
        goal = np.array([[0.75, 0.3, z_m], [0.75, -0.3, z_m]])
        info: dict[str, Any] = {}
        for _ in range(steps):
            u = np.clip(goal - env.commanded_tools, -0.02, 0.02)
            obs, _, _, _, info = env.step(u.ravel())
            highest = max(highest, float(obs[3 * env.centre_link + 2]))
            stretch = max(stretch, info["max_stretch"])
            d = env.data
            for i in range(d.ncon):
                c = d.contact[i]
                if env.ids.is_hook_geom[c.geom[0]] or env.ids.is_hook_geom[c.geom[1]]:
                    deepest = max(deepest, -float(c.dist))
        return {"highest_centre_z": highest, "deepest_penetration_m": deepest,
                "commanded_z": float(info["commanded"][:, 2].min()),
                "actual_z": float(info["grippers"][:, 2].max()), "max_stretch": stretch}
    finally:
        env.close()


def timings(env: RopeEnv, n: int = 30) -> dict[str, float]:
    """Milliseconds per physics step, IK solve, control step, ``render_frame`` and RGB frame."""
    import mujoco

    env.reset(seed=0)
    out = {}
    t = time.perf_counter()
    for _ in range(10 * n):
        mujoco.mj_step(env.model, env.data)
    out["physics_step_ms"] = (time.perf_counter() - t) / (10 * n) * 1e3
    env.reset(seed=0)
    t = time.perf_counter()
    for _ in range(n):
        env.ik.solve(env.joint_targets, env.commanded_tools + 0.01)
    out["ik_solve_ms"] = (time.perf_counter() - t) / n * 1e3
    t = time.perf_counter()
    for _ in range(n):
        env.step(np.array([0.0, 0.0, 0.005, 0.0, 0.0, 0.005]))
    out["control_step_ms"] = (time.perf_counter() - t) / n * 1e3
    env.render_frame()
    t = time.perf_counter()
    for _ in range(n):
        env.render_frame()
    out["render_frame_ms"] = (time.perf_counter() - t) / n * 1e3
    env.render_rgb("fixed", 640, 480)
    t = time.perf_counter()
    for _ in range(5):
        env.render_rgb("fixed", 640, 480)
    out["rgb_640x480_ms"] = (time.perf_counter() - t) / 5 * 1e3
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Measure the rope task's physical and camera checks.")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--frame-every", type=int, default=5, help="visibility render every N steps")
    args = ap.parse_args(argv)
    env = make_rope_env()
    obs, _ = env.reset(seed=0)
    print(f"settled start (seed 0): centre link z {obs[3 * env.centre_link + 2]:.3f} m")
    print("barrier, hidden fractions:", barrier_hidden_fractions(env))
    print(f"rope visible at start: {rope_visibility(env):.3f} (robot hidden: "
          f"{rope_visibility(env, with_robot=False):.3f})")
    for seed in range(args.seeds):
        lift = straight_lift(env, seed, frame_every=args.frame_every)
        vis_l = [i["visible_rope"] for i in lift if "visible_rope" in i]
        step, esc = scripted_escape(env, seed, frame_every=args.frame_every)
        vis_e = [i["visible_rope"] for i in esc if "visible_rope" in i]
        print(f"seed {seed}: lift closest {min(i['distance'] for i in lift):.3f} m, stretch "
              f"{max(i['max_stretch'] for i in lift):.4f}, rope visible mean {np.mean(vis_l):.3f}; "
              f"escape success at step {step}, stretch {max(i['max_stretch'] for i in esc):.4f}, "
              f"ik clipped {sum(i['ik_clipped'] for i in esc)}, rope visible mean "
              f"{np.mean(vis_e):.3f} min {np.min(vis_e):.3f}")
    print("force limits (workspace to z 1.4, command z 1.3):", force_limit_check(0))
    print("same with 100x force limits:",
          force_limit_check(0, **{"robot.force_limit_nm": [4000.0, 1200.0, 800.0, 300.0]}))
    print("timings:", {k: round(v, 2) for k, v in timings(env).items()})
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
