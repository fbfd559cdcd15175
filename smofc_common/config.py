"""Typed, validated configuration from YAML.

Each configuration is a tree of dataclasses. A field's ``metadata`` may give
``min``/``max`` (inclusive), ``gt``/``lt`` (exclusive), ``choices`` and ``unit``.
:func:`load` reads a YAML file into such a tree once at start; anything wrong raises
:class:`ConfigError`, whose message is one line naming the key, the value and what is
allowed, so the CLI can print it and exit 2. Nothing downstream ever sees a raw dict,
except fields typed ``dict`` (the ``can:`` section, passed as keywords to ``can.Bus``).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml


class ConfigError(ValueError):
    """A configuration problem, described in one line."""

    def prefixed(self, prefix: str) -> ConfigError:
        """The same problem one section up: its key under ``prefix``."""
        return ConfigError(f"{prefix}{self}")


class RenamedKey(ConfigError):
    """An old key: refused naming its new one (``new``: a name in the same section, or a
    dotted key in a sibling section: ``realtime.priority`` for ``drive.realtime_priority``)."""

    def __init__(self, key: str, new: str):
        self.key, self.new = key, new
        head = key.rpartition(".")[0]
        base = head.rpartition(".")[0] if "." in new else head
        full = f"{base}.{new}" if base else new
        super().__init__(f"{key}: renamed (allowed: {full}, the same value)")

    def prefixed(self, prefix: str) -> ConfigError:
        return RenamedKey(prefix + self.key, self.new)


#: the one vocabulary of bounds, of config keys (``param``) and fault parameters alike:
#: ``min`` <= v, ``gt`` < v, v < ``lt``, v <= ``max``
BOUNDS = ("min", "max", "gt", "lt")


def out_of_bounds(value: Any, bounds: Mapping[str, Any]) -> bool:
    """``value`` breaks one of ``bounds`` (keys of BOUNDS; ``choices`` too)."""
    return bool(
        ("choices" in bounds and value not in bounds["choices"])
        or ("min" in bounds and value < bounds["min"])
        or ("max" in bounds and value > bounds["max"])
        or ("gt" in bounds and not value > bounds["gt"])
        or ("lt" in bounds and not value < bounds["lt"])
    )


def describe_bounds(bounds: Mapping[str, Any], type_name: str, unit: str | None = None) -> str:
    """What ``bounds`` allow, as the one-line errors and the references say it."""
    parts = []
    if "choices" in bounds:
        parts.append("one of " + ", ".join(map(str, bounds["choices"])))
    if "gt" in bounds:
        parts.append(f"> {bounds['gt']}")
    if "min" in bounds:
        parts.append(f">= {bounds['min']}")
    if "lt" in bounds:
        parts.append(f"< {bounds['lt']}")
    if "max" in bounds:
        parts.append(f"<= {bounds['max']}")
    desc = " and ".join(parts) if parts else type_name
    if parts and "choices" not in bounds:
        desc = f"{type_name} {desc}"
    return f"{desc} ({unit})" if unit else desc


def _fmt_allowed(meta: dict[str, Any], typ: Any) -> str:
    return describe_bounds(meta, _type_name(typ), meta.get("unit"))


def _type_name(typ: Any) -> str:
    origin = typing.get_origin(typ)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(typ) if a is not type(None)) + " or null"
    if origin is list:
        return f"a list of {_type_name(typing.get_args(typ)[0])}"
    if origin is dict or typ is dict:
        return "a mapping"
    if dataclasses.is_dataclass(typ):
        return "a mapping"
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(typ, str(typ))


def _coerce(value: Any, typ: Any, key: str, meta: dict[str, Any]) -> Any:
    origin = typing.get_origin(typ)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        if value is None and type(None) in typing.get_args(typ):
            return None
        for a in args:
            try:
                return _coerce(value, a, key, meta)
            except ConfigError:
                continue
        raise ConfigError(f"{key}: {value!r} is not allowed (allowed: {_fmt_allowed(meta, typ)})")
    if isinstance(typ, type) and dataclasses.is_dataclass(typ):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: {value!r} is not allowed (allowed: a mapping of {_keys(typ)})")
        return from_dict(typ, value, key)
    if origin is list:
        (elem,) = typing.get_args(typ)
        if not isinstance(value, list):
            raise ConfigError(f"{key}: {value!r} is not allowed (allowed: {_type_name(typ)})")
        return [_coerce(v, elem, f"{key}[{n}]", meta) for n, v in enumerate(value)]
    if origin is dict or typ is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: {value!r} is not allowed (allowed: a mapping)")
        return dict(value)
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: {value!r} is not allowed (allowed: true or false)")
        return value
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: {value!r} is not allowed (allowed: {_fmt_allowed(meta, typ)})")
    elif typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: {value!r} is not allowed (allowed: {_fmt_allowed(meta, typ)})")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key}: {value!r} is not allowed (allowed: a finite {_fmt_allowed(meta, typ)})")
    elif typ is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: {value!r} is not allowed (allowed: {_fmt_allowed(meta, typ)})")
    _check_range(value, typ, key, meta)
    return value


def _check_range(value: Any, typ: Any, key: str, meta: dict[str, Any]) -> None:
    if out_of_bounds(value, meta):
        raise ConfigError(f"{key}: {value!r} is out of range (allowed: {_fmt_allowed(meta, typ)})")


def _keys(cls: type) -> str:
    return ", ".join(f.name for f in dataclasses.fields(cls))


def renamed(cls: type) -> dict[str, str]:
    """A config class's old keys and their new names (its ``RENAMED``): a new name without a
    dot is a key of the same section, one with dots a key of a sibling section."""
    r: dict[str, str] = getattr(cls, "RENAMED", {})
    return r


def _refuse_renamed(cls: type, name: str, key: str) -> None:
    """An old key is refused with one line naming its new name."""
    new = renamed(cls).get(name)
    if new is not None:
        raise RenamedKey(key, new)


@functools.cache
def _hints(cls: Any) -> dict[str, Any]:
    """A config dataclass's field types (resolving them evaluates every annotation: a study
    builds thousands of configurations of a handful of classes)."""
    return typing.get_type_hints(cls)


def from_dict(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    """Build dataclass ``cls`` from ``data``, validating every key and value."""
    prepare = getattr(cls, "prepare", None)
    if prepare is not None:  # e.g. a preset filling the keys data leaves out
        data = prepare(data, prefix)
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for k in data:
        if k not in fields:
            key = f"{prefix}.{k}" if prefix else str(k)
            _refuse_renamed(cls, str(k), key)
            near = difflib.get_close_matches(str(k), fields.keys(), n=1)
            hint = f"; did you mean '{near[0]}'?" if near else ""
            raise ConfigError(f"{key}: unknown key (allowed: {', '.join(fields)}){hint}")
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            kwargs[name] = _coerce(data[name], hints[name], key, dict(f.metadata))
    try:
        obj = cls(**kwargs)
    except TypeError as exc:  # a required field is missing
        raise ConfigError(f"{prefix or 'config'}: {exc}") from None
    check = getattr(obj, "validate", None)
    if check is not None:
        check(prefix)
    return obj


def to_dict(obj: Any) -> Any:
    """The plain-data form of a config tree (for logs and summaries)."""
    return dataclasses.asdict(obj)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping, turning every failure into a one-line :class:`ConfigError`."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{p}: config file not found") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read config file ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{p}: invalid YAML{where}: {problem}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: the top level must be a mapping, not {type(data).__name__}")
    return data


def load(cls: type, path: str | Path | None) -> Any:
    """Load ``cls`` from the YAML file at ``path``; ``None`` gives the built-in defaults."""
    if path is None:
        return from_dict(cls, {})
    try:
        return from_dict(cls, load_yaml(path))
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None


def override(obj: Any, dotted: str, raw: str) -> Any:
    """Return a copy of config ``obj`` with ``dotted`` key set from the YAML scalar ``raw``."""
    head, _, rest = dotted.partition(".")
    fields = {f.name: f for f in dataclasses.fields(obj)}
    if head not in fields:
        _refuse_renamed(type(obj), head, head)
        near = difflib.get_close_matches(head, fields.keys(), n=1)
        hint = f"; did you mean '{near[0]}'?" if near else ""
        raise ConfigError(f"{dotted}: unknown key (allowed: {', '.join(fields)}){hint}")
    hints = _hints(obj.__class__)
    cur = getattr(obj, head)
    if rest:
        if not dataclasses.is_dataclass(cur):
            if isinstance(cur, dict):
                new = dict(cur)
                new[rest] = yaml.safe_load(raw)
                return dataclasses.replace(obj, **{head: new})
            raise ConfigError(f"{dotted}: '{head}' has no sub-keys")
        try:
            return dataclasses.replace(obj, **{head: override(cur, rest, raw)})
        except ConfigError as exc:
            raise exc.prefixed(f"{head}.") from None
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError:
        value = raw
    new = dataclasses.replace(obj, **{head: _coerce(value, hints[head], head, dict(fields[head].metadata))})
    check = getattr(new, "validate", None)
    if check is not None:
        check("")
    return new


def param(default: Any, unit: str | None = None, doc: str = "", **limits: Any) -> Any:
    """A config field with its unit and limits (``min``, ``max``, ``gt``, ``lt``, ``choices``)."""
    meta = dict(limits)
    if unit:
        meta["unit"] = unit
    if doc:
        meta["doc"] = doc
    if isinstance(default, (list, dict)) or dataclasses.is_dataclass(default):
        proto = default
        return dataclasses.field(default_factory=lambda: _copy(proto), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _copy(value: Any) -> Any:
    import copy

    return copy.deepcopy(value)


#: the ``can:`` section both programs and every tool default to: the host-local bus
DEFAULT_CAN: dict[str, Any] = {"interface": "localbus", "channel": "imdu"}


def check_can_section(can: dict[str, Any], key: str = "can") -> None:
    """The one reader of a ``can:`` section (its keyword arguments go to ``can.Bus``)."""
    iface = can.get("interface")
    if not isinstance(iface, str) or not iface:
        raise ConfigError(f"{key}.interface: {iface!r} is not allowed (allowed: a python-can interface name, e.g. "
                          "localbus or socketcan)")


def deep_merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``extra`` merged in, nested dicts key by key (neither is changed)."""
    import copy

    out = copy.deepcopy(base)
    for k, v in extra.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out
