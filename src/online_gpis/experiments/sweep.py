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
trial function is a :class:`TrialRunner` (its ``validate(trials, devices=...)``; the default runner's checks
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
import datetime as dt
import fcntl
import importlib
import importlib.metadata
import json
import os
import shutil
import signal
import socket
import sys
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from online_gpis.config import ConfigError
from online_gpis.experiments.collect import DamagedTrial, collect, load_trial
from online_gpis.experiments.executors import EXECUTORS, make_executor
from online_gpis.experiments.provenance import git_sha, versions
from online_gpis.experiments.records import (
    FILES_KEY,
    SUMMARY_NAME,
    _fsync_dir,
    file_manifest,
    make_dir,
    write_json,
    write_summary,
)

TrialFn = Callable[["TrialSpec", Path], dict]


@runtime_checkable
class TrialRunner(Protocol):
    """What a sweep runs its trials with (the default: ``online_gpis.experiments.run:run_trial``).

    ``run`` makes one trial in its (fresh, temporary) folder and returns its summary (at least
    ``success`` and ``steps``); ``validate`` checks the whole grid before any trial starts or
    anything is written (raise ``ConfigError`` naming the cell). A plain callable
    ``fn(spec, out_dir) -> dict`` is a runner with no validation.
    """

    def run(self, spec: TrialSpec, out_dir: Path) -> dict[str, Any]: ...

    def validate(self, trials: Sequence[TrialSpec], devices: bool = True) -> None: ...


class SweepBusy(ConfigError, RuntimeError):
    """Another sweep holds the output folder's lock."""

DEFAULT_TRIAL_FN = "online_gpis.experiments.run:run_trial"
SWEEP_JSON = "sweep.json"
ERROR_TXT = "error.txt"
TMP_PREFIX = ".tmp-"
LOCK_NAME = ".sweep.lock"
#: the marker file in each of the sweep's temporary trial folders: only these are ever removed
TMP_MARKER = ".online-gpis-tmp"
#: ``sweep.json``'s marker: which program wrote it
WRITTEN_BY = "online-gpis sweep"
#: Summary keys the trial function must return.
REQUIRED_KEYS: tuple[str, ...] = ("success", "steps")
@dataclass(frozen=True)
class TrialSpec:
    """One episode of the sweep.

    Args:
        task: task id, e.g. ``"peg-t"``.
        method: method id, e.g. ``"gpis"``.
        seed: non-negative episode seed.
        overrides: dotted config overrides for the run (``("mppi.horizon=25",)``).
    """

    task: str
    method: str
    seed: int
    overrides: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("task", "method"):
            v = getattr(self, name)
            if not isinstance(v, str) or not v or "/" in v or v.startswith("."):
                raise ConfigError(f"{name}: {v!r} must be a non-empty name without '/'")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed: expected a non-negative integer, got {self.seed!r}")
        if not isinstance(self.overrides, tuple) or not all(
            isinstance(o, str) and "=" in o for o in self.overrides
        ):
            raise ConfigError(f"overrides: expected a tuple of 'key=value', got {self.overrides!r}")

    @property
    def key(self) -> str:
        """Relative trial folder, ``"<task>/<method>/seed-<NNN>"``."""
        return f"{self.task}/{self.method}/seed-{self.seed:03d}"

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (overrides as a list)."""
        return {
            "task": self.task,
            "method": self.method,
            "seed": self.seed,
            "overrides": list(self.overrides),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrialSpec:
        """Inverse of :meth:`to_dict`."""
        return cls(
            task=data["task"],
            method=data["method"],
            seed=int(data["seed"]),
            overrides=tuple(data.get("overrides", ())),
        )


def make_trials(
    tasks: Iterable[str],
    methods: Iterable[str],
    seeds: int | Iterable[int],
    overrides: Sequence[str] = (),
) -> list[TrialSpec]:
    """The grid ``tasks x methods x seeds`` (``seeds=30`` means seeds 0..29), seed-major.

    Seed-major order (seed 0 of every task and method, then seed 1, ...) means a sweep stopped
    halfway has about the same number of finished seeds in every cell of the table.
    """
    seed_list = list(range(seeds)) if isinstance(seeds, int) else list(seeds)
    ov = tuple(overrides)
    return [
        TrialSpec(task, method, seed, ov)
        for seed in seed_list
        for task in tasks
        for method in methods
    ]


# --------------------------------------------------------------------------- helpers
def resolve_trial_fn(trial_fn: str | TrialFn | TrialRunner) -> TrialFn | TrialRunner:
    """A :class:`TrialRunner` or a callable from ``"package.module:name"`` (imported now), or
    the runner or callable itself."""
    if isinstance(trial_fn, TrialRunner) or callable(trial_fn):
        return trial_fn
    if not isinstance(trial_fn, str) or ":" not in trial_fn:
        raise ValueError(f"trial_fn must be a callable or 'module:function', got {trial_fn!r}")
    mod_name, _, attr = trial_fn.partition(":")
    obj: Any = importlib.import_module(mod_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    if not (isinstance(obj, TrialRunner) or callable(obj)):
        raise TypeError(f"{trial_fn} is neither a TrialRunner nor callable")
    return obj


def _run_with(fn: TrialFn | TrialRunner) -> TrialFn:
    """The function that makes one trial: a runner's ``run``, or the callable itself."""
    return fn.run if isinstance(fn, TrialRunner) else fn


def _describe_fn(trial_fn: str | TrialFn | TrialRunner) -> str:
    if isinstance(trial_fn, str):
        return trial_fn
    return f"{getattr(trial_fn, '__module__', '?')}:{getattr(trial_fn, '__qualname__', '?')}"


def _now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


def read_summary(trial_dir: Path) -> dict[str, Any] | None:
    """The trial's summary if it is finished and intact, else ``None`` (damaged counts as not
    finished; :func:`online_gpis.experiments.collect.load_trial` says what is wrong)."""
    try:
        return load_trial(trial_dir)
    except DamagedTrial:
        return None


def _keeps(summary: dict[str, Any] | None, retry_errors: bool) -> bool:
    """Whether a finished trial's summary stands (is not to be run again)."""
    return summary is not None and not (retry_errors and summary.get("status") == "error")


# --------------------------------------------------------------------------- one trial
def execute_trial(
    spec: TrialSpec, out: str | Path, trial_fn: str | TrialFn | TrialRunner, retry_errors: bool = False
) -> dict[str, Any]:
    """Run one trial into ``out/<spec.key>`` atomically; return its summary.

    Skips a finished, intact trial (returns its stored summary; with ``retry_errors``, not one
    of status ``"error"``). Otherwise runs ``trial_fn`` in a fresh ``.tmp-`` sibling folder,
    records ``status`` ``"ok"`` or ``"error"`` (with the traceback in the summary and
    ``error.txt``), lists the record files' sizes and checksums (``files``), writes
    ``summary.json`` last and renames the folder into place (a damaged or retried folder there
    is first renamed aside, then removed). Exceptions of the trial function never escape;
    ``KeyboardInterrupt`` does.

    Args:
        spec: the trial.
        out: sweep folder.
        trial_fn: callable or ``"module:function"`` string.
        retry_errors: run a trial again that finished with status ``"error"``.

    Returns:
        The summary dict as written to ``summary.json``.
    """
    out = Path(out)
    final = out / spec.key
    done = read_summary(final)
    if _keeps(done, retry_errors):
        return done
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / f"{TMP_PREFIX}{final.name}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    (tmp / TMP_MARKER).write_text(f"a temporary trial folder of {WRITTEN_BY}; removed when stale\n")

    summary: dict[str, Any] = {}
    t0 = time.perf_counter()
    try:
        result = _run_with(resolve_trial_fn(trial_fn))(spec, tmp)
        if not isinstance(result, dict):
            raise TypeError(f"trial_fn returned {type(result).__name__}, expected a dict")
        missing = [k for k in REQUIRED_KEYS if k not in result]
        if missing:
            raise KeyError(f"trial_fn result lacks required key(s) {missing}")
        summary.update(result)
        summary["status"] = "ok"
    except Exception as e:
        tb = traceback.format_exc()
        (tmp / ERROR_TXT).write_text(tb)
        summary.update(
            status="error",
            error=f"{type(e).__name__}: {e}",
            traceback=tb,
            success=None,
            steps=None,
        )
    elapsed = time.perf_counter() - t0
    summary.setdefault("wall_s", elapsed)
    if summary["status"] == "error":
        summary["wall_s"] = elapsed
    # The spec is authoritative for the identity of the trial.
    summary.update(spec.to_dict())
    summary.update(
        key=spec.key,
        trial_fn=_describe_fn(trial_fn),
        finished_at=_now(),
        host=socket.gethostname(),
        pid=os.getpid(),
    )
    summary[FILES_KEY] = file_manifest(tmp)
    summary = write_summary(tmp / SUMMARY_NAME, summary)
    _fsync_dir(tmp)
    if final.exists():
        existing = read_summary(final)
        if _keeps(existing, retry_errors):  # finished concurrently elsewhere: keep the first
            shutil.rmtree(tmp, ignore_errors=True)
            return existing
        # unfinished, damaged or retried: move it aside (a .tmp- name, never counted, removed
        # by the next start if this process dies here), then put the new one in place
        old = final.parent / f"{TMP_PREFIX}{final.name}-old-{uuid.uuid4().hex[:8]}"
        (final / TMP_MARKER).write_text(f"a trial folder of {WRITTEN_BY} being replaced\n")
        os.rename(final, old)
        os.rename(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(tmp, final)
    _fsync_dir(final.parent)
    return read_summary(final) or summary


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
