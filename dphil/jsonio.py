"""JSON as dphil writes it (summary.json, busload.json, sweep.json, node reports): indented and
strict, so NaN or Infinity is never written (RFC 8259 has neither; many readers reject them)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def dumps(data: Any) -> str:
    """``data`` as indented strict JSON; a non-finite float raises ``ValueError``."""
    return json.dumps(data, indent=2, sort_keys=False, allow_nan=False)


def write_json(path: Path, data: Any) -> Path:
    """Write ``data`` to ``path`` as indented strict JSON."""
    path.write_text(dumps(data) + "\n")
    return path
