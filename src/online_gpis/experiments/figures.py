"""The paper's Fig. 2 style plot of one episode: walls, trajectory, learned surface, O + arrows."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch


def plot_episode(
    path: str | Path,
    traj: np.ndarray,
    walls_xy: list[np.ndarray],
    goal: np.ndarray,
    gpis: Any | None = None,
    title: str = "",
    use_uncertainty: bool = True,
    resolution: int = 160,
) -> Path:
    """Plot a planar episode.

    Args:
        traj: (T + 1, >= 3) states; columns 0, 1, 2 are x, y, z (m).
        walls_xy: polygons (4, 2) of the true walls (drawn as outlines: the controller never saw them).
        goal: (3,) goal.
        gpis: the learned GPIS; its surface is drawn on the plane z = the trajectory's median z:
            the region where mu + Z sigma <= 0 (``use_uncertainty``) or mu <= 0, in purple.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    traj = np.asarray(traj)
    fig, ax = plt.subplots(figsize=(6.0, 5.5))
    pts = [traj[:, :2], np.asarray(goal)[None, :2]] + [w for w in walls_xy]
    allp = np.concatenate(pts)
    lo, hi = allp.min(0) - 0.06, allp.max(0) + 0.06
    span = (hi - lo).max()
    centre = (hi + lo) / 2
    lo, hi = centre - span / 2, centre + span / 2
    if gpis is not None:
        z = float(np.median(traj[:, 2]))
        xs = np.linspace(lo[0], hi[0], resolution)
        ys = np.linspace(lo[1], hi[1], resolution)
        gx, gy = np.meshgrid(xs, ys)
        q = torch.as_tensor(np.stack([gx, gy, np.full_like(gx, z)], -1), dtype=torch.float64)
        post = gpis.posterior(q, var="all" if use_uncertainty else "none")
        field = (post.upper if use_uncertainty else post.mean).numpy()
        ax.contourf(gx, gy, field, levels=[-1e9, 0.0], colors=["#9b59b6"], alpha=0.45)
        ax.contour(gx, gy, field, levels=[0.0], colors=["#6c3483"], linewidths=1.0)
        o, og = gpis.obstacle_set(use_uncertainty=use_uncertainty)
        if o.shape[0]:
            o, og = o.numpy(), og.numpy()
            d = og[:, :2] / np.maximum(np.linalg.norm(og[:, :2], axis=1, keepdims=True), 1e-12)
            ax.quiver(o[:, 0], o[:, 1], d[:, 0], d[:, 1], color="#e84393", scale=25, width=0.004,
                      label=f"obstacle points |O|={o.shape[0]}")
    for w in walls_xy:
        ax.add_patch(Polygon(w, closed=True, fill=False, edgecolor="k", linewidth=1.5))
    ax.plot(traj[:, 0], traj[:, 1], "-", color="#1f77b4", linewidth=1.2, label="trajectory")
    ax.plot(traj[0, 0], traj[0, 1], "o", color="#2ca02c", markersize=9, label="start")
    ax.plot(traj[-1, 0], traj[-1, 1], "*", color="#1f3fb4", markersize=14, label="end")
    ax.plot(goal[0], goal[1], "x", color="#2ca02c", markersize=10, mew=2, label="goal")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def replot_trial(trial_dir: str | Path, path: str | Path | None = None, resolution: int = 160) -> Path:
    """Redraw a finished trial's Fig. 2 style plot from its run folder alone.

    Reads ``config.json`` (task, layout, seed, GPIS and cost settings), ``steps.csv`` (the
    states), ``summary.json`` (outcome) and, when present, ``gpis.npz`` (the final data and
    hyperparameters, factorised without a refit). The start state and goal come from resetting
    the task with the trial's seed, so the layout must still load.

    Args:
        trial_dir: a trial's folder, e.g. ``results/peg/peg-u/tampc/seed-003``.
        path: image to write; default ``<trial_dir>/figure.png``.
        resolution: grid points per axis for the surface.
    """
    import csv
    import json

    from online_gpis.config import from_dict
    from online_gpis.experiments.run import RunConfig, bind_task
    from online_gpis.gpis.model import GPIS

    trial = Path(trial_dir)
    for name in ("config.json", "steps.csv", "summary.json"):
        if not (trial / name).is_file():
            raise FileNotFoundError(f"{trial} is not a finished run folder: {name} is missing")
    cfg = from_dict(RunConfig, json.loads((trial / "config.json").read_text())["config"])
    summary = json.loads((trial / "summary.json").read_text())
    with open(trial / "steps.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    binding = bind_task(cfg)
    try:
        obs, _ = binding.env.reset(seed=cfg.seed)
        goal = np.asarray(binding.env.goal, dtype=np.float64)
    finally:
        close = getattr(binding.env, "close", None)
        if close is not None:
            close()
    nx = binding.nx
    states = [np.asarray(obs, dtype=np.float64)[:nx]]
    states += [np.array([float(r[f"x{i}"]) for i in range(nx)]) for r in rows]
    gpis = None
    if (trial / "gpis.npz").is_file():
        gpis = GPIS.load_npz(str(trial / "gpis.npz"), cfg.gpis)
        if len(gpis) == 0:
            gpis = None
    outcome = "success" if summary.get("success") else "failure"
    return plot_episode(
        path if path is not None else trial / "figure.png", np.stack(states), binding.walls_xy, goal,
        gpis=gpis, title=f"{cfg.task} / {cfg.method} / seed {cfg.seed}: {outcome} in "
        f"{summary.get('steps')} steps", use_uncertainty=cfg.cost.use_uncertainty,
        resolution=resolution,
    )
