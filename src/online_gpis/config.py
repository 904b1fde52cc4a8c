"""Typed, frozen configuration dataclasses: load from dicts/YAML, dump, dotted overrides.

Every component owns a frozen ``@dataclass`` (``GPISConfig``, ``MPPIConfig``, ...) whose field
defaults are the paper's Table II values. This module gives them a common, validated life cycle:

>>> cfg = from_dict(GPISConfig, {"nu": 0.5})            # unknown keys raise ConfigError
>>> cfg = apply_overrides(cfg, ["d_max=1000"])          # dotted paths reach nested configs
>>> to_dict(cfg)                                         # plain JSON-able values

A config validates itself in ``__post_init__`` (raise :class:`ConfigError` with the field name).
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value or key is invalid; the message names the field."""


#: the largest magnitude a float parameter may have: every parameter is a physical size, a
#: weight or a bound, and larger values only overflow later (NaN actions, a crashed refit)
MAX_FLOAT = 1e12
#: the largest YAML/JSON input file read (layouts, config files): the shipped ones are < 4 kB
MAX_INPUT_BYTES = 1_000_000


class _NoAliasLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses aliases (``*name``): with them a few hundred bytes
    expand to gigabytes (an "alias bomb"); no input of this project needs them."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise ConfigError(
                f"YAML aliases (*{event.anchor}) are not accepted (line {event.start_mark.line + 1})"
            )
        return super().compose_node(parent, index)


def safe_yaml(text: str, source: str = "YAML input") -> Any:
    """Parse YAML ``text`` like ``yaml.safe_load`` but without aliases and at most
    :data:`MAX_INPUT_BYTES` long; raise :class:`ConfigError` naming ``source``."""
    if len(text) > MAX_INPUT_BYTES:
        raise ConfigError(f"{source}: {len(text)} characters, more than the {MAX_INPUT_BYTES} accepted")
    loader = _NoAliasLoader(text)
    try:
        return loader.get_single_data()
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{source}: cannot parse: {' '.join(str(e).split())}") from None
    finally:
        loader.dispose()


def read_input(path: str | Path, what: str = "input file") -> str:
    """The text of a YAML/JSON input file, refused (ConfigError naming it) above
    :data:`MAX_INPUT_BYTES` or when it is not UTF-8 text."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = f.read(MAX_INPUT_BYTES + 1)
    except OSError as e:
        raise ConfigError(f"{what} {path}: cannot read: {e.strerror or e}") from None
    if len(data) > MAX_INPUT_BYTES:
        raise ConfigError(f"{what} {path} is larger than the {MAX_INPUT_BYTES} bytes accepted")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{what} {path} is not UTF-8 text: {e}") from None


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _coerce(name: str, tp: Any, value: Any) -> Any:
    """Convert ``value`` to the annotated type ``tp`` (dataclass, tuple, Literal, Optional...)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{name}: expected a mapping for {tp.__name__}, got {value!r}")
        return from_dict(tp, value, _prefix=name + ".")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{name}: {value!r} is not one of {list(args)}")
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(name, a, value)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(f"{name}: {value!r} does not match {tp}: {'; '.join(errors)}")
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{name}: expected a sequence, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{name}[{i}]", args[0], v) for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{name}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(f"{name}[{i}]", a, v) for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{name}: expected a mapping, got {value!r}")
        return dict(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{name}: expected a number, got {value!r}")
        if not math.isfinite(value) or abs(value) > MAX_FLOAT:
            raise ConfigError(
                f"{name}: expected a finite number of magnitude at most {MAX_FLOAT:g}, got {value!r}"
            )
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not (
            isinstance(value, int) or (isinstance(value, float) and value.is_integer())
        ):
            raise ConfigError(f"{name}: expected an integer, got {value!r}")
        return int(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name}: expected true/false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls: type[T], data: dict[str, Any], _prefix: str = "") -> T:
    """Build ``cls`` from a plain mapping; unknown keys and bad types raise :class:`ConfigError`."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls} is not a dataclass")
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{_prefix or cls.__name__}: expected a mapping, got {data!r}")
    hints = _field_types(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(
            f"unknown parameter(s) {[_prefix + u for u in unknown]} for {cls.__name__}; "
            f"known: {sorted(names)}"
        )
    kwargs = {k: _coerce(_prefix + k, hints[k], v) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError as e:
        raise ConfigError(f"{_prefix}{e}") from None


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain nested dict (tuples become lists) suitable for JSON/YAML."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple | list):
            return [conv(x) for x in v]
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        return v

    return conv(cfg)


def _parse_scalar(text: str) -> Any:
    """YAML scalar/list, with numbers like ``1e-6`` (a string in YAML 1.1) read as floats."""

    def num(v: Any) -> Any:
        if isinstance(v, list):
            return [num(x) for x in v]
        if isinstance(v, str):
            try:
                return float(v)
            except ValueError:
                return v
        return v

    return num(safe_yaml(text, f"value {text.strip()[:40]!r}"))


def _is_str_field(cfg: Any, path: str) -> bool:
    """Whether the dotted ``path`` of ``cfg`` names a field annotated ``str`` (or ``str | None``)."""
    obj: Any = cfg
    keys = path.split(".")
    for k in keys[:-1]:
        if not dataclasses.is_dataclass(obj) or not hasattr(obj, k):
            return False
        obj = getattr(obj, k)
    if not dataclasses.is_dataclass(obj):
        return False
    tp = _field_types(type(obj)).get(keys[-1])
    if tp is str:
        return True
    return typing.get_origin(tp) in (typing.Union, types.UnionType) and set(typing.get_args(tp)) == {
        str, type(None)
    }


def _is_open_dict(cfg: Any, keys: list[str]) -> bool:
    """Whether ``keys`` (a dotted path's parts) name a plain ``dict`` field of ``cfg`` (such as
    ``RunConfig.env``, whose keys its owner validates), not a nested config."""
    obj: Any = cfg
    for k in keys:
        if not dataclasses.is_dataclass(obj) or not hasattr(obj, k):
            return False
        obj = getattr(obj, k)
    return isinstance(obj, dict)


def apply_overrides(cfg: T, overrides: list[str] | dict[str, Any]) -> T:
    """Return a copy of ``cfg`` with dotted overrides applied (``"mppi.horizon=25"``).

    Values are parsed as YAML scalars/lists. Unknown paths raise :class:`ConfigError`; a plain
    ``dict`` field (``env``) takes new keys, which its owner validates.
    """
    if isinstance(overrides, dict):
        items = list(overrides.items())
    else:
        items = []
        for o in overrides:
            if "=" not in o:
                raise ConfigError(f"override {o!r} is not of the form key.path=value")
            k, v = o.split("=", 1)
            k = k.strip()
            # a string field takes the text as written (YAML would read "true" or "1e-3" otherwise)
            items.append((k, v.strip() if _is_str_field(cfg, k) else _parse_scalar(v)))
    data = to_dict(cfg)
    for path, value in items:
        keys = path.split(".")
        node = data
        for i, k in enumerate(keys[:-1]):
            if not isinstance(node, dict) or k not in node or not isinstance(node[k], dict):
                raise ConfigError(f"unknown parameter {'.'.join(keys[: i + 1])!r} in {path!r}")
            node = node[k]
        if keys[-1] not in node and not _is_open_dict(cfg, keys[:-1]):
            raise ConfigError(f"unknown parameter {path!r}; known here: {sorted(node)}")
        node[keys[-1]] = value
    return from_dict(type(cfg), data)


def load_yaml(cls: type[T], path: str | Path) -> T:
    """Load ``cls`` from a YAML (or JSON) file."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"config file {path} does not exist")
    text = read_input(path, "config file")
    try:
        data = (
            safe_yaml(text, f"config file {path}") if path.suffix in (".yaml", ".yml")
            else json.loads(text)
        )
    except (yaml.YAMLError, json.JSONDecodeError) as e:
        raise ConfigError(f"config file {path}: cannot parse: {e}") from None
    return from_dict(cls, data or {})


def dump_yaml(cfg: Any, path: str | Path) -> None:
    with Path(path).open("w") as f:
        yaml.safe_dump(to_dict(cfg), f, sort_keys=False)


#: field metadata of a setting that does not change what happens in a run, only how it is recorded
#: or where it runs (threads, device, figures, recordings, added measurements):
#: ``threads: int = field(default=1, metadata=NEUTRAL)``. Tables leave such settings out of a
#: row's label (``online-gpis table``: trials that differ only in them are one row).
NEUTRAL: types.MappingProxyType[str, bool] = types.MappingProxyType({"changes_result": False})


def neutral_keys(cls: type) -> frozenset[str]:
    """The dotted keys of ``cls``'s fields marked :data:`NEUTRAL`, nested config dataclasses
    included (a marked nested section is one key: every key below it is neutral too)."""
    out: set[str] = set()
    for f in dataclasses.fields(cls):
        if f.metadata.get("changes_result", True) is False:
            out.add(f.name)
            continue
        tp = _field_types(cls)[f.name]
        if dataclasses.is_dataclass(tp):
            out.update(f"{f.name}.{k}" for k in neutral_keys(tp))
    return frozenset(out)


def is_neutral(key: str, keys: frozenset[str]) -> bool:
    """Whether dotted ``key`` is one of ``keys`` (:func:`neutral_keys`) or lies below one."""
    return any(key == k or key.startswith(k + ".") for k in keys)


def check(cond: bool, message: str) -> None:
    """Raise :class:`ConfigError` with ``message`` unless ``cond``; for ``__post_init__``."""
    if not cond:
        raise ConfigError(message)
