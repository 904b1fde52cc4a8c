"""Where the control steps (and the controller's time) of a sweep go.

For every (task, method) under a results folder, over the successful trials: mean steps, mean
steps in contact (the env's ``in_contact`` flag per step), the share of steps in contact, and
the mean steps from the last contact to success; for the GPIS methods also the labels the
in-contact steps produced (``min_label``: the lowest label of that step's new points; eq. 2 gives
the obstructed points labels near 0 and -1). Used in docs/results.md to explain why Peg-I takes
more steps than the paper. Last, over every step of every trial (successes and failures), the
median and 90th percentile of the controller's time per step (GPIS update + plan, or TAMPC's
observe + plan; physics excluded), and the whole-episode wall time.

    python scripts/sweep_breakdown.py results/peg
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
from collections import defaultdict
from pathlib import Path


def breakdown(results: Path) -> list[dict[str, object]]:
    groups: dict[tuple[str, str], list[tuple[int, int, int]]] = defaultdict(list)
    labels: dict[tuple[str, str], list[float]] = defaultdict(list)
    ctrl: dict[tuple[str, str], list[float]] = defaultdict(list)
    wall: dict[tuple[str, str], list[float]] = defaultdict(list)
    for summary in sorted(results.glob("*/*/seed-*/summary.json")):
        s = json.loads(summary.read_text())
        if s.get("status", "ok") != "ok":
            continue
        with open(summary.parent / "steps.csv", newline="") as f:
            steps = list(csv.DictReader(f))
        key = (s["task"], s["method"])
        ctrl[key] += [float(r["controller_s"]) for r in steps]
        wall[key].append(float(s["wall_s"]))
        if not s.get("success"):
            continue
        contact = [int(float(r["in_contact"])) for r in steps]
        labels[(s["task"], s["method"])] += [
            float(r["min_label"]) for r, c in zip(steps, contact, strict=True) if c and r.get("min_label")
        ]
        n = len(contact)
        last = max((i for i, c in enumerate(contact) if c), default=-1)
        groups[(s["task"], s["method"])].append((n, sum(contact), n - 1 - last))
    rows = []
    for task, method in sorted(ctrl):
        trials = groups.get((task, method), [])
        times = sorted(ctrl[(task, method)])
        lab = labels.get((task, method), [])
        row: dict[str, object] = {"task": task, "method": method, "successes": len(trials)}
        if trials:
            steps, cont, after = zip(*trials, strict=True)
            row.update(
                steps=statistics.fmean(steps), contact_steps=statistics.fmean(cont),
                contact_share=statistics.fmean(c / n for n, c, _ in trials),
                steps_after_last_contact=statistics.fmean(after),
            )
        row.update(
            contact_min_label_median=statistics.median(lab) if lab else None,
            contact_min_label_above_half=statistics.fmean(v > 0.5 for v in lab) if lab else None,
            controller_median_ms=1e3 * statistics.median(times) if times else None,
            controller_p90_ms=1e3 * times[int(0.9 * (len(times) - 1))] if times else None,
            episode_wall_s=statistics.fmean(wall[(task, method)]),
        )
        rows.append(row)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("results", type=Path)
    args = p.parse_args()
    rows = breakdown(args.results)
    if not rows:
        raise SystemExit(f"no finished trials under {args.results}")
    print("| task | method | successes | steps | in contact | share in contact | after last contact "
          "| in-contact min label: median | share > 0.5 | controller median / p90 (ms) | episode wall (s) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    def f(v: object, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    for r in rows:
        print(f"| {r['task']} | {r['method']} | {r['successes']} | {f(r.get('steps'), '.0f')} | "
              f"{f(r.get('contact_steps'), '.0f')} | {f(r.get('contact_share'), '.0%')} | "
              f"{f(r.get('steps_after_last_contact'), '.0f')} | "
              f"{f(r['contact_min_label_median'], '.2f')} | {f(r['contact_min_label_above_half'], '.0%')} | "
              f"{f(r['controller_median_ms'], '.0f')} / {f(r['controller_p90_ms'], '.0f')} | "
              f"{f(r['episode_wall_s'], '.0f')} |")

if __name__ == "__main__":
    main()
