"""Table I from run folders: collect trial summaries, aggregate, compare with the paper.

Everything here reads only the files a sweep wrote (``<out>/<task>/<method>/seed-<NNN>/
summary.json``), so tables are regenerated from run folders alone:

>>> rows = collect("runs/table1")            # also rewrites runs/table1/trials.csv
>>> table = make_table(rows)                 # one dict per (task, method)
>>> print(write_table("runs/table1"))        # table1.md + table1.csv, returns the markdown

Statistics: success rate (the fraction that reached the goal) with a 95% Wilson score interval
over the trials that finished without error; control steps of the successful trials as mean and
95% t-interval half-width. Trials whose ``status`` is ``"error"`` are counted in their own column
and excluded from both.

The rows come from :mod:`~online_gpis.experiments.collect` (trial folders and ``trials.csv``
files, each folder checked against its own manifest), their labels from
:mod:`~online_gpis.experiments.variants`, the intervals from :mod:`~online_gpis.experiments.stats`;
their public names are importable from here too.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from online_gpis.experiments.collect import (
    MAX_RECORD_BYTES,
    RUN_FILES,
    TRIAL_COLUMNS,
    TRIALS_CSV,
    DamagedTrial,
    DamagedTrials,
    _csv_cell,
    collect,
    gather,
    incomplete_runs,
    load_trial,
    read_trials_csv,
    scan,
    write_trials_csv,
)
from online_gpis.experiments.paper import PAPER_TRIALS, order_key, paper_result
from online_gpis.experiments.stats import t_interval, wilson_interval
from online_gpis.experiments.variants import config_variant, row_variant

TABLE_COLUMNS: tuple[str, ...] = (
    "task",
    "method",
    "variant",
    "n",
    "n_errors",
    "n_valid",
    "n_success",
    "success_rate",
    "success_lo",
    "success_hi",
    "steps_mean",
    "steps_ci",
    "steps_n",
    "paper_success",
    "paper_success_lo",
    "paper_success_hi",
    "paper_steps_mean",
    "paper_steps_ci",
)


# --------------------------------------------------------------------------- aggregating
def _is_error(row: dict[str, Any]) -> bool:
    return row.get("status", "ok") != "ok"


def make_table(
    rows: Iterable[dict[str, Any]],
    confidence: float = 0.95,
    include_paper_only: bool = False,
) -> list[dict[str, Any]]:
    """Aggregate trial summaries per ``(task, method)`` beside the paper's Table I.

    Args:
        rows: trial summaries (:func:`collect`), each with ``task``, ``method``, ``status`` and,
            when ``status == "ok"``, ``success`` (bool) and ``steps`` (int).
        confidence: coverage of the success (Wilson) and steps (t) intervals.
        include_paper_only: also emit paper entries we have no trial for (``n == 0``).

    Returns:
        One dict per (task, method, variant) (:func:`row_variant`), keys :data:`TABLE_COLUMNS`:
        ``n`` trials, ``n_errors``
        (excluded from the statistics), ``n_valid = n - n_errors``, ``n_success``,
        ``success_rate`` with Wilson ``success_lo``/``success_hi``, ``steps_mean`` and
        ``steps_ci`` (half-width) over the ``steps_n`` successful trials, and the paper's
        ``paper_success`` (Wilson bounds for its 30 trials), ``paper_steps_mean``,
        ``paper_steps_ci``; missing values are ``None``.
    """
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((str(r["task"]), str(r["method"]), row_variant(r)), []).append(r)
    if include_paper_only:
        from online_gpis.experiments.paper import TABLE1

        for p in TABLE1:
            groups.setdefault((p.task, p.method, ""), [])

    def nan_to_none(x: float) -> float | None:
        return None if x is None or math.isnan(x) else x

    table: list[dict[str, Any]] = []
    for task, method, variant in sorted(groups, key=lambda g: (*order_key(g[0], g[1]), g[2])):
        trials = groups[(task, method, variant)]
        valid = [r for r in trials if not _is_error(r)]
        successes = [r for r in valid if bool(r.get("success"))]
        lo, hi = wilson_interval(len(successes), len(valid), confidence)
        steps = [float(r["steps"]) for r in successes if r.get("steps") is not None]
        mean, half = t_interval(steps, confidence)
        paper = paper_result(task, method)
        if paper is not None:
            plo, phi = wilson_interval(paper.n_success, PAPER_TRIALS, confidence)
        table.append(
            {
                "task": task,
                "method": method,
                "variant": variant,
                "n": len(trials),
                "n_errors": len(trials) - len(valid),
                "n_valid": len(valid),
                "n_success": len(successes),
                "success_rate": len(successes) / len(valid) if valid else None,
                "success_lo": nan_to_none(lo),
                "success_hi": nan_to_none(hi),
                "steps_mean": nan_to_none(mean),
                "steps_ci": nan_to_none(half),
                "steps_n": len(steps),
                "paper_success": paper.success if paper else None,
                "paper_success_lo": plo if paper else None,
                "paper_success_hi": phi if paper else None,
                "paper_steps_mean": paper.steps_mean if paper else None,
                "paper_steps_ci": paper.steps_ci if paper else None,
            }
        )
    return table


# --------------------------------------------------------------------------- formatting
def _fmt_steps(mean: float | None, ci: float | None) -> str:
    if mean is None:
        return "-"
    if ci is None:
        return f"{mean:.1f}"
    return f"{mean:.1f} ± {ci:.1f}"


def format_markdown(table: Sequence[dict[str, Any]], confidence: float = 0.95) -> str:
    """Markdown rendering of :func:`make_table` output, ours beside the paper's values."""
    pct = f"{confidence * 100:g}%"
    lines = [
        "# Table I: success rate and control steps (given success)",
        "",
        f"| Task | Method | Trials | Errors | Success [{pct} Wilson] | Paper success "
        f"| Steps given success (mean ± {pct} CI) | Paper steps |",
        "|---|---|---:|---:|---|---:|---|---|",
    ]
    for r in table:
        if r["success_rate"] is None:
            ours = "-"
        else:
            ours = f"{r['success_rate']:.2f} [{r['success_lo']:.2f}, {r['success_hi']:.2f}]"
            ours += f" ({r['n_success']}/{r['n_valid']})"
        paper_s = "-" if r["paper_success"] is None else f"{r['paper_success']:.2f}"
        paper_steps = (
            "-"
            if r["paper_success"] is None
            else _fmt_steps(r["paper_steps_mean"], r["paper_steps_ci"])
        )
        steps = _fmt_steps(r["steps_mean"], r["steps_ci"])
        method = r["method"] + (f" [{r['variant']}]" if r.get("variant") else "")
        if r["steps_n"] == 1:
            steps += " (1 trial, no CI)"
        lines.append(
            f"| {r['task']} | {method} | {r['n']} | {r['n_errors']} | {ours} | {paper_s} "
            f"| {steps} | {paper_steps} |"
        )
    n_err = sum(r["n_errors"] for r in table)
    lines += [
        "",
        f"Success: fraction of the trials without error that reached the goal, with a {pct} "
        f"Wilson score interval. Steps: mean over successful trials with a {pct} t-distribution "
        "half-width. "
        "Paper values are from Table I of the paper (30 trials each). A method in brackets "
        "is run with what the brackets say instead of its task's defaults (`state=true`: on "
        "the simulator's state instead of the tracked one).",
        "",
        f"Trials with status error ({n_err} in total) are counted in the Errors column and "
        "excluded from the success rate and step statistics.",
        "",
    ]
    return "\n".join(lines)


#: what each output file of a table starts with when this project wrote it
OWN_OUTPUTS: dict[str, str] = {
    "table1.md": "# Table I: ",
    "table1.csv": ",".join(TABLE_COLUMNS[:3]),
    TRIALS_CSV: ",".join(TRIAL_COLUMNS[:3]),
}


def check_outputs_are_ours(out: str | Path) -> None:
    """Refuse (ConfigError) to overwrite a ``table1.md``, ``table1.csv`` or ``trials.csv`` in
    ``out`` that this project did not write (it does not start as ours do)."""
    from online_gpis.config import ConfigError

    for name, head in OWN_OUTPUTS.items():
        p = Path(out) / name
        if not p.exists():
            continue
        try:
            with p.open("rb") as f:
                ok = p.is_file() and f.read(len(head)).decode("utf-8", "replace") == head
        except OSError:
            ok = False
        if not ok:
            raise ConfigError(
                f"{p} was not written by online-gpis (it does not start with {head!r}); "
                "move it away or choose another --out, it would be overwritten"
            )


def write_table_csv(table: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Write :func:`make_table` output as CSV (``None`` becomes an empty cell)."""
    path = Path(path)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(TABLE_COLUMNS))
        w.writeheader()
        for r in table:
            w.writerow({c: _csv_cell(r.get(c)) for c in TABLE_COLUMNS})
    return path


def write_table(
    out_dir: str | Path,
    rows: Sequence[dict[str, Any]] | None = None,
    confidence: float = 0.95,
) -> str:
    """Write ``table1.md`` and ``table1.csv`` into ``out_dir``; return the markdown.

    Args:
        out_dir: results folder; its trials are collected when ``rows`` is not given.
        rows: trial summaries to aggregate instead of collecting ``out_dir``.
        confidence: interval coverage.
    """
    out_dir = Path(out_dir)
    if rows is None:
        rows = collect(out_dir)
    table = make_table(rows, confidence)
    md = format_markdown(table, confidence)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "table1.md").write_text(md)
    write_table_csv(table, out_dir / "table1.csv")
    return md


__all__ = [
    "MAX_RECORD_BYTES", "RUN_FILES", "TABLE_COLUMNS", "TRIALS_CSV", "TRIAL_COLUMNS", "DamagedTrial",
    "DamagedTrials", "check_outputs_are_ours", "collect", "config_variant", "format_markdown",
    "gather", "incomplete_runs", "load_trial", "make_table", "read_trials_csv", "row_variant",
    "scan", "t_interval", "wilson_interval", "write_table", "write_table_csv", "write_trials_csv",
]
