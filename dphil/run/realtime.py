"""Real time: a node steps on the wall clock (t_k = t0 + k dt), for runs against real hardware,
and records how late each step's sends were against their scheduled instant."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from dphil.canbus.port import BusPort


def lateness_stats(lateness_s: list[float]) -> dict[str, float | int | None]:
    """p50 / p99 / max lateness of the sends against their scheduled instants, in ms."""
    if not lateness_s:
        return {"steps": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
    a = np.asarray(lateness_s) * 1e3
    return {"steps": len(a), "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


def run_realtime(port: BusPort, n_steps: int, dt_s: float, t0_monotonic: float,
                 stop: threading.Event | None = None,
                 on_step: Callable[[int], None] | None = None) -> None:
    """Step ``port.node`` at t0 + k dt on the monotonic clock, handling frames in between.

    The lateness of step k (when its sends left, against t0 + k dt) goes to
    ``port.stats.lateness_s``; frames get wall-clock timestamps.
    """
    lat = port.stats.lateness_s
    for k in range(n_steps):
        due = t0_monotonic + k * dt_s
        while True:
            if stop is not None and stop.is_set():
                return
            left = due - time.monotonic()
            if left <= 0.0:
                break
            port.wait(min(left, 0.002))
        poll = getattr(port.bus, "poll", None)
        if poll is not None:  # a fault wrapper releases delayed frames that are due
            poll()
        port.drain()
        out = port.node.step(k)
        if out:
            port.send(out, time.time())
        lat.append(time.monotonic() - due)
        if on_step is not None:
            on_step(k)
