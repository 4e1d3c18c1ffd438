"""Two bus-load reports side by side: per channel, frames and load of run A and run B with the
ratio A / B (``dphil busload A --against B``; self-triggered against periodic is the point)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from dphil.busload.results import ComparisonRow


def _ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or b == 0:
        return None
    return a / b


def _comparison_row(
    name: str, fa: int, fb: int, la: float | None, lb: float | None
) -> ComparisonRow:
    return {
        "channel": name,
        "frames_a": fa,
        "frames_b": fb,
        "frames_ratio": _ratio(fa, fb),
        "load_pct_a": la,
        "load_pct_b": lb,
        "load_ratio": _ratio(la, lb),
    }


def compare(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[ComparisonRow]:
    """Per channel, frames and load of run A and run B side by side with the ratio A / B."""
    ca = {c["channel"]: c for c in a["channels"]}
    cb = {c["channel"]: c for c in b["channels"]}
    order = [c["channel"] for c in a["channels"]] + [
        c["channel"] for c in b["channels"] if c["channel"] not in ca
    ]
    rows = []
    for name in order:
        x, y = ca.get(name), cb.get(name)
        rows.append(
            _comparison_row(
                name,
                x["frames"] if x else 0,
                y["frames"] if y else 0,
                x["load_pct"] if x else 0.0,
                y["load_pct"] if y else 0.0,
            )
        )
    for key in ("total", "operational"):
        ta, tb = a[key], b[key]
        rows.append(
            _comparison_row(f"[{key}]", ta["frames"], tb["frames"], ta["load_pct"], tb["load_pct"])
        )
    return rows
