"""Bus load measured live on any python-can bus (as can-utils' canbusload, but per CAN ID and
per DBC channel, with the same peak windows and TTI statistics as a log): the meter listens
through a python-can ``Notifier``; optionally every frame is also recorded to a log file.
Nothing is ever sent."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import can

from dphil.busload.accounting import BusLoadMeter
from dphil.canbus.rxqueue import RxQueue

#: at the stop, how long the reader may take to read the frames that were already queued
DRAIN_S = 5.0


def measure_live(bus: can.BusABC, meter: BusLoadMeter, duration_s: float | None = None,
                 log_path: Path | None = None, on_tick: Callable[[float], None] | None = None,
                 tick_s: float = 1.0, stop: threading.Event | None = None,
                 rx: RxQueue | None = None) -> float:
    """Feed ``meter`` from ``bus`` until ``duration_s`` has passed or ``stop`` is set (neither:
    until Ctrl-C), calling ``on_tick(elapsed_s)`` about every ``tick_s``; returns the seconds
    measured.  A KeyboardInterrupt stops the measurement (the meter keeps what it measured) and
    is raised on.  With ``rx`` (a kernel socket's queue), the frames already queued at the stop
    are read first (up to :data:`DRAIN_S`): they came before it (a slow reader, under load, was
    stopped with frames waiting, which no figure counted)."""
    listeners: list[can.Listener] = [meter]
    writer = can.Logger(str(log_path)) if log_path is not None else None
    if writer is not None:
        listeners.append(writer)
    notifier = can.Notifier(bus, listeners, timeout=0.05)
    t0 = time.monotonic()
    try:
        stop = stop or threading.Event()
        while not stop.is_set() and (duration_s is None or time.monotonic() - t0 < duration_s):
            left = tick_s if duration_s is None else min(tick_s,
                                                         duration_s - (time.monotonic() - t0))
            stop.wait(max(0.0, left))
            if on_tick is not None:
                on_tick(time.monotonic() - t0)
    finally:
        elapsed = time.monotonic() - t0
        if rx is not None:
            rx.wait_read(DRAIN_S)  # (a second Ctrl-C cuts it short: the run is ending)
        notifier.stop()  # stops every listener, the writer included (once: BLF cannot twice)
    return elapsed
