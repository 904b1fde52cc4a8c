"""Planar episode plots (the paper's Fig. 2 style): walls, trajectory, learned surface, O + arrows.

Used by the tasks whose motion is planar (the peg tasks, the point task).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch


def plot_planar_episode(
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
