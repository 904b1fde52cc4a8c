"""Calibrate TAMPC's error scale E to a tracked rope state.

TAMPC's prediction-error test divides f's one-step error by E, "f's mean absolute one-step error
per state entry". The shipped E is measured on the simulator's state; a tracker adds its own
frame-to-frame noise, so on the tracked state the same free-space motion reads as a larger error
and TAMPC leaves nominal mode while nothing is in contact. This script measures, on recorded rope
runs that logged both the true state (``x*``) and the estimate (``xe*``), the MLP's mean absolute
one-step error on the rope's link entries over free-space transitions (no contact before or
after), once on the true states and once on the estimates, and writes their ratio. The rope room
multiplies the link entries of E by it when the run's estimator is this one.

    python scripts/calibrate_tampc_tracked.py results/rope_tracked --estimator cdcpd
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
from pathlib import Path

import numpy as np
import torch

from online_gpis.dynamics.rope import N_LINKS, load_rope_dynamics
from online_gpis.experiments.run import step_states
from online_gpis.tasks.rope.room import TRACKED_ERROR_FILE


def transitions(steps_csv: Path, nx: int, nu: int) -> tuple[np.ndarray, ...]:
    """(X, Xe, U, free) of one run: row t of steps.csv holds u_t and the state after it, so the
    transition t -> t+1 is (state of row t, u of row t+1) -> state of row t+1."""
    rows = list(csv.DictReader(steps_csv.open()))
    if len(rows) < 2 or "xe0" not in rows[0]:
        return ()
    x, xe, u = step_states(rows, nx), step_states(rows, nx, "xe"), step_states(rows, nu, "u")
    contact = np.array([float(r["in_contact"]) > 0 for r in rows])
    free = ~contact[:-1] & ~contact[1:]
    return x, xe, u, free


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", nargs="+", type=Path, help="results folders with rope runs")
    ap.add_argument("--estimator", default="cdcpd")
    ap.add_argument("--out", type=Path, default=TRACKED_ERROR_FILE)
    args = ap.parse_args()
    model = load_rope_dynamics(dtype=torch.float64)
    nx, nu = 3 * N_LINKS + 6, 6
    err = {"true": [], "estimate": []}
    runs = []
    for folder in args.results:
        for p in sorted(folder.glob("rope/*/seed-*/steps.csv")):
            conf = json.loads((p.parent / "config.json").read_text())["config"]
            if conf.get("estimator") != args.estimator:
                continue
            got = transitions(p, nx, nu)
            if not got or not got[3].any():
                continue
            x, xe, u, free = got
            runs.append(str(p.parent.relative_to(folder)))
            for key, s in (("true", x), ("estimate", xe)):
                s0 = torch.as_tensor(s[:-1][free])
                s1 = torch.as_tensor(s[1:][free])
                with torch.no_grad():
                    pred = model.predict(s0, torch.as_tensor(u[1:][free]))
                err[key].append((s1 - pred)[:, : 3 * N_LINKS].abs().numpy())
    if not runs:
        raise SystemExit(f"no rope runs with estimator {args.estimator!r} and free-space steps")
    e_true = float(np.concatenate(err["true"]).mean())
    e_est = float(np.concatenate(err["estimate"]).mean())
    n = int(sum(len(a) for a in err["true"]))
    git = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    commit = git.stdout.strip()
    table = json.loads(args.out.read_text()) if args.out.is_file() else {}
    table[args.estimator] = {
        "link_error_ratio": round(e_est / e_true, 3),
        "link_mean_abs_error_true_m": round(e_true, 5),
        "link_mean_abs_error_estimate_m": round(e_est, 5),
        "free_space_transitions": n,
        "runs": len(runs),
        "commit": commit,
        "command": "python scripts/calibrate_tampc_tracked.py " + " ".join(map(str, args.results))
        + f" --estimator {args.estimator}",
    }
    args.out.write_text(json.dumps(table, indent=2) + "\n")
    print(json.dumps(table[args.estimator], indent=2))


if __name__ == "__main__":
    main()
