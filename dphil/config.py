"""Typed loading of frozen parameter dataclasses from TOML tables, with errors that name the key.

Every parameter of a run lives in a frozen dataclass; scenario files are TOML.  This module turns a
TOML table into such a dataclass, checking each value's type against the field annotation, and
rejects unknown keys, so that a typo in a scenario file is an error naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from typing import Any, TypeVar

from dphil.errors import ConfigError

__all__ = [
    "ConfigError",
    "FieldError",
    "apply_override",
    "from_mapping",
    "parse_override",
    "require",
    "show",
    "to_dict",
]

T = TypeVar("T")


class FieldError(ValueError):
    """A field of a parameter dataclass holds a value that is not allowed.

    Raised by the dataclasses' ``__post_init__`` checks (see :func:`require`); ``key`` is the
    field's name (or a dotted key below the dataclass), ``allowed`` says what is allowed.
    :func:`from_mapping` turns it into a :class:`ConfigError` naming the file and the dotted key
    from the root, so the message reads ``FILE: run.dt_s = 100.0: must be ...``.
    """

    def __init__(self, key: str, value: Any, allowed: str) -> None:
        super().__init__(f"{key} = {show(value)}: {allowed}")
        self.key = key
        self.value = value
        self.allowed = allowed


def show(value: Any) -> str:
    """A value as the user would write it in TOML (tuples as arrays, floats by repr)."""
    if isinstance(value, tuple | list):
        return "[" + ", ".join(show(v) for v in value) + "]"
    return repr(value)


def require(obj: Any, names: str | Iterable[str], ok: Callable[[Any], bool],
            allowed: str) -> None:
    """Raise :class:`FieldError` unless ``ok(v)`` holds for field ``name`` of ``obj`` (for every
    element of a tuple field).  A float that is not finite never passes, so NaN and inf are
    refused also when the dataclass is built in Python rather than from a file."""
    for name in [names] if isinstance(names, str) else names:
        value = getattr(obj, name)
        items = value if isinstance(value, tuple) else (value,)
        for v in items:
            if (isinstance(v, float) and not math.isfinite(v)) or not ok(v):
                raise FieldError(name, value, allowed)


def _child(where: str, name: str) -> str:
    """The location of key ``name`` under ``where``: ``FILE: a.b`` (a ``where`` ending in ':' is
    the root of a file) or ``where.name``."""
    return f"{where} {name}" if where.endswith(":") else f"{where}.{name}"


def _here(where: str) -> str:
    return where.removesuffix(":")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, where: str) -> Any:
    """Check ``value`` against annotation ``tp`` and convert (int -> float, list -> tuple)."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: bad value {value!r}")
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a table, got {type(value).__name__} {value!r}")
        return from_mapping(tp, value, where)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected an array, got {type(value).__name__} {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where} = {value!r}: must be a finite number")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {type(value).__name__} {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {type(value).__name__} {value!r}")
        return value
    if typing.get_origin(tp) is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(f"{where}: must be one of {list(allowed)}, got {value!r}")
        return value
    raise ConfigError(f"{where}: unsupported field type {_type_name(tp)}")


@functools.cache
def _hints_and_fields(cls: Any) -> tuple[dict[str, Any], dict[str, dataclasses.Field[Any]]]:
    """A dataclass's resolved field types and its fields, worked out once per class
    (``typing.get_type_hints`` compiles every string annotation each time it is called)."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    return typing.get_type_hints(cls), fields


def from_mapping(cls: type[T], data: Mapping[str, Any], where: str) -> T:
    """Build dataclass ``cls`` from ``data``; missing keys take defaults, unknown keys fail.

    ``where`` names ``data`` in error messages: a dotted key (``s.toml.faults``), or a file
    followed by ':' (``paper.toml:``) for a file's top level, so that a key below it reads
    ``paper.toml: run.dt_s``.  A :class:`FieldError` from ``__post_init__`` becomes a
    :class:`ConfigError` with the key under ``where``, the value and what is allowed.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{_here(where)}: expected a table, got {type(data).__name__}")
    hints, fields = _hints_and_fields(typing.cast(Any, cls))
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"{_here(where)}: unknown key {unknown[0]!r} (known: {', '.join(sorted(fields))})"
        )
    missing = [f.name for f in fields.values() if f.name not in data and f.init
               and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ConfigError(f"{_here(where)}: missing key {missing[0]!r} (required: "
                          f"{', '.join(missing)})")
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = _convert(value, hints[name], _child(where, name))
    try:
        obj = cls(**kwargs)
    except TypeError as exc:  # a required field missing
        raise ConfigError(f"{_here(where)}: {exc}") from None
    except FieldError as exc:  # __post_init__ validation, naming the field
        raise ConfigError(f"{_child(where, exc.key)} = {show(exc.value)}: {exc.allowed}") from None
    except ValueError as exc:  # __post_init__ validation
        raise ConfigError(f"{_here(where)}: {exc}") from None
    return obj


def to_dict(obj: Any) -> Any:
    """A dataclass tree as plain dicts/lists (for summary.json)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    return obj


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``a.b.c=VALUE`` (VALUE in TOML syntax, bare words as strings) into a path and value."""
    import tomllib

    if "=" not in text:
        raise ConfigError(
            f"override {text!r}: expected KEY=VALUE, e.g. controller.k_v=[0.3,0.3,0.3]"
        )
    key, raw = text.split("=", 1)
    path = [p for p in key.strip().split(".") if p]
    if not path:
        raise ConfigError(f"override {text!r}: empty key")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    except RecursionError:
        raise ConfigError(f"override {text[:60]!r}...: the value is nested too deeply") from None
    return path, value


def apply_override(data: dict[str, Any], path: list[str], value: Any) -> None:
    """Set ``data[path[0]]...[path[-1]] = value``, creating tables as needed."""
    node = data
    for part in path[:-1]:
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise ConfigError(f"override {'.'.join(path)}: {part!r} is not a table")
        node = nxt
    node[path[-1]] = value
