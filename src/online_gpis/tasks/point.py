"""A planar point robot among box walls: a simulator-free task for tests and quick experiments.

The state is the point's position (x, y, z) with z constant; the control u in [-1, 1]^2 moves it
by ``step_m * u``. Walls are axis-aligned boxes in the plane (inflated by ``radius``); a move that
would enter a wall is resolved axis by axis (x first, then y), so the point stops at a wall and
slides along it. The nominal model ``x + step_m * u`` ignores the walls, as the peg's does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from online_gpis.config import ConfigError, apply_overrides, check, from_dict
from online_gpis.tasks.base import EpisodeRecord, TaskBinding, TaskSettings


@dataclass(frozen=True)
class PointConfig:
    start: tuple[float, float] = (0.0, -0.05)
    goal: tuple[float, float] = (0.0, 0.2)
    #: walls as (x_min, x_max, y_min, y_max)
    walls: tuple[tuple[float, float, float, float], ...] = ((-0.12, 0.12, 0.07, 0.10),)
    z: float = 0.1
    step_m: float = 0.03
    radius: float = 0.015
    goal_radius: float = 0.02
    max_steps: int = 200

    def __post_init__(self) -> None:
        check(self.step_m > 0, "step_m must be > 0")
        check(self.radius >= 0, f"radius must be >= 0, got {self.radius}")
        check(self.goal_radius > 0, f"goal_radius must be > 0, got {self.goal_radius}")
        check(self.max_steps >= 1, f"max_steps must be >= 1, got {self.max_steps}")
        for w in self.walls:
            check(len(w) == 4 and w[0] < w[1] and w[2] < w[3], f"bad wall {w}")
        check(not self._blocked(np.array(self.start)), f"start {self.start} is inside a wall")
        check(not self._blocked(np.array(self.goal)), f"goal {self.goal} is inside a wall")

    def _blocked(self, p: np.ndarray) -> bool:
        r = self.radius
        return any(
            w[0] - r < p[0] < w[1] + r and w[2] - r < p[1] < w[3] + r for w in self.walls
        )


class PointEnv(gym.Env):
    """Gymnasium env of :class:`PointConfig`; obs = (x, y, z)."""

    def __init__(self, cfg: PointConfig | None = None) -> None:
        self.cfg = cfg or PointConfig()
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float64)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
        self._p = np.zeros(2)
        self._t = 0

    @property
    def goal(self) -> np.ndarray:
        return np.array([*self.cfg.goal, self.cfg.z])

    def _obs(self) -> np.ndarray:
        return np.array([self._p[0], self._p[1], self.cfg.z])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._p = np.array(self.cfg.start, dtype=np.float64)
        self._t = 0
        return self._obs(), {"success": False}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,) or not np.isfinite(a).all():
            raise ValueError(f"action must be 2 finite numbers, got {action!r}")
        d = np.clip(a, -1.0, 1.0) * self.cfg.step_m
        contact = False
        for axis in (0, 1):
            trial = self._p.copy()
            trial[axis] += d[axis]
            if self.cfg._blocked(trial):
                contact = True
            else:
                self._p = trial
        self._t += 1
        dist = float(np.linalg.norm(self._p - np.array(self.cfg.goal)))
        success = dist < self.cfg.goal_radius
        truncated = self._t >= self.cfg.max_steps and not success
        info = {"success": success, "in_contact": contact, "distance": dist}
        return self._obs(), -dist, success, truncated, info


def point_nominal_dynamics(step_m: float = 0.03):
    """f(X (B, 3), u (B, 2)) -> (B, 3): free-space motion, walls ignored."""

    def f(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        dx = torch.zeros_like(x)
        dx[..., :2] = step_m * u.clamp(-1.0, 1.0)
        return x + dx

    return f


# ----------------------------------------------------------------------------- the task's room


def make_point_env(max_steps: int = 200, **overrides: Any) -> PointEnv:
    """Factory of the registry: ``PointEnv`` with :class:`PointConfig` field overrides."""
    cfg = PointConfig(max_steps=max_steps)
    if overrides:
        cfg = apply_overrides(cfg, overrides)
    return PointEnv(cfg)


def point_config(cfg: TaskSettings) -> PointConfig:
    """The env config of a run: ``cfg.env`` (``PointConfig`` fields, validated) with the run's
    step budget; raise :class:`ConfigError` naming the field."""
    env = dict(cfg.env)
    if "max_steps" in env:
        raise ConfigError("env.max_steps: set the step budget with max_steps (--max-steps)")
    return from_dict(PointConfig, {**env, "max_steps": cfg.max_steps}, _prefix="env.")


def validate(cfg: TaskSettings) -> None:
    """The run's env options (``--set env.<key>=...``) are ``PointConfig`` fields with valid
    values, before anything runs or is written."""
    point_config(cfg)


def bind(cfg: TaskSettings) -> TaskBinding:
    """The point env; its nominal model is exact free-space motion."""
    env = PointEnv(point_config(cfg))
    return TaskBinding(
        env, point_nominal_dynamics(env.cfg.step_m),
        lambda x: x[..., :3].unsqueeze(-2), torch.tensor([0]), nx=3, nu=2,
    )


def plot_episode(path: Path, record: EpisodeRecord) -> list[Path]:
    """Fig. 2 style: walls, trajectory, learned surface."""
    from online_gpis.viz.planar import plot_planar_episode

    cfg = record.binding.env.cfg
    walls = [np.array([[w[0], w[2]], [w[1], w[2]], [w[1], w[3]], [w[0], w[3]]]) for w in cfg.walls]
    return [
        plot_planar_episode(
            path, record.states, walls, goal=record.goals[0], gpis=record.gpis, title=record.title,
            use_uncertainty=record.cfg.cost.use_uncertainty,
        )
    ]


#: H for the surface-recovery metric (experiments/surface.py)
from online_gpis.tasks.truth import point_true_obstacles as true_obstacles  # noqa: E402, F401
