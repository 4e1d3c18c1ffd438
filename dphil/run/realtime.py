"""Real time: nodes step on the wall clock (t_k = t0 + k dt), for runs against real hardware,
and the lateness of each step's sends against its scheduled instant is recorded.

Two drivers:

* :func:`run_realtime`: one node (``dphil controller / ecu / plant``, or one node per process);
  it handles frames while it waits for its next instant.
* :func:`run_paced`: every node of a run in this process.  One pacing loop steps them all at
  each instant, in lockstep order (plant, controller, ECUs), on absolute deadlines on
  ``time.monotonic``: it sleeps to just before the deadline and spins the rest (the last
  ``spin_s``), instead of one thread per node contending for the GIL, each sleeping to its own
  schedule.  Optionally SCHED_FIFO for the pacing thread, where the OS permits it.  The
  plant, first in that order, reads only earlier steps' frames: on the in-process bus its
  step is computed and encoded in the slack before its instant and only sent at it.

The cyclic garbage collector never runs inside a step of the pacing loop: :func:`pacing`
collects and freezes what exists before the loop, and :func:`run_paced` turns automatic
collection off for the loop and runs the collections CPython would have run in the slack after
a step (:class:`SlackCollector`), so that none lands between a deadline and a node's sends.
"""

from __future__ import annotations

__all__ = ["GC_OVERDUE", "GC_SLACK_S", "SPIN_S", "Pacing", "SlackCollector", "lateness_stats",
           "pacing", "run_paced", "run_realtime"]

import contextlib
import gc
import logging
import os
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from dphil.canbus.port import BusPort
from dphil.run.lockstep import delivers_in_send, pending_counter
from dphil.run.signals import stops_held

#: spin (busy-wait) the last this-many seconds before each deadline of the pacing loop: a
#: tenth of a 10-ms step's core.  Measured on a 2-core EPYC VM (bench/bench_hil.py, 60 s): the
#: worst node's p99 0.79 ms, with the plant stepped ahead and the controller's updates after
#: the sends (1.48 ms before them); 30-s runs before them, spin 0.5 / 1 / 2 / 5 ms: p99 1.26 /
#: 0.99 / 1.01 / 0.93 ms
SPIN_S = 0.001
#: SCHED_FIFO priority asked for the pacing thread (1..99; low: above every SCHED_OTHER task)
FIFO_PRIORITY = 10
#: a garbage collection is started between steps only if at least this long is left before
#: the next deadline (a young collection takes well under 1 ms) ...
GC_SLACK_S = 0.002
#: ... unless this many times the generation-0 threshold of allocations is pending (a loop
#: with no slack still collects, late rather than never)
GC_OVERDUE = 8

log = logging.getLogger(__name__)
_current = threading.local()  # the Pacing of this thread's pacing() block, for run_paced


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
        if port.faults is not None:  # a fault wrapper releases delayed frames that are due
            port.faults.poll()
        port.drain()
        with stops_held():  # a stop signal waits for the step's end (not for a send)
            out = port.node.step(k)
        if out:
            port.send(out, time.time())
        lat.append(time.monotonic() - due)
        with stops_held():
            port.node.catch_up()  # what only the next step needs, after the sends
        if on_step is not None:
            on_step(k)


@dataclass
class Pacing:
    """How the pacing loop was scheduled (for the result: summary.json ``"realtime"``)."""

    threads: int  # threads stepping nodes: 1
    nodes: int
    policy: str  # "SCHED_FIFO" or "SCHED_OTHER"
    priority: int
    fifo: str  # "used", "not requested", "not permitted: ...", "not available on this OS"
    spin_ms: float
    gc: str  # what was done about the cyclic garbage collector during the loop
    gc_collections: int = 0  # collections run between steps (run_paced)
    gc_longest_ms: float = 0.0  # the longest of them
    gc_late: int = 0  # of them, those that ended after the next deadline

    def describe(self) -> str:
        """One line, e.g. "one pacing thread for 8 nodes, SCHED_OTHER (SCHED_FIFO not
        permitted: ...), spin 1 ms, gc frozen, collected between steps"."""
        pol = self.policy if self.policy == "SCHED_OTHER" else f"{self.policy} {self.priority}"
        why = "" if self.fifo == "used" else f" (SCHED_FIFO {self.fifo})"
        return (f"one pacing thread for {self.nodes} nodes, {pol}{why}, spin "
                f"{self.spin_ms:g} ms, gc {self.gc}")

    def to_dict(self) -> dict[str, Any]:
        return {"pacing": "one pacing thread" if self.threads == 1 else
                f"{self.threads} threads", "threads": self.threads, "nodes": self.nodes,
                "policy": self.policy, "priority": self.priority, "sched_fifo": self.fifo,
                "spin_ms": self.spin_ms, "gc": self.gc, "gc_collections": self.gc_collections,
                "gc_longest_ms": self.gc_longest_ms, "gc_late": self.gc_late,
                "describe": self.describe()}


@contextlib.contextmanager
def pacing(nodes: int, fifo: bool = True, spin_s: float = SPIN_S) -> Iterator[Pacing]:
    """Schedule the calling thread for the pacing loop, and put it back afterwards.

    With ``fifo``, SCHED_FIFO (priority :data:`FIFO_PRIORITY`) is tried for this thread only
    (Linux: pid 0 of sched_setscheduler is the calling thread); if the OS refuses (no
    CAP_SYS_NICE / RLIMIT_RTPRIO) the thread stays SCHED_OTHER and the refusal is reported.
    The cyclic garbage collector's existing objects are collected and frozen (``gc.freeze``)
    so that a collection during the run only scans what the run allocates; :func:`run_paced`
    in this block runs those collections between steps (and records them here).
    """
    info = Pacing(1, nodes, "SCHED_OTHER", 0, "not requested", round(spin_s * 1e3, 6) + 0.0,
                  "frozen, collected between steps")
    restore: tuple[int, Any] | None = None
    if fifo:
        if not hasattr(os, "sched_setscheduler") or not hasattr(os, "SCHED_FIFO"):
            info.fifo = "not available on this OS"
        else:
            try:
                old = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
            except OSError as exc:
                info.fifo = f"not permitted: {exc.strerror or exc}"
            else:
                restore = old
                info.policy, info.priority, info.fifo = "SCHED_FIFO", FIFO_PRIORITY, "used"
    froze = gc.get_freeze_count() == 0  # an enclosing freeze is left to its owner
    if froze:
        gc.collect()
        gc.freeze()
    if not gc.isenabled():
        info.gc = "off (left off by the caller)"
    outer, _current.pacing = getattr(_current, "pacing", None), info
    try:
        yield info
    finally:
        _current.pacing = outer
        if froze:
            gc.unfreeze()
        if restore is not None:
            with contextlib.suppress(OSError):  # lowering the policy is always allowed
                os.sched_setscheduler(0, restore[0], restore[1])


_gc_lock = threading.Lock()
_gc_state = {"users": 0, "was_enabled": False}  # the process's GC switch, shared by loops


class SlackCollector:
    """The cyclic garbage collector, off while a paced loop runs (context manager); the
    collections CPython would have started itself are run between steps instead, in the slack
    before the next deadline, so that none lands between a deadline and a node's sends.

    A collection is due once generation 0's count exceeds its threshold; the generation is the
    oldest whose count exceeds its threshold (CPython also puts a full collection off while
    few long-lived objects are new; that is not visible from Python, so full collections may
    come sooner here).  It is started only if :data:`GC_SLACK_S` plus its estimated cost (the
    pending objects times the cost per object of the last young collection) fits before the
    next deadline, or (a loop with no slack) once :data:`GC_OVERDUE` times the threshold is
    pending; collections that still end after the deadline are counted (``late``).  The GC
    switch is the process's: nested or concurrent loops share one count, the first turns
    automatic collection off and the last puts it back as it was; collection left off by the
    caller (``gc.disable()``) stays off.  Code that turns it on inside a step is undone (with
    a warning).
    """

    def __init__(self, slack_s: float = GC_SLACK_S) -> None:
        self.slack_s = slack_s
        self.collections = 0
        self.late = 0
        self.longest_s = 0.0
        self._cost_per_object_s = 0.0
        self._was_enabled = False
        self._warned = False

    def __enter__(self) -> SlackCollector:
        with _gc_lock:
            if _gc_state["users"] == 0:
                _gc_state["was_enabled"] = gc.isenabled()
                gc.disable()
            _gc_state["users"] += 1
            self._was_enabled = bool(_gc_state["was_enabled"])
        return self

    def __exit__(self, *exc: object) -> None:
        with _gc_lock:
            _gc_state["users"] -= 1
            if _gc_state["users"] == 0 and _gc_state["was_enabled"]:
                gc.enable()

    def between_steps(self, next_due: float) -> None:
        """Run the collection that is due, if any and if it fits before ``next_due``."""
        if gc.isenabled():  # something turned it on inside a step: off again
            gc.disable()
            if not self._warned:
                self._warned = True
                log.warning("automatic garbage collection was turned on inside a paced "
                            "step; turned off again")
        counts, thresholds = gc.get_count(), gc.get_threshold()
        if not self._was_enabled or thresholds[0] <= 0 or counts[0] <= thresholds[0]:
            return
        cost = counts[0] * self._cost_per_object_s
        if (next_due - time.monotonic() < self.slack_s + cost
                and counts[0] <= GC_OVERDUE * thresholds[0]):
            return  # no slack now: after a later step
        gen = next((g for g in (2, 1) if 0 < thresholds[g] < counts[g]), 0)
        t = time.perf_counter()
        gc.collect(gen)
        took = time.perf_counter() - t
        if gen == 0:
            self._cost_per_object_s = took / counts[0]
        self.longest_s = max(self.longest_s, took)
        self.collections += 1
        self.late += time.monotonic() > next_due


def _sleep_until(due: float, spin_s: float) -> None:
    """Sleep to ``spin_s`` before ``due`` (time.monotonic), then spin to it."""
    left = due - time.monotonic() - spin_s
    if left > 0.0:
        time.sleep(left)
    while time.monotonic() < due:
        pass


def run_paced(ports: Sequence[BusPort], n_steps: int, dt_s: float, t0_monotonic: float,
              monitor: BusPort | None = None,
              progress: Callable[[int, int, int], None] | None = None,
              stop: threading.Event | None = None, spin_s: float = SPIN_S,
              clock: Callable[[], float] = time.time, settle_s: float = 0.0) -> None:
    """Step every port's node at t0 + k dt (time.monotonic), all from this one thread.

    Step k: wait for the deadline (sleep, then spin the last ``spin_s``); then for each port
    in order: release the fault wrapper's due frames, dispatch what has arrived, step the node,
    send with a ``clock()`` timestamp, and record the lateness (when its sends left, against
    the deadline) in ``port.stats.lateness_s``.  The first node (the plant), whose step reads
    only earlier steps' frames, is stepped and encoded ahead in the slack before its deadline
    where that gives the same step (:func:`_ahead`); its frames are sent at the deadline.  The
    monitor, the progress callback and any garbage collection (:class:`SlackCollector`) run
    after the last node, in the slack before the next deadline.  A late step is not skipped:
    the loop catches up on absolute deadlines.  ``stop`` ends the run early.  At the end, held
    fault frames are released and, after ``settle_s``, every port and the monitor drained.
    """
    with SlackCollector() as collector:
        try:
            done = _paced_steps(ports, n_steps, dt_s, t0_monotonic, monitor, progress, stop,
                                spin_s, clock, collector)
        finally:
            _record_collections(collector)
    if not done:
        return
    for port in ports:  # frames still held by a fault wrapper go out at the end
        port.release_held()
    if settle_s > 0.0:  # a kernel bus delivers a little after the send
        time.sleep(settle_s)
    for port in (*ports, *([monitor] if monitor is not None else [])):
        port.drain()  # what the last step sent reaches its receivers


def _paced_steps(ports: Sequence[BusPort], n_steps: int, dt_s: float, t0_monotonic: float,
                 monitor: BusPort | None, progress: Callable[[int, int, int], None] | None,
                 stop: threading.Event | None, spin_s: float, clock: Callable[[], float],
                 collector: SlackCollector) -> bool:
    """The pacing loop of :func:`run_paced`; False if ``stop`` ended it early."""
    work = [(p, p.faults, p.stats.lateness_s, pending_counter(p.bus)) for p in ports]
    mon_pending = pending_counter(monitor.bus) if monitor is not None else None
    ahead = _ahead(ports)
    every = max(1, n_steps // 200)
    monotonic = time.monotonic
    held: list[can.Message] | None = None
    for k in range(n_steps):
        if stop is not None and stop.is_set():
            return False
        if k == 0 and ahead is not None:
            held = ahead(0)
        due = t0_monotonic + k * dt_s
        _sleep_until(due, spin_s)
        for port, faults, lat, pending in work:
            if held is not None:  # the first node's step k, computed and encoded in the slack
                now = clock()
                for frame in held:
                    frame.timestamp = now
                    port.send_frame(frame)
                held = None
            else:
                if faults is not None:  # a fault wrapper releases delayed frames that are due
                    faults.poll()
                if pending is None or pending():
                    port.drain()
                out = port.node.step(k)
                if out:
                    port.send(out, clock())
            lat.append(monotonic() - due)
        for port in ports:  # what only the next step needs, now that the sends are out
            port.node.catch_up()
        if monitor is not None and (mon_pending is None or mon_pending()):
            monitor.drain()
        if progress is not None and k % every == 0:
            progress(k, n_steps, sum(p.stats.sent for p in ports))
        if ahead is not None and k + 1 < n_steps and not (stop is not None and stop.is_set()):
            held = ahead(k + 1)
        collector.between_steps(due + dt_s)
    return True


def _ahead(ports: Sequence[BusPort]) -> Callable[[int], list[can.Message]] | None:
    """Step k of the first node (the plant), computed and encoded in the slack after step
    k - 1, its frames to be stamped and sent at the instant; None where that could change what
    it computes.

    In lockstep order the first node's step k reads only frames of steps before k, and on a
    bus that delivers within send() (inproc) they have all arrived once step k - 1 is done:
    computing it then gives exactly the step it would compute at its instant, and its frames
    still leave at the instant (only its lateness loses the step's work).  Not with a fault
    wrapper on that node (what it lets through depends on when it is asked), an outgoing gate
    (it works on the time of the send) nor on a kernel bus (frames of step k - 1 may still be
    on their way).  A run stopped early (``stop``, Ctrl-C) may leave that node one step
    ahead of what was sent: :func:`dphil.run.hil.run_hil` cuts its results to the steps
    done."""
    if not ports:
        return None
    first = ports[0]
    if first.faults is not None or first.outgoing is not None or not delivers_in_send(
            first.bus):
        return None
    pending = pending_counter(first.bus)

    def step(k: int) -> list[can.Message]:
        if pending is None or pending():
            first.drain()
        return first.frames(first.node.step(k), 0.0)  # the timestamp: when it is sent

    return step


def _record_collections(collector: SlackCollector) -> None:
    """The loop's collections: logged, and in the Pacing of an enclosing :func:`pacing`."""
    log.debug("paced loop: %d garbage collections between steps, longest %.3f ms",
              collector.collections, collector.longest_s * 1e3)
    info: Pacing | None = getattr(_current, "pacing", None)
    if info is not None:
        info.gc_collections += collector.collections
        info.gc_longest_ms = max(info.gc_longest_ms, round(collector.longest_s * 1e3, 3))
        info.gc_late += collector.late
