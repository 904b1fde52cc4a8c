"""How often the visual labels fire in closed-loop runs: per results folder, the components marked
visible per step and the contact labels per episode (the ``n_visible`` and ``n_contact`` columns
of every trial's ``steps.csv``).

    python scripts/label_counts.py results/rope_v2_gpis results/rope_v2_visframe \
        results/rope_v2_contactsurf --seeds 10

Each line: the folder, its trials (seeds below ``--seeds``), the steps, visible components per
step (mean), contact labels per episode (mean, and the share of episodes with any), the share of
free-space steps (out of contact in the simulator) whose GPIS update held a label <= 0 (an
obstacle label where there is none), the obstacle set O at the episode's end (median points),
the state estimate's mean link error (the rope's 25 link centres: ``x*`` against ``xe*``
columns, 0 on the simulator's state), and success.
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
    visible, contact, steps, phantom, obstacles, track = [], [], 0, [], [], []
    for r in rows:
        with (folder / r["dir"] / "steps.csv").open() as f:
            recs = list(csv.DictReader(f))
        if recs and "n_visible" not in recs[0]:
            raise SystemExit(f"{folder / r['dir']}: steps.csv has no n_visible column (not a GPIS run)")
        visible += [float(x["n_visible"]) for x in recs]
        contact.append(sum(float(x["n_contact"]) for x in recs))
        steps += len(recs)
        phantom += [float(x["min_label"]) <= 0 for x in recs if x["in_contact"] == "0" and x.get("min_label")]
        obstacles.append(float(recs[-1]["n_obstacles"]) if recs and recs[-1].get("n_obstacles") else np.nan)
        if recs and "xe74" in recs[0]:  # the rope's 25 link centres, true against estimated
            true = np.array([[float(x[f"x{i}"]) for i in range(75)] for x in recs]).reshape(-1, 25, 3)
            est = np.array([[float(x[f"xe{i}"]) for i in range(75)] for x in recs]).reshape(-1, 25, 3)
            track.append(float(np.linalg.norm(true - est, axis=-1).mean()))
    return {
        "trials": len(rows), "steps": steps, "visible_per_step": float(np.mean(visible)),
        "contact_per_episode": float(np.mean(contact)),
        "episodes_with_contact": float(np.mean([c > 0 for c in contact])),
        "free_steps_labelled_obstacle": float(np.mean(phantom)) if phantom else float("nan"),
        "final_obstacles_median": float(np.nanmedian(obstacles)),
        "link_error_m": float(np.mean(track)) if track else float("nan"),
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
              f"(episodes with any: {s['episodes_with_contact']:.0%}); free steps labelled obstacle "
              f"{s['free_steps_labelled_obstacle']:.0%}; final |O| median {s['final_obstacles_median']:.0f}; "
              f"link error {s['link_error_m'] * 100:.2f} cm; success {s['success']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
