"""Free-space rope dynamics data from floating grippers, for learning the nominal dynamics f.

The scene holds only the rope (no floor, hook or robot) and two mocap grippers welded to its
ends, with the task's rope physics and weld. A trajectory starts from a straight rope at a random
place and yaw, moves the grippers to random positions in the workspace and lets the rope settle,
then takes ``steps`` random control steps: each gripper keeps its previous displacement with
probability ``keep_prob``, else draws a new direction (uniform on the sphere) and a magnitude up
to ``step_limit_m``; a move that would leave the workspace box or spread the grippers beyond
``max_separation_m`` is redrawn (a gripper that finds no valid move in 10 draws stays put).
Within a control step the mocap targets are interpolated over the ``substeps`` physics steps.

    python -m online_gpis.tasks.rope.data --n-traj 20 --steps 100 --seed 0 --out rope_data.npz
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from online_gpis.tasks.rope import scene
from online_gpis.tasks.rope.config import RopeConfig

_GRIPPERS = ("gripper/left", "gripper/right")


class RopeDynamicsData(NamedTuple):
    """Transitions ``(X, u) -> X_next`` (float64), states as in ``RopeEnv`` (links then grippers).

    Attributes:
        X: (N, 81) link centres (75) then left and right gripper positions (6), m.
        u: (N, 6) gripper displacements (m).
        X_next: (N, 81) the state after the step.
        episode: (N,) trajectory index of each transition.
    """

    X: np.ndarray
    u: np.ndarray
    X_next: np.ndarray
    episode: np.ndarray


def build_free_rope_model(cfg: RopeConfig) -> mujoco.MjModel:
    """The rope and two mocap grippers welded to its ends, nothing else."""
    spec = scene.new_spec(cfg, "free_rope")
    half = cfg.rope_length_m / 2
    for name, y in zip(_GRIPPERS, (half, -half), strict=True):
        body = spec.worldbody.add_body(name=name, mocap=True, pos=(cfg.start_x_m, y, cfg.start_z_m))
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=(0.015, 0.0, 0.0), contype=0,
                      conaffinity=0, group=scene.GROUP_ROBOT, rgba=(0.2, 0.2, 0.2, 1.0))
    scene.add_rope(spec, cfg, np.array([cfg.start_x_m, half, cfg.start_z_m]))
    scene.add_tool_welds(spec, cfg, *_GRIPPERS)
    return spec.compile()


class FreeRope:
    """The floating-gripper rope simulation (no obstacles).

    Args:
        config: rope physics and workspace numbers (``RopeConfig``; only the rope, weld,
            simulation and workspace fields are used).
    """

    def __init__(self, config: RopeConfig | None = None) -> None:
        self.config = cfg = RopeConfig() if config is None else config
        self.model = build_free_rope_model(cfg)
        self.data = mujoco.MjData(self.model)
        self.ids = scene.RopeIds.from_model(self.model, cfg.n_links, with_hook=False)
        m = self.model
        self._mocap = np.array([m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, g)]
                                for g in _GRIPPERS])
        self._root_qadr = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "rope/free")]
        self.low = np.array(cfg.workspace_low)
        self.high = np.array(cfg.workspace_high)

    @property
    def grippers(self) -> np.ndarray:
        """Gripper positions (2, 3), m."""
        return self.data.mocap_pos[self._mocap].copy()

    def state(self) -> np.ndarray:
        """State (81,): link centres then gripper positions."""
        links = self.data.xipos[self.ids.link_bodies]
        return np.concatenate([links.ravel(), self.grippers.ravel()])

    def place_straight(self, centre: np.ndarray, yaw: float) -> None:
        """Reset to a straight rope centred at ``centre`` (3,), rotated by ``yaw`` about z (rad)."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        half = self.config.rope_length_m / 2
        axis = np.array([-np.sin(yaw), np.cos(yaw), 0.0])  # the rope's +y (link 0 side)
        left, right = centre + half * axis, centre - half * axis
        d.qpos[self._root_qadr:self._root_qadr + 3] = left
        d.qpos[self._root_qadr + 3:self._root_qadr + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        quat = d.qpos[self._root_qadr + 3:self._root_qadr + 7].copy()
        d.mocap_pos[self._mocap] = np.stack([left, right])
        d.mocap_quat[self._mocap] = quat
        mujoco.mj_forward(m, d)

    def move(self, delta: np.ndarray) -> bool:
        """One control step: grippers displaced by ``delta`` (2, 3) m, interpolated over substeps.

        Returns False if the simulation went unstable (MuJoCo then resets it).
        """
        m, d = self.model, self.data
        p0 = self.grippers
        n = self.config.substeps
        bad = mujoco.mjtWarning.mjWARN_BADQACC
        before = d.warning[bad].number
        for k in range(1, n + 1):
            d.mocap_pos[self._mocap] = p0 + delta * (k / n)
            mujoco.mj_step(m, d)
        return d.warning[bad].number == before

    def valid(self, grippers: np.ndarray) -> bool:
        """Grippers (2, 3) inside the workspace and no farther apart than ``max_separation_m``."""
        inside = bool(((grippers >= self.low) & (grippers <= self.high)).all())
        return inside and float(np.linalg.norm(grippers[0] - grippers[1])) <= self.config.max_separation_m


def _random_delta(rng: np.random.Generator, limit: float) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v) * rng.uniform(0.0, limit)


def _episode(sim: FreeRope, rng: np.random.Generator, steps: int, step_limit_m: float,
             keep_prob: float, settle_steps: int, xs: np.ndarray, us: np.ndarray,
             xn: np.ndarray) -> bool:
    """Fill ``xs`` (steps, 81), ``us`` (steps, 6), ``xn`` (steps, 81) with one trajectory.

    Returns False (contents invalid) if the simulation went unstable.
    """
    cfg = sim.config
    # random start: a straight rope, then the grippers to random valid positions, settle;
    # grippers stay world-aligned, as the robot's tools in RopeEnv (yaw 0)
    sim.place_straight(rng.uniform(sim.low, sim.high), 0.0)
    while True:
        goal = rng.uniform(sim.low, sim.high, size=(2, 3))
        if 0.2 <= float(np.linalg.norm(goal[0] - goal[1])) <= cfg.max_separation_m:
            break
    start = sim.grippers
    n_in = int(np.ceil(np.linalg.norm(goal - start, axis=1).max() / step_limit_m))
    ok = True
    for _ in range(n_in):
        ok &= sim.move((goal - start) / n_in)
    for _ in range(settle_steps):
        ok &= sim.move(np.zeros((2, 3)))
    delta = np.zeros((2, 3))
    for t in range(steps):
        g = sim.grippers
        for i in range(2):
            keep = t > 0 and rng.uniform() < keep_prob
            for _ in range(10):
                cand = delta[i] if keep else _random_delta(rng, step_limit_m)
                trial = g.copy()
                trial[i] = g[i] + cand
                if sim.valid(trial):
                    delta[i] = cand
                    break
                keep = False
            else:
                delta[i] = 0.0
        # the two grippers were checked one at a time; check the pair (separation) once more
        if not sim.valid(g + delta):
            delta[:] = 0.0
        xs[t] = sim.state()
        us[t] = delta.ravel()
        ok &= sim.move(delta.copy())
        xn[t] = sim.state()
    return bool(ok)


def collect_rope_dynamics(
    n_traj: int,
    steps: int,
    seed: int,
    step_limit_m: float = 0.02,
    progress: Callable[[int, int], None] | None = None,
    config: RopeConfig | None = None,
    keep_prob: float = 0.7,
    settle_steps: int = 20,
) -> RopeDynamicsData:
    """Random free-space trajectories of the floating-gripper rope (see the module docstring).

    Args:
        n_traj: number of trajectories.
        steps: control steps recorded per trajectory.
        seed: seed of the numpy generator (the simulation itself is deterministic).
        step_limit_m: largest gripper displacement per step (m, Euclidean norm per gripper).
        progress: called as ``progress(done, n_traj)`` after each trajectory.
        config: rope physics and workspace (``None``: ``RopeConfig()``).
        keep_prob: probability that a gripper repeats its previous displacement.
        settle_steps: control steps holding the grippers at the random start positions before
            recording (they get there from the straight start at ``step_limit_m`` per step).

    Returns:
        ``RopeDynamicsData`` with ``N = n_traj * steps`` transitions.
    """
    if n_traj < 1 or steps < 1:
        raise ValueError(f"n_traj and steps must be >= 1, got {n_traj}, {steps}")
    if not step_limit_m > 0 or not 0.0 <= keep_prob <= 1.0:
        raise ValueError(f"need step_limit_m > 0 and keep_prob in [0, 1], got {step_limit_m}, {keep_prob}")
    rng = np.random.default_rng(seed)
    sim = FreeRope(config)
    cfg = sim.config
    nx = 3 * cfg.n_links + 6
    xs = np.zeros((n_traj, steps, nx))
    us = np.zeros((n_traj, steps, 6))
    xn = np.zeros((n_traj, steps, nx))
    for ep in range(n_traj):
        for _ in range(10):  # an episode that goes unstable is drawn again
            if _episode(sim, rng, steps, step_limit_m, keep_prob, settle_steps, xs[ep], us[ep], xn[ep]):
                break
        else:
            raise RuntimeError("the rope simulation went unstable in 10 draws of one episode")
        if progress is not None:
            progress(ep + 1, n_traj)
    episode = np.repeat(np.arange(n_traj), steps)
    return RopeDynamicsData(xs.reshape(-1, nx), us.reshape(-1, 6), xn.reshape(-1, nx), episode)


def save_npz(path: str | Path, data: RopeDynamicsData, **meta: object) -> None:
    """Write ``data`` (and plain ``meta`` values) to a compressed ``.npz``."""
    np.savez_compressed(path, **data._asdict(), **{k: np.asarray(v) for k, v in meta.items()})


def main(argv: list[str] | None = None) -> int:
    """Command line: collect trajectories and write them to an ``.npz`` file."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n-traj", type=int, required=True)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--step-limit-m", type=float, default=0.02)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()

    def report(done: int, total: int) -> None:
        if done % max(1, total // 20) == 0 or done == total:
            print(f"{done}/{total} trajectories, {time.perf_counter() - t0:.0f} s", flush=True)

    data = collect_rope_dynamics(args.n_traj, args.steps, args.seed, args.step_limit_m, report)
    save_npz(args.out, data, seed=args.seed, step_limit_m=args.step_limit_m)
    print(f"wrote {len(data.X)} transitions to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
