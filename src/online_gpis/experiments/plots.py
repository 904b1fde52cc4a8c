"""Summary figures from collected trials: ours beside the paper's Table I.

Uses Matplotlib's Agg canvas directly (no pyplot, no global backend switch), so it runs headless
and in worker processes.

>>> plot_comparison(collect("runs/table1"), "runs/table1/table1.png")
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from online_gpis.experiments.paper import METHOD_NAMES, TASK_NAMES
from online_gpis.experiments.table import make_table


def _err(lo: float | None, mid: float | None, hi: float | None) -> tuple[float, float]:
    """Asymmetric error bar ``(below, above)``; zero where unknown."""
    if mid is None or lo is None or hi is None:
        return (0.0, 0.0)
    return (max(0.0, mid - lo), max(0.0, hi - mid))


# Table keys of (success rate, its lower and upper bound, steps mean, steps half-width).
_OURS = ("success_rate", "success_lo", "success_hi", "steps_mean", "steps_ci")
_PAPER = ("paper_success", "paper_success_lo", "paper_success_hi", "paper_steps_mean",
          "paper_steps_ci")
_OURS_STYLE = {"color": "C0", "label": "this reproduction"}
_PAPER_STYLE = {"color": "C1", "alpha": 0.6, "hatch": "//", "label": "paper (Table I)"}


def _success_series(
    entries: Sequence[dict[str, Any]], rate: str, lo: str, hi: str
) -> tuple[np.ndarray, np.ndarray]:
    """Rates ``(n_methods,)`` (NaN where missing) and error bars ``(2, n_methods)``."""
    mid = np.array([np.nan if r[rate] is None else r[rate] for r in entries], dtype=float)
    err = np.array([_err(r[lo], r[rate], r[hi]) for r in entries], dtype=float)  # (n_methods, 2)
    return mid, err.T


def _steps_series(
    entries: Sequence[dict[str, Any]], mean: str, ci: str
) -> tuple[np.ndarray, np.ndarray]:
    """Mean steps ``(n_methods,)`` (NaN where missing) and error bars ``(2, n_methods)``: the
    t-interval's half-width, its lower side clipped at zero steps (a wide interval from two or
    three successes would otherwise reach below zero)."""
    mid = np.array([np.nan if r[mean] is None else r[mean] for r in entries], dtype=float)
    half = np.array([0.0 if r[ci] is None else r[ci] for r in entries], dtype=float)
    return mid, np.stack([np.minimum(half, np.nan_to_num(mid)), half])


def plot_comparison(
    rows: Sequence[dict[str, Any]],
    path: str | Path,
    confidence: float = 0.95,
    dpi: int = 120,
) -> Path:
    """Per task, success rate and control steps given success for each method.

    Top row: success rate with Wilson error bars (the paper's bars use Wilson intervals for
    its 30 trials). Bottom row: mean steps of successful trials with t-interval half-widths.
    Solid bars are ours, hatched bars the paper's; missing values are left blank.

    Args:
        rows: trial summaries (:func:`~online_gpis.experiments.collect.collect`) or an already
            aggregated table (:func:`~online_gpis.experiments.table.make_table`).
        path: image file to write (format from the suffix, e.g. ``.png``, ``.pdf``).
        confidence: interval coverage when ``rows`` are trial summaries.
        dpi: resolution of raster formats.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    table = list(rows) if rows and "success_rate" in rows[0] else make_table(rows, confidence)
    if not table:
        raise ValueError("no trials to plot")
    tasks = list(dict.fromkeys(r["task"] for r in table))

    # each task's panel as wide as its rows need (at least three), so long labels stay apart
    counts = [max(3, sum(r["task"] == t for r in table)) for t in tasks]
    fig = Figure(figsize=(0.8 * sum(counts) + 1.5, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, len(tasks), squeeze=False, gridspec_kw={"width_ratios": counts})
    width = 0.38
    for j, task in enumerate(tasks):
        entries = [r for r in table if r["task"] == task]
        methods = [r["method"] for r in entries]
        variants = [r.get("variant") or "" for r in entries]
        x = np.arange(len(methods), dtype=float)  # (n_methods,)
        ax_s, ax_t = axes[0, j], axes[1, j]

        for offset, keys, style in (
            (-width / 2, _OURS, _OURS_STYLE),
            (width / 2, _PAPER, _PAPER_STYLE),
        ):
            rate, lo, hi, steps_mean, steps_ci = keys
            mid, err = _success_series(entries, rate, lo, hi)
            ax_s.bar(x + offset, mid, width, yerr=err, capsize=3, **style)
            mid, err = _steps_series(entries, steps_mean, steps_ci)
            ax_t.bar(x + offset, mid, width, yerr=err, capsize=3, **style)
        ax_s.set_ylim(0.0, 1.05)
        ax_s.set_title(TASK_NAMES.get(task, task))
        names = [
            METHOD_NAMES.get(m, m) + (f"\n[{v}]" if v else "")
            for m, v in zip(methods, variants, strict=True)
        ]
        for ax in (ax_s, ax_t):
            ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
        if j == 0:
            ax_s.set_ylabel(f"success rate ({confidence * 100:g}% Wilson)")
            ax_t.set_ylabel(f"control steps | success ({confidence * 100:g}% CI, >= 0)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside upper center", ncols=2, fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path
