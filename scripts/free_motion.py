"""How the world's free-space motion compares with the nominal model's: eq. 2's ratio, pooled.

    python scripts/free_motion.py results/robust_peg_nominal results/robust_peg_fric2 \
        results/robust_peg_fric2_b --methods gpis --out docs/results/robustness_peg/free_motion.md

Eq. 2 labels a transition's component by ``min(gamma r, 1)`` with ``r = |x_t+1 - x_t| /
|f(x_t, u) - x_t|``: the observed displacement over the nominal model's. Away from obstacles r is
1 when the model is right, so the spread of r over the steps the simulator reports free of
contact says how many phantom obstacles a shift in the dynamics plants, and which gamma would
remove them: a visited point's label is at or below 0.5, and the predicted point's (2 Y - 1) at or
below 0, when ``r <= 0.5 / gamma``.

Per (task, condition, method), pooled over the trials' free-space transitions
(``robustness_table.free_transitions``: both rows out of contact, the simulator's state, the
control the controller was told of): the number of ratios, their 5/25/50/75/95 % quantiles, the
share at or below 0.5 and at or below 0.1, and the gamma that would lift the 5 % quantile's
ratio to a label of 0.5 (``0.5 / q05``, at least the paper's 1: a gamma that also lifts every
contact step that moves at least that share of its prediction). On a peg task it also splits the
share at or below 0.5 by whether the transition ends with the hand's planar force on the peg
(``x3``, ``x4``) at the force-limited drive's cap (``PegConfig.max_force_n``, as
``scripts/episode_report.py`` counts it): the drive then has no force left for the motion. It
reads the folders only: nothing is rerun.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from online_gpis.experiments.table import gather, row_variant

_HERE = Path(__file__).resolve().parent
_SPEC = importlib.util.spec_from_file_location("robustness_table", _HERE / "robustness_table.py")
robustness_table = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(robustness_table)
_SPEC_ER = importlib.util.spec_from_file_location("episode_report", _HERE / "episode_report.py")
episode_report = importlib.util.module_from_spec(_SPEC_ER)
_SPEC_ER.loader.exec_module(episode_report)

#: the quantiles reported (%)
QUANTILES = (5, 25, 50, 75, 95)


#: one trial's ratios (R,) and, on a peg task, whether each transition ends with the drive at
#: its force cap (R,) bool (``None`` elsewhere)
Trial = tuple[np.ndarray, "np.ndarray | None"]


def _at_cap(rows: Sequence[dict[str, str]], task: str, idx: np.ndarray) -> np.ndarray | None:
    """Whether the transitions from rows ``idx`` end with a force axis at the drive's cap (peg;
    ``episode_report.peg_forces``), ``None`` elsewhere."""
    forces = episode_report.peg_forces(rows, task)
    return None if forces is None else forces[1][np.asarray(idx) + 1].any(axis=1)


def ratios_by_condition(sources: Sequence[str | Path], methods: Sequence[str] | None = None,
                        models: dict[str, robustness_table.Predict] | None = None,
                        seeds: range | None = None) -> dict[tuple[str, str, str], list[Trial]]:
    """``(task, condition, method) -> [each trial's ratios and force-cap flags]`` (:data:`Trial`)
    from sweep folders (each trial's ``steps.csv``); ``methods`` keeps those methods only, ``seeds``
    those seeds.

    Raises:
        ValueError: a source is not a folder, a method of ``methods`` is in none of them, or a
            (task, condition, method, seed) comes twice.
    """
    models = {} if models is None else models
    out: dict[tuple[str, str, str], list[Trial]] = {}
    seen: dict[tuple[str, str, str, int], Path] = {}
    present: set[str] = set()
    for src in map(Path, sources):
        if not src.is_dir():
            raise ValueError(f"{src} is not a results folder (the ratios need each trial's steps.csv)")
        for row in gather([src]):
            method, task = str(row["method"]), str(row["task"])
            present.add(method)
            if methods is not None and method not in methods:
                continue
            if seeds is not None and int(row["seed"]) not in seeds:
                continue
            steps = src / str(row.get("dir", "")) / "steps.csv"
            if not row.get("dir") or not steps.is_file():
                continue
            key = (task, row_variant(row) or robustness_table.NOMINAL, method)
            trial = (*key, int(row["seed"]))
            if trial in seen:
                raise ValueError(f"trial {trial} comes from {seen[trial]} and {src}")
            seen[trial] = src
            if task not in models:
                models[task] = robustness_table.load_nominal(task)
            rows = list(csv.DictReader(steps.open()))
            n = robustness_table.components(task)
            idx, ratio = robustness_table.motion_ratio_matrix(rows, models[task], n)  # (F,), (F, n)
            ok = ~np.isnan(ratio)
            cap = _at_cap(rows, task, idx)
            out.setdefault(key, []).append(
                (ratio[ok], None if cap is None else np.broadcast_to(cap[:, None], ratio.shape)[ok]))
    unknown = sorted(set(methods or ()) - present)
    if unknown:
        raise ValueError(f"no trial of method(s) {', '.join(unknown)}; the sources hold "
                         f"{', '.join(sorted(present)) or 'none'}")
    return out


def summarise(trials: Sequence[Trial | np.ndarray]) -> dict[str, Any]:
    """The pooled statistics of the module doc for one group's trials (each a :data:`Trial` or
    its ratios alone)."""
    pairs = [t if isinstance(t, tuple) else (t, None) for t in trials]
    r = np.concatenate([np.asarray(x, dtype=float) for x, _ in pairs]) if pairs else np.zeros(0)
    out: dict[str, Any] = {"trials": len(pairs), "n": int(r.size)}
    if not r.size:
        return out
    q = np.percentile(r, QUANTILES)
    out.update({f"q{p:02d}": float(v) for p, v in zip(QUANTILES, q, strict=True)})
    out["le_half"] = float((r <= 0.5).mean())
    out["le_tenth"] = float((r <= 0.1).mean())
    out["gamma_q05"] = max(1.0, float(0.5 / q[0])) if q[0] > 0 else float("inf")
    if pairs and all(c is not None for _, c in pairs):
        cap = np.concatenate([np.asarray(c, dtype=bool) for _, c in pairs])
        out["at_cap"] = int(cap.sum())
        out["le_half_at_cap"] = float((r[cap] <= 0.5).mean()) if cap.any() else None
        out["le_half_below_cap"] = float((r[~cap] <= 0.5).mean()) if (~cap).any() else None
    return out


def _split(s: dict[str, Any]) -> str:
    """The r <= 0.5 share at the force cap and below it ("-" without the peg's force)."""
    if "at_cap" not in s:
        return "-"
    below = s["n"] - s["at_cap"]
    at = "-" if s["le_half_at_cap"] is None else f"{100 * s['le_half_at_cap']:.1f} % of {s['at_cap']}"
    rest = "-" if s["le_half_below_cap"] is None else f"{100 * s['le_half_below_cap']:.1f} % of {below}"
    return f"{at} / {rest}"


def markdown(groups: dict[tuple[str, str, str], list[Trial]]) -> str:
    """One table: a row per (task, condition, method), the nominal condition first."""
    head = ("| task | condition | method | trials | free transitions | r: 5 / 25 / 50 / 75 / 95 % "
            "| r <= 0.5 | r <= 0.1 | gamma for q05 | r <= 0.5: force at the cap / below it |")
    lines = [head, "|---|---|---|---:|---:|---|---:|---:|---:|---|"]
    order = sorted(groups, key=lambda k: (k[0], k[1] != robustness_table.NOMINAL, k[1], k[2]))
    for task, cond, method in order:
        s = summarise(groups[(task, cond, method)])
        if not s["n"]:
            lines.append(f"| {task} | {cond} | {method} | {s['trials']} | 0 | - | - | - | - | - |")
            continue
        qs = " / ".join(f"{s[f'q{p:02d}']:.2f}" for p in QUANTILES)
        lines.append(f"| {task} | {cond} | {method} | {s['trials']} | {s['n']} | {qs} | "
                     f"{100 * s['le_half']:.1f} % | {100 * s['le_tenth']:.1f} % | {s['gamma_q05']:.1f} | "
                     f"{_split(s)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sources", nargs="+", type=Path, help="sweep folders (online-gpis sweep --out)")
    p.add_argument("--methods", help="comma-separated methods to keep (default: all)")
    p.add_argument("--seeds", type=robustness_table._seed_range, default=None, metavar="A-B",
                   help="only these seeds (e.g. 0-9: the nominal rope condition as the first 10 "
                   "of the 30-trial scene-v2 rows)")
    p.add_argument("--out", type=Path, help="also write the table to this markdown file")
    args = p.parse_args(argv)
    methods = None if args.methods is None else [m.strip() for m in args.methods.split(",") if m.strip()]
    try:
        groups = ratios_by_condition(args.sources, methods, seeds=args.seeds)
    except ValueError as e:
        raise SystemExit(f"free_motion: {e}") from None
    if not groups:
        raise SystemExit("free_motion: no finished trials with steps.csv in "
                         + ", ".join(map(str, args.sources)))
    text = markdown(groups)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
