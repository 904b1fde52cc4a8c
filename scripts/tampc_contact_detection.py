"""How often TAMPC's error test sees contact, from finished rope (or peg) TAMPC run folders.

    python scripts/tampc_contact_detection.py results/rope_tracked results/rope10

For every step taken in nominal mode after a nominal step, it splits TAMPC's normalised one-step
error (``pred_error`` in steps.csv, the quantity compared with ``error_threshold``) by whether the
simulator reported contact, and prints the share above the threshold (the detection rate in
contact, the false-alarm rate in free space) and the medians. Where the run folders hold both the
simulator's state (``x*``) and the tracker's estimate (``xe*``), it also prints how far the
links move per step in truth and in the estimate, in contact and in free space.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from online_gpis.experiments.run import step_states


def _contact(r: dict[str, str]) -> bool:
    return r.get("in_contact", "") in ("1", "True", "true")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sources", nargs="+", help="sweep folders (with <task>/tampc/seed-*/steps.csv)")
    p.add_argument("--task", default="rope")
    p.add_argument("--links", type=int, default=25, help="3-d components of the state (motion stats)")
    args = p.parse_args(argv)
    print("| source | episodes | success | nominal steps in contact | error > threshold there | median | "
          "in free space | error > threshold there | median |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    motion: list[str] = []
    for src in args.sources:
        dirs = sorted(Path(src, args.task, "tampc").glob("seed-*"))
        if not dirs:
            raise SystemExit(f"no {args.task}/tampc/seed-* run folders under {src}")
        cont, free, wins = [], [], 0
        mv = {True: ([], [], []), False: ([], [], [])}
        thr = None
        for d in dirs:
            rows = list(csv.DictReader(open(d / "steps.csv")))
            cfg = json.loads((d / "config.json").read_text()).get("config", {})
            thr = cfg.get("tampc", {}).get("error_threshold", thr)
            wins += bool(json.loads((d / "summary.json").read_text())["success"])
            for prev, r in zip(rows[:-1], rows[1:], strict=True):
                if prev["mode"] == "nominal" and r["pred_error"] not in ("", "nan"):
                    (cont if _contact(r) else free).append(float(r["pred_error"]))
            if rows and any(k.startswith("xe") for k in rows[0]):
                nx = sum(1 for k in rows[0] if k.startswith("x") and not k.startswith("xe"))
                x, xe = step_states(rows, nx, "x"), step_states(rows, nx, "xe")
                n = args.links
                lt, le = (a[:, : 3 * n].reshape(len(a), n, 3) for a in (x, xe))
                dt, de = np.diff(lt, axis=0), np.diff(le, axis=0)
                c = np.array([_contact(r) for r in rows[1:]])
                for flag in (True, False):
                    sel = c == flag
                    mv[flag][0].extend(np.linalg.norm(dt[sel], axis=-1).mean(1))
                    mv[flag][1].extend(np.linalg.norm(de[sel], axis=-1).mean(1))
                    mv[flag][2].extend(np.linalg.norm(de[sel] - dt[sel], axis=-1).mean(1))
        if thr is None:
            raise SystemExit(f"no tampc.error_threshold in the config.json files under {src}")
        c, f = np.array(cont), np.array(free)
        print(f"| {src} | {len(dirs)} | {wins}/{len(dirs)} | {len(c)} | {np.mean(c > thr):.2f} | "
              f"{np.median(c):.1f} | {len(f)} | {np.mean(f > thr):.2f} | {np.median(f):.1f} |")
        if mv[True][0]:
            for flag, name in ((True, "in contact"), (False, "free")):
                t, e, dd = (np.median(v) * 1e3 for v in mv[flag])
                motion.append(f"| {src} | {name} | {t:.1f} | {e:.1f} | {dd:.1f} |")
    print(f"\n(threshold {thr})")
    if motion:
        print("\n| source | steps | true link motion (mm/step, median) | estimated "
              "| per-step |estimate - true| |\n|---|---|---:|---:|---:|")
        print("\n".join(motion))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
