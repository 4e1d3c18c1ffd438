"""Real time with every node in this process: one pacing loop steps all nodes at each instant
(in lockstep order, from the calling thread), never early; how it was scheduled is reported.
Structure only: the timing figures are bench/bench_hil.py's."""

import gc
import json
import math
import os
import sys
import threading
import time
import uuid

import can
import pytest

from dphil.canbus.codec import Codec
from dphil.canbus.inproc import InprocBus
from dphil.canbus.port import BusPort
from dphil.protocol.messages import Heartbeat, NmtState, NodeId
from dphil.protocol.node import Node
from dphil.run import realtime
from dphil.run.hil import HilOptions, run_hil
from dphil.run.monitor import Monitor
from dphil.run.realtime import lateness_stats, pacing, run_paced
from dphil.scenario import load_scenario


class Recorder(Node):
    """Records when, from which thread and in which order it stepped; sends a heartbeat."""

    def __init__(self, name, node_id, log):
        super().__init__()
        self.name, self.node_id, self.log, self.got = name, node_id, log, []

    def handle(self, msg):
        self.got.append((msg, time.monotonic()))

    def step(self, k):
        self.log.append((k, self.name, threading.get_ident(), time.monotonic(),
                         threading.active_count()))
        return [Heartbeat(self.node_id, NmtState.OPERATIONAL)]


def test_one_thread_steps_every_node_in_order_never_early():
    chan = f"rt-{uuid.uuid4().hex[:8]}"
    log = []
    ids = (NodeId.PLANT, NodeId.CONTROLLER, NodeId.ECU1)
    ports = [BusPort(Recorder(f"n{i}", int(ids[i]), log), InprocBus(chan), Codec.from_dbc())
             for i in range(3)]
    n, dt = 20, 0.005
    threads_before = threading.active_count()
    t0 = time.monotonic() + 0.02
    try:
        run_paced(ports, n, dt, t0)
    finally:
        for p in ports:
            p.bus.shutdown()
    assert [(k, name) for k, name, *_ in log] == [
        (k, f"n{i}") for k in range(n) for i in range(3)]  # every instant, in port order
    assert {ident for _, _, ident, _, _ in log} == {threading.get_ident()}  # this thread
    assert {count for *_, count in log} == {threads_before}  # and no other was started
    for k, name, _, at, _ in log:
        # never before its instant (absolute deadlines); the first node (its step reads only
        # earlier steps) is stepped in the slack after step k - 1 (step 0 before the loop),
        # and its frames are sent at k
        assert at >= (t0 + (k - 1) * dt if k else -math.inf) if name == "n0" else t0 + k * dt
    for p in ports[1:]:
        step_of_n0 = [m.node for m, _ in p.node.got].count(int(NodeId.PLANT))
        assert step_of_n0 == n
        got_n0 = [at for m, at in p.node.got if m.node == int(NodeId.PLANT)]
        for k, at in enumerate(got_n0):  # ... received no earlier than its instant
            assert at >= t0 + k * dt
    for p in ports:
        assert len(p.stats.lateness_s) == n and min(p.stats.lateness_s) >= 0.0
        stats = lateness_stats(p.stats.lateness_s)
        assert stats["steps"] == n and stats["p50_ms"] <= stats["p99_ms"] <= stats["max_ms"]
    # step k of n0 is received by n1 and n2 before they step k (and by n0 never: own frame)
    assert [len(p.node.got) for p in ports] == [2 * n, 2 * n, 2 * n]


def test_stop_ends_the_loop():
    chan = f"rt-{uuid.uuid4().hex[:8]}"
    log = []
    port = BusPort(Recorder("n0", int(NodeId.PLANT), log), InprocBus(chan), Codec.from_dbc())
    stop = threading.Event()
    stop.set()
    try:
        run_paced([port], 1000, 0.01, time.monotonic(), stop=stop)
    finally:
        port.bus.shutdown()
    assert log == []


def test_pacing_reports_and_restores_the_scheduling(monkeypatch):
    before = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
    with pacing(8, fifo=False) as how:
        assert how.policy == "SCHED_OTHER" and how.fifo == "not requested"
    assert how.threads == 1 and "one pacing thread for 8 nodes" in how.describe()
    with pacing(8, fifo=True) as how:  # SCHED_FIFO where the OS permits it (here: maybe)
        assert how.policy in ("SCHED_FIFO", "SCHED_OTHER")
        assert (how.policy == "SCHED_FIFO") == (how.fifo == "used")
    if before is not None:
        assert os.sched_getscheduler(0) == before  # put back after the loop

    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    if hasattr(os, "sched_setscheduler"):
        monkeypatch.setattr(realtime.os, "sched_setscheduler", refuse)
        with pacing(8) as how:
            pass
        assert how.policy == "SCHED_OTHER"
        assert how.fifo == "not permitted: Operation not permitted"
        assert json.dumps(how.to_dict())


def test_realtime_in_one_process_gives_the_lockstep_run(tmp_path):
    """The pacing loop steps the nodes in lockstep order, so on the in-process bus (which
    delivers within send) a real-time run makes the same decisions as a lockstep run; only
    the timestamps differ.  Whatever the machine's load: a late step is late, not skipped."""
    sc = load_scenario("paper", ["run.duration_s=1.0"])
    lock = run_hil(sc, HilOptions())
    rt = run_hil(sc, HilOptions(mode="realtime", sched_fifo=False), tmp_path)
    assert len(lock.run.tx) > 0 and rt.run.tx == lock.run.tx
    assert json.dumps(rt.run.summary()["metrics"]) == json.dumps(lock.run.summary()["metrics"])
    assert rt.summary()["realtime"]["sched_fifo"] == "not requested"
    assert "realtime" not in lock.summary()
    assert (tmp_path / "bus.log").stat().st_size > 0


def test_monitor_never_changes_a_received_frame(tmp_path):
    chan = f"mon-{uuid.uuid4().hex[:8]}"
    tx, rx = InprocBus(chan), InprocBus(chan)
    mon = Monitor(tmp_path / "bus.log", chan, 250_000, "exact", dt_s=0.01)
    try:
        tx.send(can.Message(arbitration_id=0x101, is_extended_id=False, data=bytes(8),
                            timestamp=123.0))  # not its sim time: logged as a stamped copy
        frame = rx.recv(0)
        mon.on_message_received(frame)  # an InprocFrame raises on any write
        assert frame.timestamp == 123.0
    finally:
        mon.stop()
        tx.shutdown()
        rx.shutdown()
    assert mon.frames == 1 and mon.meter.listener_errors == 0
    assert (tmp_path / "bus.log").read_text().startswith("(0.000000)")


@pytest.mark.parametrize("interface", ["inproc", "virtual"])
def test_error_frames_go_on_the_wire(tmp_path, interface):
    sc = load_scenario("paper", ["run.duration_s=3.0", 'faults.specs=["errorframe:pos:0.05"]'])
    res = run_hil(sc, HilOptions(interface=interface), tmp_path)
    assert res.injected["plant"]["error_frames_on"] == "tx"
    s = res.summary()
    assert s["faults"]["injected_totals"]["error_frames"] > 0
    assert s["faults"]["unbalanced"] == []
    seen = {role: n["port"]["error_frames"] for role, n in s["nodes"].items() if role != "plant"}
    assert set(seen.values()) == {s["faults"]["injected_totals"]["error_frames"]}, seen
    assert s["nodes"]["plant"]["port"]["error_frames"] == 0  # not its own (no loopback)


class Allocator(Recorder):
    """A Recorder that makes cyclic garbage every step and notes whether the automatic
    collector was on while it stepped."""

    def __init__(self, name, node_id, log, gc_on):
        super().__init__(name, node_id, log)
        self.gc_on = gc_on

    def step(self, k):
        self.gc_on.append(gc.isenabled())
        for _ in range(300):  # cycles: they only go with a collection
            a = []
            a.append(a)
        return super().step(k)


def test_garbage_is_collected_between_steps_only(tmp_path):
    """The paced loop turns automatic collection off and runs the due collections after the
    last node's sends, in the slack; the Pacing of the enclosing block records them."""
    chan = f"rt-{uuid.uuid4().hex[:8]}"
    log, gc_on, started = [], [], []

    def where(phase, info):  # who started each collection
        if phase == "start":
            started.append(sys._getframe(1).f_code.co_name)

    port = BusPort(Allocator("n0", int(NodeId.PLANT), log, gc_on), InprocBus(chan),
                   Codec.from_dbc())
    was = gc.isenabled()
    gc.callbacks.append(where)
    try:
        with pacing(1, fifo=False) as how:
            started.clear()
            run_paced([port], 40, 0.004, time.monotonic() + 0.01)
    finally:
        gc.callbacks.remove(where)
        port.bus.shutdown()
    assert gc_on == [False] * 40  # never on while a node steps
    assert gc.isenabled() == was  # and back as it was
    # 12000 objects made: collections, each started between steps (with slack or overdue)
    assert how.gc_collections >= 2 and started.count("between_steps") == how.gc_collections
    assert len(started) == how.gc_collections and how.gc_longest_ms > 0.0
    assert how.gc == "frozen, collected between steps"
    assert how.describe().endswith("gc frozen, collected between steps")
    assert how.to_dict()["gc_collections"] == how.gc_collections


def test_slack_collector_waits_for_slack_and_respects_gc_left_off():
    gc.collect()
    threshold = gc.get_threshold()[0]
    junk = []
    with realtime.SlackCollector(slack_s=0.002) as collector:
        junk.extend([] for _ in range(threshold + 10))  # generation 0 over its threshold
        collector.between_steps(time.monotonic())  # no slack before the deadline: later
        assert collector.collections == 0 and not gc.isenabled()
        collector.between_steps(time.monotonic() + 1.0)  # slack: collected
        assert collector.collections == 1 and gc.get_count()[0] < threshold
        junk.extend([] for _ in range(realtime.GC_OVERDUE * threshold + 10))
        collector.between_steps(time.monotonic())  # long overdue: collected without slack
        assert collector.collections == 2
    gc.disable()
    try:
        with realtime.SlackCollector() as collector:  # the caller turned it off: stays off
            junk.extend([] for _ in range(realtime.GC_OVERDUE * threshold + 10))
            collector.between_steps(time.monotonic() + 1.0)
            assert collector.collections == 0
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_overlapping_slack_collectors_share_the_process_gc_switch(caplog):
    """Two paced loops in one process: the first to enter turns automatic GC off, the last to
    leave puts it back; GC turned on inside a step is turned off again, with a warning."""
    import gc

    from dphil.run.realtime import SlackCollector

    assert gc.isenabled()
    a, b = SlackCollector(), SlackCollector()
    a.__enter__()
    b.__enter__()
    a.__exit__(None, None, None)
    assert not gc.isenabled()  # b still runs
    gc.enable()  # library code inside one of b's steps
    b.between_steps(time.monotonic() + 1.0)
    assert not gc.isenabled() and "turned on inside a paced step" in caplog.text
    b.__exit__(None, None, None)
    assert gc.isenabled()


def test_a_collection_that_ends_after_the_deadline_is_counted():
    import gc

    from dphil.run.realtime import SlackCollector

    with SlackCollector(slack_s=0.0) as c:
        keep = [[i] for i in range(50 * gc.get_threshold()[0])]  # far over the threshold
        c.between_steps(time.monotonic() - 1.0)  # overdue: it runs, and ends late
        assert c.collections == 1 and c.late == 1
    del keep
