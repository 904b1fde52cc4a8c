"""The run-folder format: what a trial's folder holds and how its records are written.

A run folder (``experiments/run.py`` writes it, ``experiments/collect.py`` reads and checks it)::

    config.json    the resolved configuration, provenance (``provenance.py``), start time
    steps.csv      one row per control step
    summary.json   the outcome; written last, with the size and SHA-256 of every other record
                   file (:func:`file_manifest`) and its own checksum (:func:`summary_seal`)
    status.json    while the episode runs, or after it stopped without finishing

Writes are durable (temp file, fsync, rename: :func:`write_json`). This module knows nothing of
sweeps, tables or episodes, so the runner, the sweep and the table all import it and not each
other.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import uuid
from pathlib import Path
from typing import Any

from online_gpis.config import ConfigError

SUMMARY_NAME = "summary.json"
#: a run folder's marker while it runs, and after it stopped without finishing
STATUS_NAME = "status.json"
#: summary key of the summary's own checksum (:func:`summary_seal`)
SEAL_KEY = "summary_sha256"

#: summary key of a trial's file list: relative path -> {"bytes": int, "sha256": hex}
FILES_KEY = "files"
#: derived files (figures, media) that are left out of the list: they can be redrawn
DERIVED_SUFFIXES: frozenset[str] = frozenset({".png", ".pdf", ".svg", ".jpg", ".mp4", ".gif"})


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_manifest(folder: str | Path) -> dict[str, dict[str, Any]]:
    """Size and SHA-256 of every record file under ``folder`` (not summary.json, not hidden files,
    not figures or media), keyed by path relative to ``folder`` with '/' separators."""
    folder = Path(folder)
    out: dict[str, dict[str, Any]] = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder)
        if (
            not p.is_file()
            or rel.as_posix() == SUMMARY_NAME
            or any(part.startswith(".") for part in rel.parts)
            or p.suffix.lower() in DERIVED_SUFFIXES
        ):
            continue
        out[rel.as_posix()] = {"bytes": p.stat().st_size, "sha256": _sha256(p)}
    return out


def summary_seal(summary: dict[str, Any]) -> str:
    """SHA-256 of a summary's plain JSON values without :data:`SEAL_KEY` (keys sorted, compact):
    written into summary.json so that an edit of it shows (:func:`load_trial`)."""
    body = {k: v for k, v in summary.items() if k != SEAL_KEY}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def _jsonable(v: Any) -> Any:
    """Plain JSON values: numpy/torch scalars and arrays, paths, dataclasses, NaN -> None."""
    if isinstance(v, bool | int | str) or v is None:
        return v
    if isinstance(v, float):
        return None if math.isnan(v) or math.isinf(v) else v
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple | set | frozenset):
        return [_jsonable(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return _jsonable(dataclasses.asdict(v))
    if hasattr(v, "tolist"):  # numpy / torch arrays and scalars
        return _jsonable(v.tolist())
    if hasattr(v, "item"):
        return _jsonable(v.item())
    return str(v)


def write_summary(path: Path, summary: dict[str, Any]) -> dict[str, Any]:
    """Write a trial's ``summary.json`` (:func:`write_json`) sealed with the checksum of its
    content (:func:`summary_seal`); return what was written."""
    plain = _jsonable({k: v for k, v in summary.items() if k != SEAL_KEY})
    plain[SEAL_KEY] = summary_seal(plain)
    write_json(path, plain)
    return plain


def void_reason(folder: str | Path) -> str | None:
    """Why a run folder's episode ended in an error (its ``status.json`` says ``"error"``, e.g.
    an unstable simulation: a *void* trial, with no ``steps.csv``); ``None`` for any other folder
    (finished, running, or stopped by a signal: ``"incomplete"``)."""
    try:
        status = json.loads((Path(folder) / STATUS_NAME).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(status, dict) or status.get("status") != "error":
        return None
    return str(status.get("reason") or "error (no reason recorded)")


def write_json(path: Path, data: Any) -> None:
    """Write JSON durably: temp file, fsync, rename."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    with tmp.open("w") as f:
        json.dump(_jsonable(data), f, indent=2, sort_keys=True)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def make_dir(path: Path, what: str) -> None:
    """``mkdir -p path``; an OSError becomes a ConfigError naming ``what`` and the path."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        where = f" ({e.filename})" if e.filename and str(e.filename) != str(path) else ""
        raise ConfigError(f"cannot create {what} {path}: {e.strerror or e}{where}") from None


