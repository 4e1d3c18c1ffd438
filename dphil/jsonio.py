"""JSON as dphil writes it (summary.json, busload.json, sweep.json, node reports): indented and
strict, so NaN or Infinity is never written (RFC 8259 has neither; many readers reject them):
a non-finite float, which means "no value", is written as null.  And :func:`whole_or_none`,
how every output file that must not be left cut is written (JSON, timeseries.npz, figures)."""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from dphil.errors import naming


def strict(data: Any) -> Any:
    """``data`` with every non-finite float replaced by None (in dicts, lists, tuples)."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: strict(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [strict(v) for v in data]
    return data


def dumps(data: Any, indent: int | None = 2) -> str:
    """``data`` as indented strict JSON (non-finite floats as null)."""
    return json.dumps(strict(data), indent=indent, sort_keys=False, allow_nan=False)


@contextlib.contextmanager
def whole_or_none(path: Path) -> Iterator[Path]:
    """Yields ``path.part`` to write; renamed to ``path`` when the block completes, removed
    whatever happens: a stop or a full disk leaves no cut file.  An OSError names ``path``."""
    part = path.with_name(path.name + ".part")
    try:
        with naming(path):
            yield part
            os.replace(part, path)
    finally:
        part.unlink(missing_ok=True)


def write_json(path: Path, data: Any) -> Path:
    """Write ``data`` to ``path`` as indented strict JSON, whole or not at all."""
    with whole_or_none(path) as part:
        part.write_text(dumps(data) + "\n")
    return path
