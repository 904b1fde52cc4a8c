"""Trial folders to rows: each folder's self-check (:func:`load_trial`), the rows of a results
folder (:func:`collect`, which also writes its ``trials.csv``), committed ``trials.csv`` files
(:func:`read_trials_csv`), and both together (:func:`gather`).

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
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from online_gpis.experiments.paper import order_key
from online_gpis.experiments.records import (
    FILES_KEY,
    SEAL_KEY,
    STATUS_NAME,
    SUMMARY_NAME,
    _sha256,
    summary_seal,
)
from online_gpis.experiments.variants import config_variant, row_variant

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
