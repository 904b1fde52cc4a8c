"""How the methods do on the generated peg boards, by what makes a board hard.

    python scripts/peg_random_breakdown.py results/peg_random --out docs/results/peg_random

Reads the finished ``peg-random`` trials of the sources (results folders or trials.csv files),
regenerates each trial's board from its seed (``random_layout.generate``: the same seed gives the
same board) and prints, per method:

- success (with a 95 % Wilson interval) and mean steps given success by the number of walls (1-4),
- the same by the planner path's detour (planner path / straight line, in three bins),
- on the boards every listed method has run, how often each method succeeds where another fails,
  with McNemar's exact p for each pair.

With ``--out PREFIX`` it also writes ``PREFIX_breakdown.md`` (the tables) and
``PREFIX_breakdown.png`` (success by wall count, and steps against the planner path length).
Trials that fix one board for every seed (``--set env.layout_seed=K``) or play a ``--layout``
file are left out: their board is not the seed's.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from online_gpis.experiments.stats import mcnemar_p
from online_gpis.experiments.table import gather, row_variant, wilson_interval
from online_gpis.tasks.peg.random_layout import TASK_ID, generate, path_length

#: detour bins (planner path / straight line)
DETOUR_BINS = ((1.0, 1.8), (1.8, 2.6), (2.6, float("inf")))


def board_facts(seed: int) -> dict[str, float]:
    """Wall count, planner path length and its detour ratio of the board of ``seed``."""
    gen = generate(seed)
    lay = gen.layout
    straight = float(np.linalg.norm(np.subtract(lay.hole, lay.start)))
    path = path_length(gen.path)
    return {"walls": len(lay.boxes), "path_m": path, "detour": path / straight}


def trials(sources: list[str]) -> list[dict[str, Any]]:
    """The finished peg-random trials (status ok) on their seed's board, with the board's facts."""
    rows = []
    facts: dict[int, dict[str, float]] = {}
    for r in gather(sources):
        if r.get("task") != TASK_ID or r.get("status", "ok") != "ok":
            continue
        variant = row_variant(r)
        if "layout_seed" in variant or "layout=" in variant:
            continue
        seed = int(r["seed"])
        if seed not in facts:
            facts[seed] = board_facts(seed)
        method = r["method"] + (f" [{variant}]" if variant else "")
        rows.append({**facts[seed], "seed": seed, "method": method,
                     "success": bool(r["success"]), "steps": int(r["steps"])})
    return rows


def _cell(group: list[dict[str, Any]]) -> str:
    if not group:
        return "-"
    k, n = sum(g["success"] for g in group), len(group)
    lo, hi = wilson_interval(k, n)
    steps = [g["steps"] for g in group if g["success"]]
    tail = f", {np.mean(steps):.0f} steps" if steps else ""
    return f"{k}/{n} ({k / n:.2f} [{lo:.2f}, {hi:.2f}]){tail}"


def tables(rows: list[dict[str, Any]]) -> str:
    methods = sorted({r["method"] for r in rows}, key=lambda m: (m.split(" ")[0] != "gpis", m))
    by = defaultdict(list)
    for r in rows:
        by[r["method"]].append(r)
    out = []
    n_boards = len({r["seed"] for r in rows})
    out.append(f"{n_boards} boards, seeds {min(r['seed'] for r in rows)}-{max(r['seed'] for r in rows)}"
               if rows else "no peg-random trials")
    head = "| method | all | " + " | ".join(f"{w} wall{'s' if w > 1 else ''}" for w in range(1, 5)) + " |"
    out += ["", "By the number of walls (success k/n, rate [95% Wilson], mean steps given success):", "",
            head, "|---|" + "---|" * 5]
    for m in methods:
        cells = [_cell(by[m])] + [_cell([r for r in by[m] if r["walls"] == w]) for w in range(1, 5)]
        out.append(f"| {m} | " + " | ".join(cells) + " |")
    names = [f"{lo:g}-{hi:g}" if np.isfinite(hi) else f">= {lo:g}" for lo, hi in DETOUR_BINS]
    out += ["", "By the planner path's detour (planner path / straight line):", "",
            "| method | " + " | ".join(f"detour {n}" for n in names) + " |", "|---|" + "---|" * len(names)]
    for m in methods:
        cells = [_cell([r for r in by[m] if lo <= r["detour"] < hi]) for lo, hi in DETOUR_BINS]
        out.append(f"| {m} | " + " | ".join(cells) + " |")
    # paired: on the boards all methods ran
    outcome = {m: {r["seed"]: r["success"] for r in by[m]} for m in methods}
    common = sorted(set.intersection(*(set(o) for o in outcome.values()))) if methods else []
    if len(methods) > 1 and common:
        out += ["", f"Paired, on the {len(common)} boards every method ran: boards where the row's "
                "method succeeds and the column's fails:", "",
                "| row succeeds, column fails | " + " | ".join(methods) + " |",
                "|---|" + "---:|" * len(methods)]
        for a in methods:
            cells = [str(sum(outcome[a][s] and not outcome[b][s] for s in common)) if a != b else "-"
                     for b in methods]
            out.append(f"| {a} | " + " | ".join(cells) + " |")
        out += ["", "Each pair's discordant boards, with McNemar's exact two-sided p (a binomial "
                "test of the split against 1/2):", ""]
        for i, a in enumerate(methods):
            for b in methods[i + 1:]:
                na = sum(outcome[a][s] and not outcome[b][s] for s in common)
                nb = sum(outcome[b][s] and not outcome[a][s] for s in common)
                out.append(f"- {a} against {b}: {na} against {nb}, p = {mcnemar_p(na, nb):.3g}")
    return "\n".join(out)


def figure(rows: list[dict[str, Any]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = sorted({r["method"] for r in rows}, key=lambda m: (m.split(" ")[0] != "gpis", m))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    width = 0.8 / max(len(methods), 1)
    for i, m in enumerate(methods):
        xs, ys, err = [], [], [[], []]
        for w in range(1, 5):
            g = [r for r in rows if r["method"] == m and r["walls"] == w]
            if not g:
                continue
            k, n = sum(r["success"] for r in g), len(g)
            lo, hi = wilson_interval(k, n)
            xs.append(w + (i - (len(methods) - 1) / 2) * width)
            ys.append(k / n)
            err[0].append(k / n - lo)
            err[1].append(hi - k / n)
        ax1.bar(xs, ys, width, yerr=err, capsize=3, label=m)
        ok = [r for r in rows if r["method"] == m and r["success"]]
        ax2.scatter([r["path_m"] for r in ok], [r["steps"] for r in ok], s=14, label=m)
    ax1.set(xlabel="walls on the board", ylabel="success rate (95% Wilson)", ylim=(0, 1.05),
            xticks=[1, 2, 3, 4], title="peg-random: success by wall count")
    ax1.legend(fontsize=8)
    ax2.set(xlabel="planner path, start to hole (m)", ylabel="control steps (successful trials)",
            title="steps against the board's shortest way")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sources", nargs="+", help="results folders and/or trials.csv files")
    p.add_argument("--out", default=None, help="prefix of the .md and .png outputs")
    args = p.parse_args(argv)
    rows = trials(args.sources)
    if not rows:
        raise SystemExit(f"no finished {TASK_ID} trials in {args.sources}")
    text = tables(rows)
    print(text)
    if args.out:
        prefix = Path(args.out)
        prefix.parent.mkdir(parents=True, exist_ok=True)
        md = prefix.parent / f"{prefix.name}_breakdown.md"
        md.write_text(f"# {TASK_ID}: by board\n\n`python scripts/peg_random_breakdown.py "
                      f"{' '.join(args.sources)} --out {args.out}`\n\n{text}\n")
        png = figure(rows, prefix.parent / f"{prefix.name}_breakdown.png")
        print(f"\nwrote {md} and {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
