"""The peg tasks' room: the binding to the PyBullet env and the Fig. 2 plot (their settings,
Table II's peg column, are :mod:`online_gpis.settings`'s).

The paper's peg tasks use no visual data (IV.A): the binding has no camera, so no visual labels
and no voxel prior (``gpis.prior=voxel`` is refused with a message that says why).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from online_gpis.config import ConfigError, from_dict
from online_gpis.tasks.base import EpisodeRecord, TaskBinding, TaskSettings

#: the board of each peg task (its shipped layout; the task registry's ``kwargs`` say the same,
#: tests/experiments/test_registry.py checks it): the room builds its env without the registry
LAYOUTS = {"peg-u": "peg-u", "peg-i": "peg-i", "peg-t": "peg-t"}
def position_components(x: torch.Tensor) -> torch.Tensor:
    """(..., nx) -> (..., 1, 3): the R^3 position is the only component (n = 1)."""
    return x[..., :3].unsqueeze(-2)


def check_env_options(env: dict[str, Any], max_steps: int) -> None:
    """``env`` (a run's ``--set env.<key>=...`` options) holds ``PegConfig`` fields with valid
    values; the step budget is the run's own. Raises :class:`ConfigError` naming the field."""
    from online_gpis.tasks.peg.config import PegConfig

    if "max_steps" in env:
        raise ConfigError("env.max_steps: set the step budget with max_steps (--max-steps)")
    from_dict(PegConfig, {**env, "max_steps": max_steps}, _prefix="env.")


def validate(cfg: TaskSettings) -> None:
    """The run's env options, before anything runs or is written (:func:`check_env_options`)."""
    check_env_options(dict(cfg.env), cfg.max_steps)


def bind(cfg: TaskSettings) -> TaskBinding:
    """The PyBullet env of ``cfg.task`` (or ``cfg.layout``) and the shipped free-space MLP."""
    from online_gpis.dynamics.peg import load_peg_dynamics
    from online_gpis.tasks.peg.env import make_peg_env

    check_env_options(dict(cfg.env), cfg.max_steps)
    if cfg.layout is None and cfg.task not in LAYOUTS:
        raise ValueError(f"task {cfg.task!r} has no board of its own; give a layout")
    layout = cfg.layout if cfg.layout is not None else LAYOUTS[cfg.task]
    env = make_peg_env(layout=layout, max_steps=cfg.max_steps, **dict(cfg.env))
    model = load_peg_dynamics().to(device=cfg.device, dtype=cfg.mppi.torch_dtype).eval()
    return TaskBinding(env, model.predict, position_components, torch.tensor([0]), nx=5, nu=2)


def episode_title(record: EpisodeRecord) -> str:
    """The record's title; a run on a layout file (``cfg.layout``) is named after the file's
    stem, its task (whose defaults it ran with) in brackets: ``my_room (peg-t) / gpis / ...``."""
    cfg = record.cfg
    layout = getattr(cfg, "layout", None)
    if layout is None:
        return record.title
    stem, head = Path(layout).stem, f"{cfg.task} / "
    rest = record.title[len(head):] if record.title.startswith(head) else record.title
    return f"{stem} ({cfg.task}) / {rest}"


def plot_episode(path: Path, record: EpisodeRecord) -> list[Path]:
    """The paper's Fig. 2: walls, trajectory, learned surface, obstacle points with gradients."""
    from online_gpis.viz.planar import plot_planar_episode

    walls = [b.corners_xy() for b in record.binding.env.layout.boxes]
    gpis = record.gpis
    return [
        plot_planar_episode(
            path, record.states, walls, goal=record.goals[0], gpis=gpis, title=episode_title(record),
            use_uncertainty=record.cfg.cost.use_uncertainty,
        )
    ]


#: H for the surface-recovery metric (experiments/surface.py)
from online_gpis.tasks.truth import peg_true_obstacles as true_obstacles  # noqa: E402, F401
