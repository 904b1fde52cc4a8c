"""The ``online-gpis`` command: thin wrappers around :mod:`online_gpis.experiments`.

    online-gpis run --task peg-t --method gpis --seed 0          one episode -> run folder
    online-gpis sweep --tasks peg-u,peg-t --methods gpis --trials 30 --out results/peg
    online-gpis table results/peg results/rope --out results/all  Table I (Markdown + CSV)
    online-gpis figures results/peg                              comparison plots
    online-gpis config --task peg-u --method gpis                print the resolved config

Bad input (an unknown task, a bad ``--set`` value, a layout that fails validation, a device
this machine lacks, an ``--out`` that cannot be created, a damaged results folder) ends the
command with one line on stderr, exit status 2, and nothing written. An episode that fails
once it has started (unstable physics, a full disk) ends ``run`` with one line and exit status
1, its folder marked in ``status.json``; a sweep whose every trial failed exits 1; Ctrl-C ends
any command with one line and exit status 130 (SIGTERM on ``run``: 143).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import NoReturn

from online_gpis.config import ConfigError, to_dict


def _split(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="dotted config override, repeatable (e.g. --set mppi.horizon=25 --set gpis.zeta=0.9)",
    )


def cmd_run(args: argparse.Namespace) -> int:
    from online_gpis.experiments.run import NewRunFolder, make_config, run_episode, run_name
    from online_gpis.experiments.sweep import sigterm_as_exit

    overrides = list(args.overrides)
    if args.layout is not None:
        overrides.append(f"layout={args.layout}")
    if args.max_steps is not None:
        overrides.append(f"max_steps={args.max_steps}")
    cfg = make_config(args.task, args.method, args.seed, overrides)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = run_name(cfg)  # the layout file's stem with --layout, else the task id
    folder = NewRunFolder(args.out, f"{stamp}-{name}-{cfg.method}-s{cfg.seed}")
    # run_episode creates the folder (exclusively: "-2"... when taken) only once the device,
    # task (layout, env options), controller and first plan have been built: bad input leaves
    # nothing on disk; a failure after that leaves the folder marked in status.json
    try:
        with sigterm_as_exit():
            summary = run_episode(cfg, folder, progress=not args.quiet)
    except ConfigError:
        raise
    except Exception as e:  # noqa: BLE001 - the episode failed after it started: one line
        where = f" (run folder {folder.path}: status.json, error.txt)" if folder.path else ""
        print(f"online-gpis run: error: {type(e).__name__}: {e}{where}", file=sys.stderr)
        return 1
    except BaseException:
        if folder.path is not None:
            print(f"online-gpis run: stopped; run folder {folder.path} is marked incomplete",
                  file=sys.stderr)
        raise
    out = folder.path
    verdict = "SUCCESS" if summary["success"] else "FAILURE"
    print(
        f"{verdict}: {name} / {cfg.method} / seed {cfg.seed} in {summary['steps']} control "
        f"steps ({summary['wall_s']:.1f} s wall, controller median "
        f"{summary['controller_median_s'] * 1e3:.1f} ms/step)"
    )
    print(f"run folder: {out}")
    if summary.get("figure"):
        print(f"figure: {out / summary['figure']}")
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    from online_gpis.experiments.run import make_config

    cfg = make_config(args.task, args.method, args.seed, args.overrides)
    print(json.dumps(to_dict(cfg), indent=2))
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from online_gpis.experiments.sweep import make_trials, run_sweep
    from online_gpis.experiments.table import write_table

    if args.trials < 1:
        raise ConfigError(f"--trials must be >= 1, got {args.trials}")
    if args.first_seed < 0:
        raise ConfigError(f"--first-seed must be >= 0, got {args.first_seed}")
    if not _split(args.tasks) or not _split(args.methods):
        raise ConfigError("--tasks and --methods each need at least one name")
    trials = make_trials(
        _split(args.tasks), _split(args.methods), range(args.first_seed, args.first_seed + args.trials),
        overrides=tuple(args.overrides),
    )
    rows = run_sweep(
        trials, args.out, executor=args.executor, workers=args.workers, address=args.address,
        progress=not args.quiet, retry_errors=args.retry_errors,
    )
    n_err = sum(1 for r in rows if r.get("status") == "error")
    hint = "; --retry-errors runs them again" if n_err and not args.retry_errors else ""
    print(f"{len(rows)} trials finished in {args.out} ({n_err} errors{hint})")
    print(write_table(args.out))
    if rows and n_err == len(rows):
        first = next(r.get("error") for r in rows if r.get("status") == "error")
        print(f"online-gpis sweep: error: all {n_err} trials failed (e.g. {rows[0].get('key')}: "
              f"{first})", file=sys.stderr)
        return 1
    return 0


def _table_sources(args: argparse.Namespace) -> tuple[list[dict], Path]:
    """The trial rows of ``args.results`` (results folders and trials.csv files) and the
    folder the outputs go to (``--out``, or the one results folder)."""
    from online_gpis.experiments.table import gather

    sources = [Path(s) for s in args.results]
    for s in sources:
        if not s.exists():
            raise ConfigError(f"{s}: no such results folder or trials.csv")
    if args.out is not None:
        out = Path(args.out)
    elif len(sources) == 1 and sources[0].is_dir():
        out = sources[0]
    else:
        raise ConfigError("several sources or a trials.csv: name the folder to write to with --out")
    rows = gather(sources)  # a duplicate or damaged trial: ValueError, one line from main()
    from online_gpis.experiments.table import incomplete_runs

    skipped = [p for s in sources if s.is_dir() for p in incomplete_runs(s)]
    if skipped:
        print(f"skipped {len(skipped)} incomplete run folder(s) without summary.json (their "
              f"status.json says why), e.g. {skipped[0]}", file=sys.stderr)
    if not rows:
        names = ", ".join(str(s) for s in sources)
        raise ConfigError(
            f"no finished trials under {names} (a sweep writes <task>/<method>/seed-NNN/summary.json)"
        )
    return rows, out


def cmd_table(args: argparse.Namespace) -> int:
    from online_gpis.experiments.table import (
        TRIALS_CSV,
        check_outputs_are_ours,
        write_table,
        write_trials_csv,
    )

    rows, out = _table_sources(args)  # damaged trials: one line naming them, no files
    check_outputs_are_ours(out)  # a table1.md or trials.csv of someone else's: refused
    out.mkdir(parents=True, exist_ok=True)
    write_trials_csv(rows, out / TRIALS_CSV)
    print(write_table(out, rows))
    if args.surface:
        from online_gpis.experiments.surface import surface_table, trial_surfaces
        from online_gpis.experiments.variants import config_variant

        surfaces = trial_surfaces(args.results)
        for t in surfaces:  # a row per variant, as in Table I
            t["variant"] = config_variant(t["dir"], t) or ""
        text = surface_table(surfaces)
        (out / "surface.md").write_text(text)
        print(text)
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    from online_gpis.experiments.recording import view

    return view(Path(args.run))


def cmd_figures(args: argparse.Namespace) -> int:
    from online_gpis.experiments.plots import plot_comparison

    rows, out = _table_sources(args)  # figures write images only
    folders = [Path(s) for s in args.results if Path(s).is_dir()]
    chosen = []
    for key in args.trial or []:  # every chosen trial is found before anything is drawn
        found = [f / key for f in folders if (f / key / "summary.json").is_file()]
        if not found:
            known = sorted(str(r["key"]) for r in rows if r.get("key"))[:5]
            where = ", ".join(str(f) for f in folders) or "no results folder (only trials.csv files)"
            raise ConfigError(f"no finished trial {key!r} under {where} (keys look like {known})")
        chosen.append((key, found[0]))
    out.mkdir(parents=True, exist_ok=True)
    path = plot_comparison(rows, out / "comparison.png")
    print(f"comparison: {path}")
    for key, trial in chosen:
        from online_gpis.experiments.figures import replot_trial

        img = out / f"fig_{key.replace('/', '_')}.png"
        print(f"figures of {key} (its task's: Fig. 2 for the peg, Figs. 3 and 4 for the rope): "
              f"{replot_trial(trial, img)}")
    figs = sorted(p for f in folders for p in f.glob("*/*/seed-*/figure.png"))
    print(f"per-trial figures: {len(figs)} (e.g. {figs[0]})" if figs else "")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from online_gpis.methods import METHODS
    from online_gpis.tasks.registry import runnable_tasks

    TASK_IDS = runnable_tasks()  # noqa: N806 - the registry's list, read once

    parser = argparse.ArgumentParser(
        prog="online-gpis",
        description="Online GPIS obstacle modelling and avoidance with MPPI (Kumar & Berenson).",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run one episode and write a run folder with a figure")
    p.add_argument("--task", default="peg-t", choices=TASK_IDS)
    p.add_argument("--method", default="gpis", choices=list(METHODS))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--layout", default=None, help="a layout YAML/JSON file (peg tasks)")
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--out", default="runs/run", help="parent folder of the run folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_common(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("config", help="print the resolved config of a task and method")
    p.add_argument("--task", default="peg-t", choices=TASK_IDS)
    p.add_argument("--method", default="gpis", choices=list(METHODS))
    p.add_argument("--seed", type=int, default=0)
    _add_common(p)
    p.set_defaults(func=cmd_config)

    p = sub.add_parser("sweep", help="run task x method x seed trials, resumably, in parallel")
    p.add_argument("--tasks", default="peg-u,peg-i,peg-t")
    p.add_argument("--methods", default="gpis,gpis-no-uncertainty,tampc")
    p.add_argument("--trials", type=int, default=30, help="seeds per (task, method)")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--out", default="results/peg")
    p.add_argument("--executor", default="local", choices=["local", "ray"])
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--address", default=None, help="Ray cluster address (with --executor ray)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument(
        "--retry-errors", action="store_true",
        help="also run again the trials that finished with status error (a resume redoes "
        "unfinished and damaged trials always, and keeps error trials without this flag)",
    )
    _add_common(p)
    p.set_defaults(func=cmd_sweep)

    sources_help = (
        "results folders of sweeps and/or trials.csv files (e.g. the committed "
        "docs/results/*_trials.csv); several together make one table"
    )
    out_help = "folder for the outputs (default: the one results folder; needed with several)"
    p = sub.add_parser("table", help="Table I from results folders (writes table1.md/.csv, trials.csv)")
    p.add_argument("results", nargs="+", help=sources_help)
    p.add_argument("--out", default=None, help=out_help)
    p.add_argument("--surface", action="store_true",
                   help="also the surface-recovery columns per row (median [IQR]; writes surface.md)")
    p.set_defaults(func=cmd_table)

    p = sub.add_parser(
        "figures",
        help="per-task comparison with the paper, and the figures of chosen trials (Fig. 2-4)",
    )
    p.add_argument("results", nargs="+", help=sources_help)
    p.add_argument("--out", default=None, help=out_help)
    p.add_argument(
        "--trial", action="append", metavar="KEY",
        help="redraw this trial's figures from its folder, e.g. peg-u/tampc/seed-003 "
        "(repeatable); written as <results>/fig_<key>.png (the rope adds fig_<key>_gpis.png)",
    )
    p.set_defaults(func=cmd_figures)

    p = sub.add_parser("view", help="open a run's Rerun recording (episode.rrd, --set record=rerun)")
    p.add_argument("run", help="a run folder (or its episode.rrd)")
    p.set_defaults(func=cmd_view)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ConfigError, ValueError, OSError) as e:  # OSError: names its path (e.filename)
        print(f"online-gpis {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"online-gpis {args.command}: interrupted", file=sys.stderr)
        return 130
    except SystemExit as e:  # SIGTERM (sigterm_as_exit): one line, its exit status
        code = e.code if isinstance(e.code, int) else 1
        if code > 128:
            print(f"online-gpis {args.command}: stopped by signal {code - 128}", file=sys.stderr)
        return code


def run_as_module() -> NoReturn:
    """``python -m online_gpis.cli``: :func:`main`, then exit with its status (130 on Ctrl-C).

    Under ``-m``, CPython (3.11 to 3.13) exits by SIGINT (status -2 to a parent) instead of
    the status given whenever a KeyboardInterrupt ended a string ``exec``/``eval`` anywhere
    during the run, even one that was caught later: ``PyRun_String`` sets the runtime's
    "unhandled keyboard interrupt" flag and ``Py_RunMain`` checks it at exit. Ctrl-C landing
    in a library's lazily exec'd code does this. Every string ``exec`` clears the flag before
    it runs its code, so an empty one just before exiting keeps the status, and the normal
    shutdown (atexit handlers: Rerun's flush of a recording, buffered streams) still runs. The
    ``online-gpis`` script runs as a file, which never takes the check.
    """
    code = main()
    exec("")  # noqa: S102 - clears the flag above; runs nothing
    sys.exit(code)


if __name__ == "__main__":
    run_as_module()
