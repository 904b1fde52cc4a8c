"""Run many trials (task x method x seed) into one results folder, resumably.

Layout of a sweep folder ``out``::

    out/sweep.json                       trial list, command, versions, executor (per invocation)
    out/trials.csv                       one row per finished trial (from the summaries)
    out/<task>/<method>/seed-<NNN>/      one finished trial: the trial function's files and
        summary.json                     written last; its presence means "finished"
        error.txt                        traceback, only for status "error"

A trial runs in a hidden sibling ``out/<task>/<method>/.tmp-seed-<NNN>-<hex>/``, which holds the
sweep's marker file (``.online-gpis-tmp``) from its creation; when the trial has returned (or
raised), the sweep writes ``summary.json`` there and renames the folder into place in one
``os.rename``. A sweep killed at any moment therefore leaves finished trials intact and at most
some ``.tmp-*`` folders, which never count and are removed at the next start: only those with
the marker (a ``.tmp-`` folder of someone else's is left alone). Running the same sweep again
skips finished trials.

The sweep writes only into a folder of its own: ``out`` must be new, empty, or a sweep folder
(its ``sweep.json`` carries the sweep's marker); ``table1.md``, ``table1.csv`` and ``trials.csv``
there are overwritten only when they are the sweep's own (they start as ours do).

Before any trial starts (and before anything is written) the whole grid is validated when the
trial function is a :class:`~online_gpis.experiments.trial.TrialRunner` (its ``validate``; the default checks
every (task, method, overrides) cell: config, device, layout, env options, controller). A
resume redoes damaged trials (``summary.json`` unreadable or a record file that does not match
the size and SHA-256 listed in it, see :func:`online_gpis.experiments.collect.load_trial`),
reporting each by path; trials that finished with status ``"error"`` are kept unless
``retry_errors=True`` (CLI: ``--retry-errors``).

>>> trials = make_trials(["peg-t"], ["gpis", "tampc"], seeds=30)
>>> rows = run_sweep(trials, "runs/table1", executor="local", workers=2)

The trial function has the signature ``trial_fn(spec: TrialSpec, out_dir: Path) -> dict`` and
returns at least ``success`` (bool) and ``steps`` (int); it is given as a callable or as a
``"module:function"`` string, resolved lazily (in the worker).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import signal
import socket
import sys
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from online_gpis.config import ConfigError
from online_gpis.experiments.collect import DamagedTrial, collect, load_trial
from online_gpis.experiments.executors import EXECUTORS, make_executor
from online_gpis.experiments.provenance import git_sha, versions
from online_gpis.experiments.records import (
    make_dir,
    write_json,
)
from online_gpis.experiments.trial import (
    DEFAULT_TRIAL_FN,
    ERROR_TXT,
    REQUIRED_KEYS,
    TMP_MARKER,
    TMP_PREFIX,
    WRITTEN_BY,
    TrialFn,
    TrialRunner,
    TrialSpec,
    _describe_fn,
    _keeps,
    _now,
    execute_trial,
    make_trials,
    read_summary,
    resolve_trial_fn,
)


class SweepBusy(ConfigError, RuntimeError):
    """Another sweep holds the output folder's lock."""


SWEEP_JSON = "sweep.json"
LOCK_NAME = ".sweep.lock"


# --------------------------------------------------------------------------- the sweep
def remove_stale_tmp(out: Path) -> list[Path]:
    """Delete the ``.tmp-*`` trial folders a killed sweep left (those with its marker file,
    :data:`TMP_MARKER`; others are not the sweep's and stay); return what was removed."""
    removed = []
    for p in sorted(out.glob(f"*/*/{TMP_PREFIX}*")):
        if p.is_dir() and not p.is_symlink() and (p / TMP_MARKER).is_file():
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


@contextlib.contextmanager
def sigterm_as_exit() -> Iterator[None]:
    """SIGTERM (``kill``, a job scheduler's time limit) ends the sweep as Ctrl-C does: workers
    stopped at once, ``sweep.json`` and ``trials.csv`` written. Installed only in the main
    thread and only over the default handler, and restored afterwards."""
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    ):
        yield
        return

    def _raise(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        if signal.getsignal(signal.SIGTERM) is _raise:  # leave a handler set meanwhile alone
            signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextlib.contextmanager
def _sweep_lock(out: Path) -> Iterator[None]:
    """Exclusive lock on ``out`` so two sweeps never share (and clean) one folder.

    The kernel drops the lock when the process dies, even by SIGKILL.
    """
    try:
        f = (out / LOCK_NAME).open("w")
    except OSError as e:
        raise ConfigError(f"cannot write in sweep folder {out}: {e.strerror or e}") from None
    with f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepBusy(
                f"another sweep is running in {out} (it holds {out / LOCK_NAME}); wait for it "
                "or use another --out"
            ) from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _command(argv: list[str], cwd: str) -> list[str]:
    """The command line as recorded in sweep.json: a program path under ``cwd`` (the console
    script of a project's virtual environment) relative to it, so that the record names no path
    of this machine's beyond ``cwd`` itself."""
    if not argv:
        return []
    prog = argv[0]
    with contextlib.suppress(ValueError):
        rel = os.path.relpath(prog, cwd) if os.path.isabs(prog) else prog
        if not rel.startswith(".."):
            prog = rel
    return [prog, *argv[1:]]


def _read_sweep_json(path: Path) -> dict[str, Any]:
    """``sweep.json``'s content, refused (ConfigError) when damaged or not a sweep's record
    (neither the marker :data:`WRITTEN_BY` nor, for records of older versions, trials and
    invocations with their trial functions)."""
    try:
        data = json.loads(path.read_bytes())
        if not isinstance(data, dict):
            raise ValueError(f"holds {type(data).__name__}, not an object")
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise ConfigError(
            f"{path} is damaged ({e}); move it away to start a new trial history"
        ) from None
    legacy = (
        isinstance(data.get("trials"), list) and isinstance(data.get("invocations"), list)
        and all(isinstance(i, dict) and "trial_fn" in i for i in data["invocations"])
    )
    if data.get("written_by") != WRITTEN_BY and not legacy:
        raise ConfigError(
            f"{path} was not written by {WRITTEN_BY}; this folder is not a sweep's: choose "
            "another --out"
        )
    return data


def check_sweep_folder(out: Path) -> None:
    """Refuse (ConfigError) an ``out`` that is not the sweep's to write in: one that exists and
    is neither empty nor a sweep folder (``sweep.json`` of :func:`_read_sweep_json`), or one
    whose ``table1.md``, ``table1.csv`` or ``trials.csv`` the sweep did not write."""
    from online_gpis.experiments.table import check_outputs_are_ours

    if not out.is_dir():
        return  # new (or not a folder: make_dir says so)
    if (out / SWEEP_JSON).exists():
        _read_sweep_json(out / SWEEP_JSON)
        check_outputs_are_ours(out)
        return
    try:
        entries = sorted(p.name for p in out.iterdir() if p.name != LOCK_NAME)
    except OSError as e:
        raise ConfigError(f"cannot read sweep folder {out}: {e.strerror or e}") from None
    if entries:
        shown = ", ".join(entries[:3]) + (f" and {len(entries) - 3} more" if len(entries) > 3 else "")
        raise ConfigError(
            f"--out {out} is not a sweep folder (no {SWEEP_JSON}) and holds {shown}; a sweep "
            "writes only into a new or empty folder or one of its own: choose another --out"
        )


def check_ray_address(address: str, timeout_s: float = 5.0) -> None:
    """Refuse (ConfigError) a Ray address ``host:port`` (or ``ray://host:port``) where nothing
    accepts a connection within ``timeout_s``, instead of waiting on Ray's own retries;
    ``auto`` and other forms are left to Ray."""
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise ConfigError(
            f"--address {address}: nothing answers there ({e.strerror or e}); start the cluster "
            "(ray start --head) or check the address"
        ) from None


def _write_sweep_json(
    out: Path,
    trials: Sequence[TrialSpec],
    invocation: dict[str, Any],
) -> dict[str, Any]:
    """Merge this invocation into ``out/sweep.json`` (trial union, invocation history)."""
    path = out / SWEEP_JSON
    data: dict[str, Any] = {"trials": [], "invocations": []}
    if path.is_file():
        data = _read_sweep_json(path)
    data["written_by"] = WRITTEN_BY
    known = {TrialSpec.from_dict(t).key: t for t in data.get("trials", [])}
    for t in trials:
        known.setdefault(t.key, t.to_dict())
    data["trials"] = [known[k] for k in sorted(known)]
    invocations = [i for i in data.get("invocations", []) if i.get("id") != invocation["id"]]
    data["invocations"] = invocations + [invocation]
    write_json(path, data)
    return data


def _check_trials(trials: Sequence[TrialSpec], out: Path) -> None:
    keys: dict[str, TrialSpec] = {}
    for t in trials:
        if not isinstance(t, TrialSpec):
            raise TypeError(f"expected TrialSpec, got {t!r}")
        if t.key in keys and keys[t.key] != t:
            raise ConfigError(f"two trials share the folder {t.key}: {keys[t.key]} and {t}")
        keys[t.key] = t
    for t in keys.values():
        done = read_summary(out / t.key)
        if done is not None and tuple(done.get("overrides", ())) != t.overrides:
            raise ConfigError(
                f"{t.key} is finished with overrides {done.get('overrides')}, but this sweep "
                f"asks for {list(t.overrides)}; use another output folder"
            )


def run_sweep(
    trials: Sequence[TrialSpec],
    out: str | Path,
    trial_fn: str | TrialFn | TrialRunner = DEFAULT_TRIAL_FN,
    executor: str = "local",
    workers: int = 1,
    address: str | None = None,
    progress: bool = True,
    meta: dict[str, Any] | None = None,
    retry_errors: bool = False,
    report: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every unfinished trial of ``trials`` into ``out``; return all their summaries.

    Nothing is written until the arguments and, when the trial function is a
    :class:`TrialRunner`, the whole grid have been checked (``validate(trials, devices=executor != "ray")``:
    a Ray cluster's workers may have devices this machine lacks).

    Args:
        trials: the trials; keys (``task/method/seed-NNN``) must be unique.
        out: sweep folder (created).
        trial_fn: ``trial_fn(spec, out_dir) -> dict`` as a picklable callable or a
            ``"module:function"`` string (default: the episode runner).
        executor: ``"local"`` (spawned process pool; in-process for one worker) or ``"ray"``.
        workers: parallel trials for ``local``; CPUs of a locally started Ray instance.
        address: Ray cluster address (``None``: use the current Ray session or start one).
        progress: show a tqdm bar with ETA over all trials (finished ones count as done).
        meta: extra JSON-able description of the run (resolved config, CLI options) for
            ``sweep.json``.
        retry_errors: run trials again that finished with status ``"error"``.
        report: called with one line per damaged trial found (default: print to stderr).

    Returns:
        One summary per trial, in the order of ``trials``; ``status`` is ``"ok"`` or
        ``"error"``. ``out/trials.csv`` and ``out/sweep.json`` are up to date on return.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; known: {list(EXECUTORS)}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if address is not None and executor != "ray":
        raise ConfigError(f"--address {address!r} is only for --executor ray (got {executor!r})")
    out = Path(out)
    trials = list(dict.fromkeys(trials))  # drop exact duplicates, keep order
    if report is None:
        def report(line: str) -> None:
            print(line, file=sys.stderr)

    # fail fast on a bad name or grid, before any worker starts or anything is written
    fn = resolve_trial_fn(trial_fn)
    for t in trials:
        if not isinstance(t, TrialSpec):
            raise TypeError(f"expected TrialSpec, got {t!r}")
    if isinstance(fn, TrialRunner):
        fn.validate(trials, devices=executor != "ray")
    check_sweep_folder(out)  # a folder of someone else's: refused before anything is written
    if executor == "ray" and address is not None:
        check_ray_address(address)
    make_dir(out, "sweep folder")
    _check_trials(trials, out)

    with _sweep_lock(out), sigterm_as_exit():
        remove_stale_tmp(out)
        results: dict[str, dict[str, Any]] = {}
        todo: list[TrialSpec] = []
        redone: list[str] = []
        for t in trials:
            try:
                done = load_trial(out / t.key)
            except DamagedTrial as e:
                report(f"sweep: redoing damaged trial {e}")
                redone.append(str(e))
                done = None
            if _keeps(done, retry_errors):
                results[t.key] = done
            else:
                todo.append(t)

        invocation: dict[str, Any] = {
            "id": uuid.uuid4().hex,
            "started_at": _now(),
            "finished_at": None,
            "command": _command(sys.argv, os.getcwd()),
            "cwd": os.getcwd(),
            "host": socket.gethostname(),
            "trial_fn": _describe_fn(trial_fn),
            "executor": {"name": executor, "workers": workers, "address": address},
            "n_trials": len(trials),
            "n_skipped": len(results),
            "retry_errors": retry_errors,
            "redone_damaged": redone,
            "meta": meta or {},
            "git": git_sha(),
            "versions": versions(),
        }
        _write_sweep_json(out, trials, invocation)

        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=len(trials), initial=len(results), unit="trial", desc="sweep")
        n_err = sum(r.get("status") != "ok" for r in results.values())
        try:
            if todo:
                with make_executor(executor, workers, address) as ex:
                    invocation["executor"] = ex.info()
                    items = [(t, str(out), trial_fn, retry_errors) for t in todo]
                    for summary in ex.imap_unordered(execute_trial, items):
                        results[summary["key"]] = summary
                        n_err += summary.get("status") != "ok"
                        if bar is not None:
                            bar.set_postfix(errors=n_err, last=summary["key"], refresh=False)
                            bar.update(1)
        finally:
            if bar is not None:
                bar.close()
            invocation["finished_at"] = _now()
            invocation["n_run"] = len(results) - invocation["n_skipped"]
            _write_sweep_json(out, trials, invocation)
            collect(out, skip_damaged=True)  # regenerates trials.csv (damaged folders reported
            # by the table, which refuses to count them)
    return [results[t.key] for t in trials]


#: the sweep's names, and those of one trial (:mod:`online_gpis.experiments.trial`) it re-exports
__all__ = [
    "DEFAULT_TRIAL_FN", "ERROR_TXT", "LOCK_NAME", "REQUIRED_KEYS", "SWEEP_JSON", "TMP_MARKER",
    "TMP_PREFIX", "WRITTEN_BY", "SweepBusy", "TrialFn", "TrialRunner", "TrialSpec",
    "check_ray_address", "check_sweep_folder", "execute_trial", "make_trials", "read_summary",
    "remove_stale_tmp", "resolve_trial_fn", "run_sweep", "sigterm_as_exit",
]
