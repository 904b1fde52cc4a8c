"""A trial row's label: what sets it apart from its task's and method's defaults (``state=true``,
``gpis.visibility=frame``, ...), read from its own ``config.json`` or, for older rows, from its
sweep's overrides. Settings the run configuration marks neutral (threads, figures, recordings)
never label a row."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from online_gpis.config import is_neutral, neutral_keys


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
