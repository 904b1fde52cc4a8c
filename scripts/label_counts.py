"""How often the visual labels fire in closed-loop runs: per results folder, the components marked
visible per step and the contact labels per episode (the ``n_visible`` and ``n_contact`` columns
of every trial's ``steps.csv``).

    python scripts/label_counts.py results/rope_v2_gpis results/rope_v2_visframe \
        results/rope_v2_contactsurf --seeds 10

Each line: the folder, its trials (seeds below ``--seeds``), the steps, visible components per
step (mean), contact labels per episode (mean, and the share of episodes with any), and success.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
from online_gpis.experiments.collect import collect  # noqa: E402


def label_counts(folder: Path, seeds: int | None = None) -> dict[str, float]:
    """Per-folder label statistics over its finished trials (seed < ``seeds`` where given)."""
    rows = [r for r in collect(folder, write_csv=False) if r.get("status") == "ok"]
    if seeds is not None:
        rows = [r for r in rows if int(r["seed"]) < seeds]
    if not rows:
        raise SystemExit(f"{folder}: no finished trials")
    visible, contact, steps = [], [], 0
    for r in rows:
        with (folder / r["dir"] / "steps.csv").open() as f:
            recs = list(csv.DictReader(f))
        if recs and "n_visible" not in recs[0]:
            raise SystemExit(f"{folder / r['dir']}: steps.csv has no n_visible column (not a GPIS run)")
        visible += [float(x["n_visible"]) for x in recs]
        contact.append(sum(float(x["n_contact"]) for x in recs))
        steps += len(recs)
    return {
        "trials": len(rows), "steps": steps, "visible_per_step": float(np.mean(visible)),
        "contact_per_episode": float(np.mean(contact)),
        "episodes_with_contact": float(np.mean([c > 0 for c in contact])),
        "success": float(np.mean([bool(r["success"]) for r in rows])),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--seeds", type=int, default=None, help="only seeds below this")
    args = ap.parse_args(argv)
    for folder in args.folders:
        s = label_counts(folder, args.seeds)
        print(f"{folder}: {s['trials']} trials, {s['steps']} steps; visible per step "
              f"{s['visible_per_step']:.1f}; contact labels per episode {s['contact_per_episode']:.1f} "
              f"(episodes with any: {s['episodes_with_contact']:.0%}); success {s['success']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
