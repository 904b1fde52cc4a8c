"""Table I from run folders: collect trial summaries, aggregate, compare with the paper.

Everything here reads only the files a sweep wrote (``<out>/<task>/<method>/seed-<NNN>/
summary.json``), so tables are regenerated from run folders alone:

>>> rows = collect("runs/table1")            # also rewrites runs/table1/trials.csv
>>> table = make_table(rows)                 # one dict per (task, method)
>>> print(write_table("runs/table1"))        # table1.md + table1.csv, returns the markdown

Statistics: success rate (the fraction that reached the goal) with a 95% Wilson score interval
over the trials that finished without error; control steps of the successful trials as mean and
95% t-interval half-width. Trials whose ``status`` is ``"error"`` are counted in their own column
and excluded from both.

A trial folder checks itself: its ``summary.json`` (written last) lists the size and SHA-256 of
each record file (``files``; figures and media, which can be redrawn, are left out).
:func:`load_trial` compares them; a damaged trial (summary.json unreadable, a record file missing,
truncated or changed) is never counted: :func:`collect` names it by path (:class:`DamagedTrials`)
and a sweep on the folder redoes it. Folders written before this check existed carry no list
and are read unchecked.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from online_gpis.config import is_neutral, neutral_keys
from online_gpis.experiments.paper import PAPER_TRIALS, order_key, paper_result
from online_gpis.experiments.records import (
    FILES_KEY,
    SEAL_KEY,
    STATUS_NAME,
    SUMMARY_NAME,
    _sha256,
    summary_seal,
)

TRIALS_CSV = "trials.csv"
#: Leading columns of ``trials.csv``; any other summary key follows alphabetically.
TRIAL_COLUMNS: tuple[str, ...] = (
    "key",
    "task",
    "method",
    "seed",
    "status",
    "success",
    "steps",
    "wall_s",
    "overrides",
    "error",
)
#: Summary keys too long for a CSV cell (kept in summary.json / error.txt).
_CSV_EXCLUDE = frozenset({"traceback"})

TABLE_COLUMNS: tuple[str, ...] = (
    "task",
    "method",
    "variant",
    "n",
    "n_errors",
    "n_valid",
    "n_success",
    "success_rate",
    "success_lo",
    "success_hi",
    "steps_mean",
    "steps_ci",
    "steps_n",
    "paper_success",
    "paper_success_lo",
    "paper_success_hi",
    "paper_steps_mean",
    "paper_steps_ci",
)


# --------------------------------------------------------------------------- statistics
def _z(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    return float(stats.norm.ppf(0.5 + confidence / 2.0))


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion ``k / n``.

    With ``p = k / n`` and ``z`` the two-sided normal quantile,
    ``(p + z²/2n ± z sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)``.

    Args:
        k: successes, ``0 <= k <= n``.
        n: trials.
        confidence: two-sided coverage, e.g. 0.95.

    Returns:
        ``(lo, hi)`` in [0, 1]; ``(nan, nan)`` when ``n == 0``.
    """
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return (math.nan, math.nan)
    z = _z(confidence)
    p = k / n
    denom = 1.0 + z * z / n
    center = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n))
    # At k = 0 (k = n) the lower (upper) bound is exactly 0 (1); avoid rounding residue.
    lo = 0.0 if k == 0 else max(0.0, center - half)
    hi = 1.0 if k == n else min(1.0, center + half)
    return (lo, hi)


def t_interval(values: Sequence[float], confidence: float = 0.95) -> tuple[float, float]:
    """Mean and t-distribution confidence half-width of ``values``.

    ``half = t_{(1+c)/2, n-1} · s / sqrt(n)`` with ``s`` the sample standard deviation (ddof 1).

    Args:
        values: ``(n,)`` samples.
        confidence: two-sided coverage, e.g. 0.95.

    Returns:
        ``(mean, half_width)``; ``(nan, nan)`` for no values and ``(x, nan)`` for one.
    """
    _z(confidence)  # validates
    x = np.asarray(list(values), dtype=float)
    n = x.size
    if n == 0:
        return (math.nan, math.nan)
    mean = float(x.mean())
    if n == 1:
        return (mean, math.nan)
    s = float(x.std(ddof=1))
    t = float(stats.t.ppf(0.5 + confidence / 2.0, n - 1))
    return (mean, t * s / math.sqrt(n))


# --------------------------------------------------------------------------- self-checks
class DamagedTrial(ValueError):
    """A trial folder whose summary.json or record files do not check out."""

    def __init__(self, path: Path, problem: str) -> None:
        self.path, self.problem = Path(path), problem
        super().__init__(f"{path}: {problem}")


class DamagedTrials(ValueError):
    """:func:`collect` found damaged trials; ``damaged`` lists them."""

    def __init__(self, out: Path, damaged: Sequence[DamagedTrial]) -> None:
        self.out, self.damaged = Path(out), list(damaged)
        shown = "; ".join(str(d) for d in self.damaged[:5])
        more = f"; and {len(self.damaged) - 5} more" if len(self.damaged) > 5 else ""
        super().__init__(
            f"{len(self.damaged)} damaged trial(s) under {out}, not counted (a sweep on this "
            f"folder redoes the ones in its grid): {shown}{more}"
        )


def _manifest_problem(trial: Path, files: Any) -> str | None:
    if not isinstance(files, dict):
        return f"{SUMMARY_NAME}: '{FILES_KEY}' is not a file list"
    for rel, entry in files.items():
        p = trial / rel
        if Path(rel).is_absolute() or ".." in Path(rel).parts or not isinstance(entry, dict):
            return f"{SUMMARY_NAME}: bad file entry {rel!r}"
        if not p.is_file():
            return f"{rel} is missing"
        size = p.stat().st_size
        if size != entry.get("bytes"):
            return f"{rel} has {size} bytes, its summary says {entry.get('bytes')} (truncated?)"
        if _sha256(p) != entry.get("sha256"):
            return f"{rel} does not match its checksum (changed after the trial finished)"
    return None


#: the largest summary.json / config.json read (a run writes a few kB)
MAX_RECORD_BYTES = 16_000_000
#: the files that make a folder a run folder (the episode runner's); their summary must list
#: them, and it is checked against them
RUN_FILES = ("config.json", "steps.csv")


def _field_problem(row: dict[str, Any]) -> str | None:
    """What is wrong with a summary's identity and outcome fields, or ``None``."""
    for k in ("task", "method"):
        if not isinstance(row.get(k), str) or not row[k]:
            return f"{SUMMARY_NAME}: no {k} (got {row.get(k)!r})"
    seed = row.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        return f"{SUMMARY_NAME}: seed must be a non-negative integer, got {seed!r}"
    status = row.get("status", "ok")
    if status not in ("ok", "error"):
        return f"{SUMMARY_NAME}: status must be ok or error, got {status!r}"
    if status == "ok":
        if not isinstance(row.get("success"), bool):
            return f"{SUMMARY_NAME}: success must be true or false, got {row.get('success')!r}"
        steps = row.get("steps")
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
            return f"{SUMMARY_NAME}: steps must be a non-negative integer, got {steps!r}"
    return None


def _run_files_problem(trial: Path, row: dict[str, Any]) -> str | None:
    """A run folder's summary against its ``config.json`` (task, method, seed) and
    ``steps.csv`` (number of steps, success of the last step), or ``None`` if they agree."""
    conf_path = trial / "config.json"
    if conf_path.is_file():
        try:
            conf = json.loads(conf_path.read_bytes())
        except (ValueError, UnicodeDecodeError):
            return "config.json is not valid JSON"
        conf = conf.get("config") if isinstance(conf, dict) else None
        for k in ("task", "method", "seed") if isinstance(conf, dict) else ():
            if k in conf and conf[k] != row.get(k):
                return (
                    f"{SUMMARY_NAME} says {k} {row.get(k)!r} but config.json says {conf[k]!r} "
                    "(copied or edited?)"
                )
    if row.get("status", "ok") != "ok":
        return None
    steps_path = trial / "steps.csv"
    if not steps_path.is_file():
        if conf_path.is_file() and row.get("steps"):
            return f"steps.csv is missing ({SUMMARY_NAME} says {row['steps']} steps)"
        return None
    with steps_path.open(newline="") as f:
        records = list(csv.DictReader(f))
    if len(records) != row.get("steps"):
        return f"{SUMMARY_NAME} says {row.get('steps')} steps but steps.csv has {len(records)}"
    last = records[-1] if records else {}
    if last.get("success") not in (None, ""):
        done = last["success"] in ("1", "True", "true")
        if done != row.get("success"):
            return (
                f"{SUMMARY_NAME} says success {row.get('success')} but the last step of "
                f"steps.csv says {done}"
            )
    return None


def load_trial(trial_dir: str | Path) -> dict[str, Any] | None:
    """A trial's summary: ``None`` if it is not finished (no summary.json).

    Checks, in order: summary.json is a JSON object whose identity (task, method, seed) and
    outcome (status, success, steps) fields have their types; its seal (:data:`SEAL_KEY`, where
    present) matches its content; the files of its list (``files``; required in a run folder,
    one with :data:`RUN_FILES`) have their sizes and checksums; and a run folder's summary
    agrees with its ``config.json`` and ``steps.csv``.

    Raises:
        DamagedTrial: naming the trial folder and the first problem found.
    """
    trial = Path(trial_dir)
    p = trial / SUMMARY_NAME
    if not p.is_file():
        return None
    for name in (SUMMARY_NAME, "config.json"):  # read whole below: a bounded size first
        size = (trial / name).stat().st_size if (trial / name).is_file() else 0
        if size > MAX_RECORD_BYTES:
            raise DamagedTrial(trial, f"{name} has {size} bytes, more than the {MAX_RECORD_BYTES} "
                               "a run writes")
    try:
        row = json.loads(p.read_bytes())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DamagedTrial(trial, f"{SUMMARY_NAME} is not valid JSON (truncated?): {e}") from None
    if not isinstance(row, dict):
        raise DamagedTrial(trial, f"{SUMMARY_NAME} holds {type(row).__name__}, not a summary")
    if SEAL_KEY in row:
        try:
            sealed = summary_seal(row) == row[SEAL_KEY]
        except ValueError:  # a NaN or inf written in by hand
            sealed = False
        if not sealed:
            raise DamagedTrial(
                trial, f"{SUMMARY_NAME} was changed after the trial finished (its {SEAL_KEY} "
                "does not match its content)"
            )
    problem = _field_problem(row)
    if problem is None and FILES_KEY in row:
        problem = _manifest_problem(trial, row[FILES_KEY])
    elif problem is None and any((trial / f).is_file() for f in RUN_FILES):
        problem = f"{SUMMARY_NAME} lists no files ('{FILES_KEY}' removed?), so nothing checks it"
    if problem is None:
        problem = _run_files_problem(trial, row)
    if problem is not None:
        raise DamagedTrial(trial, problem)
    return row


# --------------------------------------------------------------------------- collecting
def _summary_paths(out: Path) -> list[Path]:
    """Every finished trial's summary.json under ``out``, skipping hidden (``.tmp-``) dirs and
    summaries nested inside another trial's folder."""
    found: list[Path] = []
    for p in sorted(out.rglob(SUMMARY_NAME)):
        rel = p.relative_to(out)
        if any(part.startswith(".") for part in rel.parts):
            continue
        found.append(p)
    trial_dirs = {p.parent for p in found}
    return [p for p in found if not any(a in trial_dirs for a in p.parent.parents)]


def _csv_cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, dict | list | tuple):
        return json.dumps(v, sort_keys=True)
    return v


def write_trials_csv(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Write trial summaries as a CSV (nested values JSON-encoded, tracebacks left out)."""
    path = Path(path)
    extra = sorted({k for r in rows for k in r} - set(TRIAL_COLUMNS) - _CSV_EXCLUDE)
    columns = list(TRIAL_COLUMNS) + extra
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({c: _csv_cell(r.get(c)) for c in columns})
    tmp.replace(path)
    return path


def scan(out: str | Path) -> tuple[list[dict[str, Any]], list[DamagedTrial]]:
    """The finished, intact trials under ``out`` (as :func:`collect` returns them, no CSV
    written) and the damaged ones (:func:`load_trial`)."""
    out = Path(out)
    rows: list[dict[str, Any]] = []
    damaged: list[DamagedTrial] = []
    for p in _summary_paths(out):
        try:
            row = load_trial(p.parent)
            if row is None:
                continue
            rel = p.parent.relative_to(out).as_posix()
            key = row.get("key")
            if isinstance(key, str) and rel != "." and not (rel == key or rel.endswith("/" + key)):
                raise DamagedTrial(p.parent, f"{SUMMARY_NAME} is trial {key!r} but lies in {rel!r} "
                                   "(copied or moved?)")
        except DamagedTrial as e:
            damaged.append(e)
            continue
        row["dir"] = str(p.parent.relative_to(out))
        variant = config_variant(p.parent, row)
        if variant is not None:
            row["variant"] = variant
        rows.append(row)
    rows.sort(
        key=lambda r: (
            *order_key(str(r.get("task", "")), str(r.get("method", ""))),
            int(r.get("seed", 0) or 0),
            r["dir"],
        )
    )
    return rows, damaged




def incomplete_runs(out: str | Path) -> list[Path]:
    """Run folders under ``out`` that started but have no summary.json (stopped, killed or
    failed: their ``status.json`` says which), outside hidden (``.tmp-``) folders."""
    out = Path(out)
    found = []
    for p in sorted(out.rglob(STATUS_NAME)):
        rel = p.relative_to(out)
        if any(part.startswith(".") for part in rel.parts) or (p.parent / SUMMARY_NAME).exists():
            continue
        found.append(p.parent)
    return found


def collect(out: str | Path, write_csv: bool = True, skip_damaged: bool = False) -> list[dict[str, Any]]:
    """Read every finished trial's ``summary.json`` under the results folder ``out``.

    A trial counts as finished iff its summary.json exists and checks out (:func:`load_trial`);
    in-progress or killed trials live in hidden ``.tmp-*`` folders and are ignored.

    Args:
        out: results folder of a sweep (or any folder above several).
        write_csv: also (re)write ``out/trials.csv`` from the rows.
        skip_damaged: leave damaged trials out instead of raising.

    Returns:
        One dict per trial, sorted by task and method (paper order) then seed, each with a
        ``dir`` entry: the trial folder relative to ``out``.

    Raises:
        DamagedTrials: some trial folders are damaged (unless ``skip_damaged``); nothing written.
    """
    out = Path(out)
    rows, damaged = scan(out)
    if damaged and not skip_damaged:
        raise DamagedTrials(out, damaged)
    if write_csv and out.is_dir():
        write_trials_csv(rows, out / TRIALS_CSV)
    return rows


# --------------------------------------------------------------------------- trials.csv in
def _parse_cell(column: str, text: str) -> Any:
    """A ``trials.csv`` cell back as the summary value it was written from."""
    if text == "":
        return None
    if column == "success":
        if text not in ("True", "False"):
            raise ValueError(f"success must be True or False, got {text!r}")
        return text == "True"
    if column in ("steps", "seed"):
        return int(text)
    if text[0] in "[{":
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return text
    try:
        return float(text)
    except ValueError:
        return text


def read_trials_csv(path: str | Path) -> list[dict[str, Any]]:
    """The trial rows of a ``trials.csv`` (as :func:`write_trials_csv` wrote them).

    Raises:
        ValueError: the file lacks the columns Table I needs, or a cell cannot be read.
    """
    path = Path(path)
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        need = {"key", "task", "method", "seed", "status", "success", "steps"}
        missing = need - set(reader.fieldnames or ())
        if missing:
            raise ValueError(f"{path}: not a trials.csv (no column {sorted(missing)})")
        rows = []
        for i, r in enumerate(reader, start=2):
            try:
                rows.append({k: _parse_cell(k, v) for k, v in r.items()})
            except ValueError as e:
                raise ValueError(f"{path}:{i}: {e}") from None
    return rows


def _overrides(row: dict[str, Any]) -> list[str]:
    ov = row.get("overrides") or []
    if isinstance(ov, str):
        ov = json.loads(ov) if ov.startswith("[") else [ov]
    return [str(o) for o in ov]


_DEFAULT_ESTIMATOR: dict[str, str | None] = {}


def _default_estimator(task: str) -> str | None:
    if task not in _DEFAULT_ESTIMATOR:
        try:
            from online_gpis.settings import task_defaults

            _DEFAULT_ESTIMATOR[task] = task_defaults(task, "gpis").estimator
        except Exception:  # a task this install does not know: no default to compare with
            _DEFAULT_ESTIMATOR[task] = None
    return _DEFAULT_ESTIMATOR[task]


def _neutral() -> frozenset[str]:
    """The run options that change how a run is recorded or where it runs, not what happens in
    it: the fields the run configuration marks :data:`~online_gpis.config.NEUTRAL`."""
    from online_gpis.experiments.run import RunConfig

    return neutral_keys(RunConfig)


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    """A nested mapping as dotted keys -> leaf values."""
    if not isinstance(d, dict):
        return {prefix[:-1]: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict) and v:
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


_DEFAULTS: dict[tuple[str, str], dict[str, Any] | None] = {}


def _default_flat(task: str, method: str) -> dict[str, Any] | None:
    if (task, method) not in _DEFAULTS:
        try:
            from online_gpis.config import to_dict
            from online_gpis.experiments.run import default_config

            _DEFAULTS[(task, method)] = _flat(to_dict(default_config(task, method)))
        except Exception:  # a task or method this install does not know
            _DEFAULTS[(task, method)] = None
    return _DEFAULTS[(task, method)]


def _value_text(key: str, v: Any) -> str:
    if key == "layout" and isinstance(v, str):
        return Path(v).name
    if isinstance(v, bool) or v is None:
        return json.dumps(v)
    if isinstance(v, str):
        return v
    return json.dumps(v) if isinstance(v, list | dict) else repr(v)


#: identity keys of a run's config: never part of a row's label
_IDENTITY_KEYS = frozenset({"task", "method", "seed", "estimator"})


def config_variant(trial: Path, row: dict[str, Any]) -> str | None:
    """The row label (:func:`row_variant`) of a run folder from its own ``config.json``: every
    parameter that differs from its task's and method's defaults (neutral ones left out), as
    the sweep's ``--set`` text where it gave one; ``None`` without a readable config or for a
    task this install does not know."""
    try:
        conf = json.loads((trial / "config.json").read_bytes()).get("config")
    except (OSError, ValueError, UnicodeDecodeError, AttributeError):
        return None
    if not isinstance(conf, dict):
        return None
    default = _default_flat(str(conf.get("task")), str(conf.get("method")))
    if default is None:
        return None
    typed = {o.split("=", 1)[0].strip(): o for o in _overrides(row)}
    parts = []
    neutral = _neutral()
    for key, v in sorted(_flat(conf).items()):
        if key in _IDENTITY_KEYS or is_neutral(key, neutral):
            continue
        if key in default:
            if v == default[key]:
                continue
        elif not key.startswith("env."):  # a field this version no longer has
            continue
        parts.append(typed.get(key, f"{key}={_value_text(key, v)}"))
    return ", ".join(_state_part(row) + parts)


def _state_part(row: dict[str, Any]) -> list[str]:
    est = row.get("estimator")
    return [f"state={est}"] if est and est != _default_estimator(str(row.get("task"))) else []


def row_variant(row: dict[str, Any]) -> str:
    """What sets a trial apart from its task's and method's defaults, as a row label ("" for
    none): a run folder's is computed from its own ``config.json`` (:func:`config_variant`,
    kept as the row's ``variant``); otherwise (rows of older trials.csv files) the state
    estimator where it is not the task's default (``state=true`` is a rope run on the
    simulator's state), then the sweep's other ``--set`` overrides, sorted (those that only
    change the recording or the hardware, the run configuration's
    :data:`~online_gpis.config.NEUTRAL` fields, left out)."""
    if "variant" in row:
        return str(row["variant"] or "")
    parts = []
    est = row.get("estimator")
    if est and est != _default_estimator(str(row.get("task"))):
        parts.append(f"state={est}")
    neutral = _neutral()
    for o in sorted(_overrides(row)):
        key = o.split("=", 1)[0].strip()
        if key != "estimator" and not is_neutral(key, neutral):
            parts.append(o)
    return ", ".join(parts)


def gather(sources: Sequence[str | Path]) -> list[dict[str, Any]]:
    """Trial rows from results folders (:func:`collect`, damaged trials raise) and
    ``trials.csv`` files together, sorted like :func:`scan`'s.

    Raises:
        FileNotFoundError: a source does not exist.
        ValueError: the same trial (task, method, variant, seed) comes from two sources.
    """
    rows: list[dict[str, Any]] = []
    seen: dict[tuple[str, str, str, int], Path] = {}
    for src in sources:
        src = Path(src)
        if src.is_dir():
            got = collect(src, write_csv=False)
        elif src.is_file():
            got = read_trials_csv(src)
        else:
            raise FileNotFoundError(f"{src}: no such results folder or trials.csv")
        for r in got:
            k = (str(r["task"]), str(r["method"]), row_variant(r), int(r.get("seed") or 0))
            where = src / r["dir"] if src.is_dir() and r.get("dir") else src
            if k in seen:
                raise ValueError(
                    f"trial {k[0]}/{k[1]}/seed-{k[3]:03d}" + (f" [{k[2]}]" if k[2] else "")
                    + f" is in both {seen[k]} and {where}"
                )
            seen[k] = where
        rows += got
    rows.sort(
        key=lambda r: (
            *order_key(str(r.get("task", "")), str(r.get("method", ""))),
            row_variant(r),
            int(r.get("seed", 0) or 0),
        )
    )
    return rows


# --------------------------------------------------------------------------- aggregating
def _is_error(row: dict[str, Any]) -> bool:
    return row.get("status", "ok") != "ok"


def make_table(
    rows: Iterable[dict[str, Any]],
    confidence: float = 0.95,
    include_paper_only: bool = False,
) -> list[dict[str, Any]]:
    """Aggregate trial summaries per ``(task, method)`` beside the paper's Table I.

    Args:
        rows: trial summaries (:func:`collect`), each with ``task``, ``method``, ``status`` and,
            when ``status == "ok"``, ``success`` (bool) and ``steps`` (int).
        confidence: coverage of the success (Wilson) and steps (t) intervals.
        include_paper_only: also emit paper entries we have no trial for (``n == 0``).

    Returns:
        One dict per (task, method, variant) (:func:`row_variant`), keys :data:`TABLE_COLUMNS`:
        ``n`` trials, ``n_errors``
        (excluded from the statistics), ``n_valid = n - n_errors``, ``n_success``,
        ``success_rate`` with Wilson ``success_lo``/``success_hi``, ``steps_mean`` and
        ``steps_ci`` (half-width) over the ``steps_n`` successful trials, and the paper's
        ``paper_success`` (Wilson bounds for its 30 trials), ``paper_steps_mean``,
        ``paper_steps_ci``; missing values are ``None``.
    """
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((str(r["task"]), str(r["method"]), row_variant(r)), []).append(r)
    if include_paper_only:
        from online_gpis.experiments.paper import TABLE1

        for p in TABLE1:
            groups.setdefault((p.task, p.method, ""), [])

    def nan_to_none(x: float) -> float | None:
        return None if x is None or math.isnan(x) else x

    table: list[dict[str, Any]] = []
    for task, method, variant in sorted(groups, key=lambda g: (*order_key(g[0], g[1]), g[2])):
        trials = groups[(task, method, variant)]
        valid = [r for r in trials if not _is_error(r)]
        successes = [r for r in valid if bool(r.get("success"))]
        lo, hi = wilson_interval(len(successes), len(valid), confidence)
        steps = [float(r["steps"]) for r in successes if r.get("steps") is not None]
        mean, half = t_interval(steps, confidence)
        paper = paper_result(task, method)
        if paper is not None:
            plo, phi = wilson_interval(paper.n_success, PAPER_TRIALS, confidence)
        table.append(
            {
                "task": task,
                "method": method,
                "variant": variant,
                "n": len(trials),
                "n_errors": len(trials) - len(valid),
                "n_valid": len(valid),
                "n_success": len(successes),
                "success_rate": len(successes) / len(valid) if valid else None,
                "success_lo": nan_to_none(lo),
                "success_hi": nan_to_none(hi),
                "steps_mean": nan_to_none(mean),
                "steps_ci": nan_to_none(half),
                "steps_n": len(steps),
                "paper_success": paper.success if paper else None,
                "paper_success_lo": plo if paper else None,
                "paper_success_hi": phi if paper else None,
                "paper_steps_mean": paper.steps_mean if paper else None,
                "paper_steps_ci": paper.steps_ci if paper else None,
            }
        )
    return table


# --------------------------------------------------------------------------- formatting
def _fmt_steps(mean: float | None, ci: float | None) -> str:
    if mean is None:
        return "-"
    if ci is None:
        return f"{mean:.1f}"
    return f"{mean:.1f} ± {ci:.1f}"


def format_markdown(table: Sequence[dict[str, Any]], confidence: float = 0.95) -> str:
    """Markdown rendering of :func:`make_table` output, ours beside the paper's values."""
    pct = f"{confidence * 100:g}%"
    lines = [
        "# Table I: success rate and control steps (given success)",
        "",
        f"| Task | Method | Trials | Errors | Success [{pct} Wilson] | Paper success "
        f"| Steps given success (mean ± {pct} CI) | Paper steps |",
        "|---|---|---:|---:|---|---:|---|---|",
    ]
    for r in table:
        if r["success_rate"] is None:
            ours = "-"
        else:
            ours = f"{r['success_rate']:.2f} [{r['success_lo']:.2f}, {r['success_hi']:.2f}]"
            ours += f" ({r['n_success']}/{r['n_valid']})"
        paper_s = "-" if r["paper_success"] is None else f"{r['paper_success']:.2f}"
        paper_steps = (
            "-"
            if r["paper_success"] is None
            else _fmt_steps(r["paper_steps_mean"], r["paper_steps_ci"])
        )
        steps = _fmt_steps(r["steps_mean"], r["steps_ci"])
        method = r["method"] + (f" [{r['variant']}]" if r.get("variant") else "")
        if r["steps_n"] == 1:
            steps += " (1 trial, no CI)"
        lines.append(
            f"| {r['task']} | {method} | {r['n']} | {r['n_errors']} | {ours} | {paper_s} "
            f"| {steps} | {paper_steps} |"
        )
    n_err = sum(r["n_errors"] for r in table)
    lines += [
        "",
        f"Success: fraction of the trials without error that reached the goal, with a {pct} "
        f"Wilson score interval. Steps: mean over successful trials with a {pct} t-distribution "
        "half-width. "
        "Paper values are from Table I of the paper (30 trials each). A method in brackets "
        "is run with what the brackets say instead of its task's defaults (`state=true`: on "
        "the simulator's state instead of the tracked one).",
        "",
        f"Trials with status error ({n_err} in total) are counted in the Errors column and "
        "excluded from the success rate and step statistics.",
        "",
    ]
    return "\n".join(lines)


#: what each output file of a table starts with when this project wrote it
OWN_OUTPUTS: dict[str, str] = {
    "table1.md": "# Table I: ",
    "table1.csv": ",".join(TABLE_COLUMNS[:3]),
    TRIALS_CSV: ",".join(TRIAL_COLUMNS[:3]),
}


def check_outputs_are_ours(out: str | Path) -> None:
    """Refuse (ConfigError) to overwrite a ``table1.md``, ``table1.csv`` or ``trials.csv`` in
    ``out`` that this project did not write (it does not start as ours do)."""
    from online_gpis.config import ConfigError

    for name, head in OWN_OUTPUTS.items():
        p = Path(out) / name
        if not p.exists():
            continue
        try:
            with p.open("rb") as f:
                ok = p.is_file() and f.read(len(head)).decode("utf-8", "replace") == head
        except OSError:
            ok = False
        if not ok:
            raise ConfigError(
                f"{p} was not written by online-gpis (it does not start with {head!r}); "
                "move it away or choose another --out, it would be overwritten"
            )


def write_table_csv(table: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Write :func:`make_table` output as CSV (``None`` becomes an empty cell)."""
    path = Path(path)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(TABLE_COLUMNS))
        w.writeheader()
        for r in table:
            w.writerow({c: _csv_cell(r.get(c)) for c in TABLE_COLUMNS})
    return path


def write_table(
    out_dir: str | Path,
    rows: Sequence[dict[str, Any]] | None = None,
    confidence: float = 0.95,
) -> str:
    """Write ``table1.md`` and ``table1.csv`` into ``out_dir``; return the markdown.

    Args:
        out_dir: results folder; its trials are collected when ``rows`` is not given.
        rows: trial summaries to aggregate instead of collecting ``out_dir``.
        confidence: interval coverage.
    """
    out_dir = Path(out_dir)
    if rows is None:
        rows = collect(out_dir)
    table = make_table(rows, confidence)
    md = format_markdown(table, confidence)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "table1.md").write_text(md)
    write_table_csv(table, out_dir / "table1.csv")
    return md
