"""Surface recovery in a run: the task's true obstacles, the metric at the end of an episode (and
every k steps), for ``summary.json`` and ``steps.csv``.

A task that knows its obstacles declares, in its room, ::

    true_obstacles(binding, states, contacts) -> TrueObstacles

(``states`` (T + 1, nx) the true states so far, ``contacts`` (T,) bool the steps in contact):
its boxes without floor and board, the grid box, the clearance of the GPIS's points and which
surface samples count as seen. The metric itself is ``online_gpis.gpis.recovery``.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from online_gpis.control.costs import CostConfig
from online_gpis.gpis.recovery import SurfaceConfig, TrueObstacles, flat_numbers, surface_recovery
from online_gpis.tasks.base import TaskBinding
from online_gpis.tasks.registry import task_room


def knows_obstacles(task: str) -> bool:
    """Whether the room of ``task`` declares ``true_obstacles``."""
    return hasattr(task_room(task), "true_obstacles")


def task_truth(
    task: str, binding: TaskBinding, states: np.ndarray, contacts: np.ndarray
) -> TrueObstacles | None:
    """The task's :class:`TrueObstacles` for an episode so far, or ``None`` (no declaration)."""
    fn = getattr(task_room(task), "true_obstacles", None)
    if fn is None:
        return None
    return fn(binding, np.asarray(states, dtype=np.float64), np.asarray(contacts, dtype=bool))


class SurfaceSettings(Protocol):
    """The run settings the surface-recovery metric reads (fields of ``RunConfig``)."""

    @property
    def task(self) -> str: ...

    @property
    def surface(self) -> SurfaceConfig: ...

    @property
    def cost(self) -> CostConfig: ...


def measure(
    cfg: SurfaceSettings, gpis: Any, binding: TaskBinding, states: np.ndarray, contacts: np.ndarray
) -> dict[str, Any] | None:
    """The surface-recovery numbers of ``gpis`` in a run of ``cfg`` (``None``: the metric is off,
    the task knows no obstacles or the method has no GPIS). ``region`` names the method's own
    region: ``L`` (with uncertainty) or ``L0`` (the ablation)."""
    scfg: SurfaceConfig = cfg.surface
    if not scfg.enabled or gpis is None or not knows_obstacles(cfg.task):
        return None
    truth = task_truth(cfg.task, binding, states, contacts)
    if truth is None:
        return None
    out = surface_recovery(gpis, truth, scfg)
    out["region"] = "L" if cfg.cost.use_uncertainty else "L0"
    return out


def step_columns(result: dict[str, Any] | None) -> dict[str, float]:
    """``steps.csv`` columns of a mid-episode measurement (``surface_L_recall``, ...)."""
    if result is None:
        return {}
    return {**flat_numbers(result), "surface_s": float(result["seconds"])}


# ----------------------------------------------------------------------------- tables

#: the columns of ``online-gpis table --surface``: (header, key in the method's region, scale)
SURFACE_COLUMNS = (
    ("precision", "precision", 1.0),
    ("recall", "recall", 1.0),
    ("recall seen", "recall_seen", 1.0),
    ("recall unseen", "recall_unseen", 1.0),
    ("phantom (cm^2 or cm^3)", "phantom", None),
    ("Chamfer (cm)", "chamfer_m", 100.0),
)


def _phantom(region: dict[str, Any]) -> float | None:
    """Phantom area (cm^2, planar grids) or volume (cm^3)."""
    if "phantom_m2" in region:
        return region["phantom_m2"] * 1e4
    if "phantom_m3" in region:
        return region["phantom_m3"] * 1e6
    return None


def trial_surfaces(sources: list[Any]) -> list[dict[str, Any]]:
    """Every finished trial's ``summary.json`` with a ``surface`` entry under the results
    folders ``sources`` (``<task>/<method>/seed-NNN/`` or run folders themselves), as
    ``{"task", "method", "seed", "overrides", "estimator", "dir", "surface"}``; trials.csv sources carry no
    surface (skipped)."""
    import json
    from pathlib import Path

    out = []
    for src in map(Path, sources):
        if not src.is_dir():
            continue
        found = sorted(set(src.glob("*/*/seed-*/summary.json")) | set(src.glob("summary.json"))
                       | set(src.glob("*/summary.json")))
        for p in found:
            try:
                s = json.loads(p.read_text())
            except (OSError, ValueError):
                continue
            if isinstance(s, dict) and isinstance(s.get("surface"), dict):
                out.append({k: s.get(k) for k in ("task", "method", "seed", "overrides", "estimator")}
                           | {"dir": p.parent, "surface": s["surface"]})
    return out


def surface_table(trials: list[dict[str, Any]]) -> str:
    """Markdown: per (task, method, variant), the median and interquartile range of the method's
    own region's numbers (L for gpis, L0 for the ablation) over its trials. ``variant`` is a
    trial's row label as Table I prints it in brackets (``""``, the defaults, where absent)."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for t in trials:
        key = (str(t["task"]), str(t["method"]), str(t.get("variant") or ""))
        groups.setdefault(key, []).append(t["surface"])
    head = "| task | method | trials | region | " + " | ".join(c[0] for c in SURFACE_COLUMNS) + " |"
    lines = [head, "|" + "---|" * 4 + "---:|" * len(SURFACE_COLUMNS)]
    for (task, method, variant), surfs in sorted(groups.items()):
        region = surfs[0].get("region", "L")
        cells = []
        for _, key, scale in SURFACE_COLUMNS:
            vals = []
            for s in surfs:
                r = s[s.get("region", "L")]
                v = _phantom(r) if key == "phantom" else r.get(key)
                if v is not None:
                    vals.append(v * (scale or 1.0))
            if not vals:
                cells.append("-")
                continue
            q1, med, q3 = np.percentile(vals, [25, 50, 75])
            cells.append(f"{med:.2f} [{q1:.2f}, {q3:.2f}]")
        label = f"{method} [{variant}]" if variant else method
        lines.append(f"| {task} | {label} | {len(surfs)} | {region} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\nmedian [25th, 75th percentile] over the trials\n"


# ----------------------------------------------------------------------------- figure


def plot_surface(path: Any, gpis: Any, truth: TrueObstacles, result: dict[str, Any], use_uncertainty: bool,
                 title: str = "") -> Any:
    """Beside Fig. 2 / Fig. 4: the method's learned region (L, or L0 for the ablation) coloured by
    its distance to H, H outlined, H's surface samples marked recovered or missed (seen: dots,
    unseen: crosses). A planar grid is drawn in its plane; a 3-D one from the front (x-z) and the
    side (y-z)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch
    from scipy.spatial import cKDTree

    from online_gpis.gpis.recovery import grid_fields, grid_points

    res = result["grid"]["resolution_m"]
    grid, shape = grid_points(truth.lo, truth.hi, res)
    upper, mean = grid_fields(gpis, grid)
    cells = grid[(upper if use_uncertainty else mean) <= 0]
    dist = truth.signed_distance(torch.as_tensor(cells)).numpy().clip(min=0) if len(cells) else np.zeros(0)
    s = truth.surface
    hit = (cKDTree(cells).query(s)[0] <= result["d_m"]) if len(cells) and len(s) else np.zeros(len(s), bool)
    planar = sum(n == 1 for n in shape) == 1
    views = [(0, 1, "plane of motion (x-y)")] if planar else [(0, 2, "front (x-z)"), (1, 2, "side (y-z)")]
    fig, axes = plt.subplots(1, len(views), figsize=(6.2 * len(views), 5.2), squeeze=False)
    region = "L (mu + Z sigma <= 0)" if use_uncertainty else "L0 (mu <= 0)"
    sc = None
    for ax, (a, b, name) in zip(axes[0], views, strict=True):
        for seen, mk in ((True, "."), (False, "x")):
            for ok, col in ((True, "#2ca02c"), (False, "#d62728")):
                m = (truth.seen == seen) & (hit == ok)
                if m.any():
                    ax.scatter(s[m, a], s[m, b], c=col, marker=mk, s=3, lw=0.4, alpha=0.5,
                               label=f"H surface, {'seen' if seen else 'unseen'}, "
                                     f"{'recovered' if ok else 'missed'}")
        order = np.argsort(-dist)  # near cells drawn last (on top)
        if len(cells):
            sc = ax.scatter(cells[order, a], cells[order, b], c=100 * dist[order], cmap="viridis_r", vmin=0,
                            vmax=100 * 2 * result["phantom_m"], s=8 if planar else 6, marker="s", lw=0,
                            alpha=0.9)
        ax.set_xlim(truth.lo[a], truth.hi[a])
        ax.set_ylim(truth.lo[b], truth.hi[b])
        ax.set_aspect("equal")
        ax.set_title(name, fontsize=9)
    axes[0][0].legend(loc="lower left", fontsize=6)
    if sc is not None:
        fig.colorbar(sc, ax=axes[0].tolist(), label=f"{region}: distance to H (cm)", shrink=0.8)
    r = result["L" if use_uncertainty else "L0"]

    def fmt(v: Any) -> str:
        return "-" if v is None else f"{v:.2f}"

    fig.suptitle(f"{title}\n{region}: precision {fmt(r['precision'])}, recall {fmt(r['recall'])} (seen "
                 f"{fmt(r['recall_seen'])}, unseen {fmt(r['recall_unseen'])}), Chamfer "
                 f"{fmt(None if r['chamfer_m'] is None else 100 * r['chamfer_m'])} cm", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
