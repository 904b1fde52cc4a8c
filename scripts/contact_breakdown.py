"""Where the control steps of a sweep go: in contact with a wall, or in free space.

For every (task, method) under a results folder, over the successful trials: mean steps, mean
steps in contact (the env's ``in_contact`` flag per step), the share of steps in contact, and
the mean steps from the last contact to success. Used in docs/results.md to explain why Peg-I
takes more steps than the paper.

    python scripts/contact_breakdown.py results/peg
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
    for summary in sorted(results.glob("*/*/seed-*/summary.json")):
        s = json.loads(summary.read_text())
        if s.get("status", "ok") != "ok" or not s.get("success"):
            continue
        with open(summary.parent / "steps.csv", newline="") as f:
            contact = [int(float(r["in_contact"])) for r in csv.DictReader(f)]
        n = len(contact)
        last = max((i for i, c in enumerate(contact) if c), default=-1)
        groups[(s["task"], s["method"])].append((n, sum(contact), n - 1 - last))
    rows = []
    for (task, method), trials in sorted(groups.items()):
        steps, cont, after = zip(*trials, strict=True)
        rows.append({
            "task": task, "method": method, "successes": len(trials),
            "steps": statistics.fmean(steps), "contact_steps": statistics.fmean(cont),
            "contact_share": statistics.fmean(c / n for n, c, _ in trials),
            "steps_after_last_contact": statistics.fmean(after),
        })
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("results", type=Path)
    args = p.parse_args()
    rows = breakdown(args.results)
    if not rows:
        raise SystemExit(f"no successful trials under {args.results}")
    print("| task | method | successes | steps | in contact | share in contact | after last contact |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['task']} | {r['method']} | {r['successes']} | {r['steps']:.0f} | "
              f"{r['contact_steps']:.0f} | {r['contact_share']:.0%} | {r['steps_after_last_contact']:.0f} |")


if __name__ == "__main__":
    main()
