"""The JSON text of a report: the characters of ``json.dumps(data, indent=2, allow_nan=False)``,
written a column at a time.

Why: with ``indent`` the standard library encodes in Python, one value and one separator at a
time; the report of a log of 20,000 IDs (40,000 rows, 23 MB of JSON) took 2.4 s to write, twice
its analysis.  Here a list is encoded a column at a time: its dicts are grouped by their keys,
and every key's values (a column) are encoded together (``float.__repr__``, ``int.__repr__``
and the standard library's string encoder mapped over the column, nested dicts and lists the
same way, a level down); then each dict is one ``%`` formatting of a template made once per
group.  The text is the standard library's character for character (``tests/busload/
test_jsonout.py`` compares them); anything this path does not know (a type other than ``dict``,
``list``, ``str``, ``int``, ``float``, ``bool`` and ``None`` exactly, a key that is not a
string, a float that is not finite, very deep nesting) goes to ``json.dumps`` itself, so the
text and the errors are always the standard library's.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from json.encoder import encode_basestring_ascii
from operator import itemgetter
from typing import Any

_INDENT = "  "
_MAX_DEPTH = 64  # deeper (or a cycle): json.dumps


class _Fallback(Exception):
    """Something for ``json.dumps`` itself."""


def dumps(data: Any) -> str:
    """``json.dumps(data, indent=2, allow_nan=False)``, faster for long lists of dicts."""
    try:
        return _Encoder().column([data], 0)[0]
    except _Fallback:
        return json.dumps(data, indent=2, allow_nan=False)


class _Encoder:
    """One text: the texts of the dicts written so far, by object and level (a report's
    channel rows hold the very ``peak`` and ``interval_s`` dicts of its ID rows, whose floats
    are then formatted once: formatting floats is most of the time)."""

    def __init__(self) -> None:
        self.done: dict[int, dict[int, str]] = {}  # level -> id(dict) -> text

    def column(self, values: Sequence[Any], level: int) -> list[str]:
        """The JSON text of each of ``values``, each written at nesting ``level``."""
        if level > _MAX_DEPTH:
            raise _Fallback
        types = set(map(type, values))
        if len(types) == 1:
            (kind,) = types
            if kind is dict:
                return self.dicts(values, level)
            if kind is list:
                return self.lists(values, level)
            if kind is float:
                return _floats(values)
            if kind is int:
                return list(map(int.__repr__, values))
            if kind is str:
                return list(map(encode_basestring_ascii, values))
            if kind is bool:
                return ["true" if v else "false" for v in values]
        if types <= {float, type(None)}:
            _finite([v for v in values if v is not None])
            return ["null" if v is None else float.__repr__(v) for v in values]
        return [self.column([v], level)[0] if type(v) in (dict, list) else _scalar(v)
                for v in values]

    def dicts(self, values: Sequence[dict[Any, Any]], level: int) -> list[str]:
        """Dicts: those not written yet at this level grouped by their keys (in order), a
        column per key and group."""
        done = self.done.setdefault(level, {})
        ids = list(map(id, values))
        found = list(map(done.get, ids))
        todo = [i for i, text in enumerate(found) if text is None]
        if not todo:
            return [text or "" for text in found]
        new = values if len(todo) == len(values) else [values[i] for i in todo]
        texts = self.grouped(new, level)
        done.update(zip([ids[i] for i in todo], texts, strict=True))
        if len(todo) == len(values):
            return texts
        out = [text or "" for text in found]
        for i, text in zip(todo, texts, strict=True):
            out[i] = text
        return out

    def grouped(self, values: Sequence[dict[Any, Any]], level: int) -> list[str]:
        """Dicts grouped by their keys: :meth:`same_keys` for each group."""
        keys = list(map(tuple, values))
        if keys.count(keys[0]) == len(keys):
            return self.same_keys(values, keys[0], level)
        groups: dict[tuple[Any, ...], list[int]] = {}
        for i, k in enumerate(keys):
            groups.setdefault(k, []).append(i)
        out = [""] * len(values)
        for k, where in groups.items():
            for i, text in zip(where, self.same_keys([values[i] for i in where], k, level),
                               strict=True):
                out[i] = text
        return out

    def same_keys(self, values: Sequence[dict[Any, Any]], keys: tuple[Any, ...],
                  level: int) -> list[str]:
        """Dicts with these keys, in this order: a template and a column per key."""
        if not keys:
            return ["{}"] * len(values)
        if set(map(type, keys)) != {str}:
            raise _Fallback
        inner = "\n" + _INDENT * (level + 1)
        names = [encode_basestring_ascii(k).replace("%", "%%") for k in keys]
        template = "{" + ",".join(f"{inner}{name}: %s" for name in names)
        template += "\n" + _INDENT * level + "}"
        columns = [self.column(list(map(itemgetter(k), values)), level + 1) for k in keys]
        return [template % row for row in zip(*columns, strict=True)]

    def lists(self, values: Sequence[list[Any]], level: int) -> list[str]:
        """Lists: all their items a column, then cut back into the lists."""
        items = [x for v in values for x in v]
        if not items:
            return ["[]"] * len(values)
        texts = self.column(items, level + 1)
        inner = "\n" + _INDENT * (level + 1)
        head, sep, tail = "[" + inner, "," + inner, "\n" + _INDENT * level + "]"
        if set(map(len, values)) == {1}:
            return [head + text + tail for text in texts]
        out = []
        at = 0
        for v in values:
            n = len(v)
            out.append(head + sep.join(texts[at : at + n]) + tail if n else "[]")
            at += n
        return out


def _floats(values: Sequence[float]) -> list[str]:
    _finite(values)
    return list(map(float.__repr__, values))


def _finite(values: Sequence[float]) -> None:
    if not all(map(math.isfinite, values)):
        raise _Fallback  # json.dumps raises its ValueError


def _scalar(value: Any) -> str:
    if value is None:
        return "null"
    if value is True:
        return "true"
    if value is False:
        return "false"
    kind = type(value)
    if kind is str:
        return encode_basestring_ascii(value)
    if kind is int:
        return int.__repr__(value)
    if kind is float:
        return _floats([value])[0]
    raise _Fallback
