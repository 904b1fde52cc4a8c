"""Which parts of the robot and the rope touched the hook, step by step, in finished rope runs.

    python scripts/replay_contacts.py results/robust_rope_mass2_b/rope/gpis/seed-007
    python scripts/replay_contacts.py results/robust_rope_fric03*/rope/gpis/seed-00[367] --block 100

The run folder records the rope's contacts with the hook (``in_contact``) but, in runs made
before ``info["robot_hook_contact"]``, not the robot's: an arm pressed against the hook stalls,
its tool falls behind the command (``info_track_error_m``), and the rope stops following the
plan while touching nothing. This replays each run's recorded actions open loop
(:func:`online_gpis.experiments.rope_replay.replay_hook_contacts`; it checks every state against
the recorded one and stops, naming the step, where they part: replay on the machine that made
the run) and prints, per run, the robot's and the rope's contact steps with the hook, which
part and which rope links touched which hook geom, and the tools' lag behind their command,
then a timeline in blocks of ``--block`` steps (with the lowest and highest rope link on the
hook in each); several runs also get one line each and the pooled totals. It also counts the steps
with the rope or the robot on the hook at some of the step's physics substeps but not at its end
(a brush the step-end record misses), and the free-space steps labelled obstacle of
``robustness_table.py`` as the record gives them and with the replay's contacts counted.
A void run (status error, no steps.csv) replays from its steps.live.jsonl up to the step that
raised, and its report names the error.
It writes nothing; a replay costs the episode's physics (about a minute for 500 steps).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from online_gpis.config import ConfigError
from online_gpis.experiments.rope_replay import HookContacts, ReplayDiverged, read_run, replay_hook_contacts

_SPEC = importlib.util.spec_from_file_location(
    "robustness_table", Path(__file__).resolve().parent / "robustness_table.py")
robustness_table = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(robustness_table)

#: a tool farther than this from its command counts as lagging (m)
LAG_M = 0.05


#: the (rope link, hook geom) pairs listed by name, the most frequent first
MAX_LISTED = 8


def _link(body: str) -> int:
    """The index of a rope link body (``"rope/link12"`` -> 12)."""
    return int(body.rsplit("link", 1)[1])


def _stretches(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs of True in ``mask`` (T,) as (first index, length)."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(int(s), int(e - s)) for s, e in zip(starts, ends, strict=True)]


def free_space(rows: list[dict], c: HookContacts) -> tuple[tuple[int, int], tuple[int, int]]:
    """The run's (free-space steps labelled obstacle, free-space steps) of ``robustness_table``,
    as its record gives them and with the replay's contacts (the robot's, and those inside a
    step's substeps) counted as contact; (0, 0) twice for a method without labels."""
    replayed = [dict(r, info_robot_hook_contact=int(b), info_rope_hook_substeps=int(n),
                     info_robot_hook_substeps=int(m))
                for r, b, n, m in zip(rows, c.robot_hook, c.rope_substeps, c.robot_substeps, strict=True)]
    return robustness_table.free_space_labels(rows), robustness_table.free_space_labels(replayed)


def summarise(c: HookContacts, lag_m: float = LAG_M, rows: list[dict] | None = None) -> dict:
    """The totals of one replay: contact steps, stretches, parts, tool lag; with the run's
    ``rows``, also its free-space label counts (:func:`free_space`)."""
    runs = _stretches(c.robot_hook)
    lag = c.tool_lag > lag_m
    parts = Counter(p for step in c.touching for p in step if p[0].startswith("robot/"))
    links = Counter(p for step in c.touching for p in step if p[0].startswith("rope/"))
    return {
        "steps": len(c.t), "robot_steps": int(c.robot_hook.sum()), "rope_steps": int(c.rope_hook.sum()),
        "both_steps": int((c.robot_hook & c.rope_hook).sum()),
        "robot_stretches": len(runs), "longest_robot": max((n for _, n in runs), default=0),
        "first_robot": int(c.t[runs[0][0]]) if runs else None,
        "lag_steps": int(lag.sum()), "lag_with_robot": int((lag & c.robot_hook).sum()),
        "lag_with_rope_only": int((lag & c.rope_hook & ~c.robot_hook).sum()),
        "max_lag_m": float(c.tool_lag.max()) if len(c.t) else 0.0, "parts": parts, "links": links,
        "max_deviation": c.max_deviation, "void": c.void is not None,
        "rope_inside": int(((c.rope_substeps > 0) & ~c.rope_hook).sum()),
        "robot_inside": int(((c.robot_substeps > 0) & ~c.robot_hook).sum()),
        "free": free_space(rows, c) if rows is not None else ((0, 0), (0, 0)),
    }


def report(c: HookContacts, block: int, lag_m: float = LAG_M, rows: list[dict] | None = None) -> str:
    s = summarise(c, lag_m, rows)
    first = "" if s["first_robot"] is None else (
        f" in {s['robot_stretches']} stretch(es), first at step {s['first_robot']}, "
        f"longest {s['longest_robot']}")
    lines = [] if c.void is None else [
        f"void run: the step after step {c.t[-1] if len(c.t) else 0} raised ({c.void}); its action "
        "was not recorded, so the replay ends before it"]
    lines += [
        f"replayed {s['steps']} steps (largest state deviation from the record {s['max_deviation']:.2g} m)",
        f"robot on the hook: {s['robot_steps']} steps{first}",
        f"rope on the hook: {s['rope_steps']} steps ({s['both_steps']} of them with the robot on it too)",
        f"on the hook inside a step (at some of its substeps) but not at its end: the rope "
        f"{s['rope_inside']} steps, the robot {s['robot_inside']}",
        f"tool more than {100 * lag_m:.0f} cm behind its command: {s['lag_steps']} steps "
        f"({s['lag_with_robot']} with the robot on the hook, {s['lag_with_rope_only']} with only the "
        f"rope on it); largest lag {100 * s['max_lag_m']:.1f} cm",
    ]
    (lab, free), (lab2, free2) = s["free"]
    if free:
        lines.append(f"free-space steps labelled obstacle (robustness_table): {lab} of {free} as recorded; "
                     f"{lab2} of {free2} with the replay's contacts (the robot's, and inside the steps) "
                     "counted as contact")
    if s["parts"]:
        lines.append("robot parts on the hook (steps): "
                     + ", ".join(f"{who} on {geom} {n}" for (who, geom), n in s["parts"].most_common()))
    if s["links"]:
        top = s["links"].most_common(MAX_LISTED)
        more = len(s["links"]) - len(top)
        lines.append("rope links on the hook (steps): "
                     + ", ".join(f"{who.split('/')[-1]} on {geom} {n}" for (who, geom), n in top)
                     + (f", and {more} other pairs" if more > 0 else ""))
    lines += ["", "| steps | robot on hook | rope on hook | rope links on it | tool lag > "
              f"{100 * lag_m:.0f} cm | largest lag (cm) |", "|---|---:|---:|---|---:|---:|"]
    for i in range(0, len(c.t), block):
        sl = slice(i, i + block)
        on = sorted({_link(who) for step in c.touching[sl] for who, _ in step if who.startswith("rope/")})
        span = "-" if not on else (f"{on[0]}" if on[0] == on[-1] else f"{on[0]}-{on[-1]}")
        lines.append(f"| {c.t[i]}-{c.t[sl][-1]} | {int(c.robot_hook[sl].sum())} | "
                     f"{int(c.rope_hook[sl].sum())} | {span} | {int((c.tool_lag[sl] > lag_m).sum())} | "
                     f"{100 * c.tool_lag[sl].max():.1f} |")
    return "\n".join(lines)


def _label(run: Path) -> str:
    try:
        conf = json.loads((run / "config.json").read_text())["config"]
        return f"{conf['task']} / {conf['method']} / seed {conf['seed']}"
    except (OSError, ValueError, KeyError):
        return str(run)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path,
                    help="rope run folders (config.json, steps.csv; a void one: steps.live.jsonl)")
    ap.add_argument("--block", type=int, default=50, help="timeline block, steps (default 50)")
    ap.add_argument("--lag", type=float, default=LAG_M, help=f"tool lag threshold, m (default {LAG_M})")
    ap.add_argument("--tol", type=float, default=1e-9, help="largest state deviation accepted, m")
    args = ap.parse_args(argv)
    if args.block < 1 or not args.lag > 0 or not args.tol >= 0:
        ap.error("--block must be >= 1, --lag > 0 and --tol >= 0")
    from tqdm.auto import tqdm

    done: list[tuple[Path, dict]] = []
    for run in args.runs:
        bar = tqdm(total=None, desc=f"replay {run}", leave=False, file=sys.stderr)

        def tick(k: int, total: int, bar=bar) -> None:
            bar.total = total
            bar.update(1)

        try:
            c = replay_hook_contacts(run, tol=args.tol, progress=tick)
            rows = read_run(run)[1]
        except (ConfigError, ReplayDiverged) as e:
            bar.close()
            raise SystemExit(f"error: {e}") from None
        bar.close()
        if len(args.runs) == 1:
            print(f"{_label(run)} ({run})")
            print(report(c, args.block, args.lag, rows))
        done.append((run, summarise(c, args.lag, rows)))
    if len(done) > 1:
        print("| run | steps | robot on hook | longest | rope on hook | rope inside a step only "
              "| tool lag steps (robot on hook) | largest lag (cm) | free labelled: recorded | replayed |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for run, s in done:
            name = f"{run} (void)" if s["void"] else str(run)
            (lab, free), (lab2, free2) = s["free"]
            print(f"| {name} | {s['steps']} | {s['robot_steps']} | {s['longest_robot']} | "
                  f"{s['rope_steps']} | {s['rope_inside']} | {s['lag_steps']} ({s['lag_with_robot']}) | "
                  f"{100 * s['max_lag_m']:.1f} | {lab} of {free} | {lab2} of {free2} |")
        tot = {k: sum(s[k] for _, s in done) for k in ("steps", "robot_steps", "rope_steps", "lag_steps",
                                                        "lag_with_robot", "rope_inside", "robot_inside")}
        lab, free, lab2, free2 = (sum(s["free"][a][b] for _, s in done) for a in (0, 1) for b in (0, 1))
        with_robot = sum(s["robot_steps"] > 0 for _, s in done)
        print(f"\npooled: {len(done)} runs, {with_robot} with the robot on the hook; {tot['steps']} steps; "
              f"robot on the hook {tot['robot_steps']}, rope on the hook {tot['rope_steps']}; on the hook "
              f"inside a step but not at its end: the rope {tot['rope_inside']}, the robot "
              f"{tot['robot_inside']}; tool lag > {100 * args.lag:.0f} cm {tot['lag_steps']} "
              f"({tot['lag_with_robot']} with the robot on the hook)")
        if free:
            print(f"free-space steps labelled obstacle: {lab} of {free} ({100 * lab / free:.1f} %) as "
                  f"recorded; {lab2} of {free2} ({100 * lab2 / max(free2, 1):.1f} %) with the replay's "
                  "contacts counted as contact")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
