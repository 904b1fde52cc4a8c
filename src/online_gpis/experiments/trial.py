"""One trial of a sweep: its spec (:class:`TrialSpec`, :func:`make_trials`), the runner that makes
it (:class:`TrialRunner`; the default is :data:`online_gpis.experiments.run.run_trial`), and
:func:`execute_trial`, which runs it atomically into its folder.

A trial runs in a fresh ``.tmp-`` sibling folder carrying :data:`TMP_MARKER` and is renamed into
place only when its summary is written; a failure leaves ``error.txt`` and a summary of status
``"error"``. A finished, intact trial (its folder checks itself,
:func:`online_gpis.experiments.collect.load_trial`) is never run again unless it ended in error
and ``retry_errors`` asks for it.
"""

from __future__ import annotations

import datetime as dt
import importlib
import os
import shutil
import socket
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from online_gpis.config import ConfigError
from online_gpis.experiments.collect import DamagedTrial, load_trial
from online_gpis.experiments.records import (
    FILES_KEY,
    SUMMARY_NAME,
    _fsync_dir,
    file_manifest,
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


DEFAULT_TRIAL_FN = "online_gpis.experiments.run:run_trial"
ERROR_TXT = "error.txt"
TMP_PREFIX = ".tmp-"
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
