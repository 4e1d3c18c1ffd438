"""The timing section of a real-time HIL run's report: how the pacing loop was scheduled and
each node's send lateness against its instants (issue 12: "the report says how the process
was scheduled")."""

from __future__ import annotations

import html
from typing import Any

from dphil.busload.report import _html_table
from dphil.run.schema import RunSummary

__all__ = ["timing_section"]


def _ms(x: Any) -> str:
    return "-" if not isinstance(x, (int, float)) else f"{x:.3f}"


def timing_section(s: RunSummary) -> str:
    """Scheduling and lateness of a real-time run; empty for any other run."""
    rt = s.get("realtime")
    if not isinstance(rt, dict):
        return ""
    nodes = s.get("nodes") or {}
    rows = [[role, lat.get("steps", "-"), _ms(lat.get("p50_ms")), _ms(lat.get("p99_ms")),
             _ms(lat.get("max_ms"))]
            for role, node in nodes.items() if isinstance(node, dict)
            for lat in [node.get("lateness")] if isinstance(lat, dict)]
    gc = (f"garbage collections between steps: {rt.get('gc_collections', 0)} (longest "
          f"{_ms(rt.get('gc_longest_ms'))} ms; ended after the next deadline: "
          f"{rt.get('gc_late', 0)})")
    return "\n".join([
        "<h2>Real-time timing</h2>",
        f"<p>Scheduling: {html.escape(str(rt.get('describe', '-')))}; {html.escape(gc)}.</p>",
        "<p class='note'>Lateness: when a node's sends of a step left, against the step's "
        "instant (the nodes are stepped in this order, so a node's lateness includes the "
        "steps before it).</p>",
        _html_table(["node", "steps", "p50 ms", "p99 ms", "max ms"], rows) if rows else "",
    ])
