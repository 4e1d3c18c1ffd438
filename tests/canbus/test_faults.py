"""Fault injection: spec parsing, every fault kind on a python-can virtual bus pair, exact
determinism, detection by the receiving codec, and robustness of send/recv under any faults."""

from __future__ import annotations

import errno
import json
import math
import uuid

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dphil.canbus.codec import Codec, DecodeStatus
from dphil.canbus.faults import ERROR_FRAME_ID, FaultyBus, wrap_bus
from dphil.canbus.faultspec import (
    KINDS,
    ROLES,
    FaultParams,
    FaultSpec,
    FaultSpecError,
    fault_argtype,
    faults_for_role,
    parse_fault,
    sender_of,
)
from dphil.canbus.port import BusPort
from dphil.config import ConfigError, from_mapping
from dphil.protocol.messages import Command, NodeId, PositionMeasurement, SimAck, ThrusterFeedback
from tests.support.examples import examples

CODEC = Codec.from_dbc()
DT = 0.01


def fresh() -> Codec:
    return Codec(CODEC.db)


class Pair:
    """A sender's raw bus (to be wrapped) and a receiver on the same private virtual channel."""

    def __init__(self) -> None:
        ch = f"faults-{uuid.uuid4().hex[:8]}"
        self.tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
        self.rx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
        self.buses: list[can.BusABC] = [self.tx, self.rx]

    def other(self) -> can.BusABC:
        """One more raw node on the channel."""
        bus = can.Bus(interface="virtual", channel=self.tx.channel_info.split()[-1],
                      preserve_timestamps=True)
        self.buses.append(bus)
        return bus

    def received(self, bus: can.BusABC | None = None) -> list[can.Message]:
        out = []
        bus = bus or self.rx
        while (m := bus.recv(0)) is not None:
            out.append(m)
        return out

    def faulty(self, inner: can.BusABC, *args, **kwargs) -> FaultyBus:
        """``inner`` wrapped; shut down with the pair."""
        fb = FaultyBus(inner, *args, **kwargs)
        self.buses.insert(0, fb)
        return fb

    def close(self) -> None:
        for b in self.buses:
            b.shutdown()


@pytest.fixture
def pair():
    p = Pair()
    yield p
    p.close()


class Clock:
    """Lockstep sim time: step * dt."""

    def __init__(self) -> None:
        self.k = 0

    def __call__(self) -> float:
        return self.k * DT


def frame(arb: int, i: int, t: float = 0.0) -> can.Message:
    """A raw 8-byte frame whose first 4 bytes carry its index (for identifying it)."""
    return can.Message(arbitration_id=arb, is_extended_id=False, timestamp=t,
                       data=i.to_bytes(4, "little") + bytes(4))


def index(m: can.Message) -> int:
    return int.from_bytes(bytes(m.data[:4]), "little")


def commands(n: int, channel: str = "p1") -> list[can.Message]:
    tx = fresh()
    return [tx.encode(Command(channel, math.sin(0.01 * i) * 0.9), i * DT) for i in range(n)]


# --- parsing ---------------------------------------------------------------------------------


@pytest.mark.parametrize("text, kind, target, arb", [
    ("drop:p1:0.05", "drop", "p1", None),
    ("corrupt:*:0.01", "corrupt", "*", None),
    ("cut:ecu1:150-200", "cut", "ecu1", None),
    ("delay:pos:0.1@0.05", "delay", "pos", None),
    ("duplicate:0x181:0.5", "duplicate", "0x181", 0x181),
    ("reorder:257:1", "reorder", "0x101", 0x101),
    (" Drop : P1 : 1e-3 ", "drop", "p1", None),
    ("errorframe:ECU2:0.2", "errorframe", "ecu2", None),
    ("enobufs:hb_ecu3:0", "enobufs", "hb_ecu3", None),
    ("drop:sync:0.01", "drop", "sync", None),
    ("cut:*:0-1", "cut", "*", None),
])
def test_parse_good(text: str, kind: str, target: str, arb: int | None) -> None:
    spec = parse_fault(text)
    assert (spec.kind, spec.target, spec.arbitration_id) == (kind, target, arb)
    assert parse_fault(str(spec)) == spec


def test_parse_values() -> None:
    d = parse_fault("delay:pos:0.1@0.05")
    assert (d.probability, d.delay_s) == (0.1, 0.05)
    c = parse_fault("cut:ecu1:150-200.5")
    assert (c.start_s, c.end_s, str(c)) == (150.0, 200.5, "cut:ecu1:150-200.5")
    assert parse_fault("drop:p1:1").probability == 1.0


@pytest.mark.parametrize("text, fragment", [
    ("drop:p9:0.05", "unknown channel 'p9' (known: nmt, sync, p1, p2"),
    ("drop:p1:1.5", "probability must be in [0, 1], got 1.5"),
    ("drop:p1:-0.1", "probability must be in [0, 1]"),
    ("drop:p1:nan", "probability must be in [0, 1]"),
    ("drop:p1:often", "probability 'often' is not a number"),
    ("explode:p1:0.1", "unknown kind 'explode' (known: drop, delay, duplicate"),
    ("drop:p1", "expected KIND:TARGET:ARG"),
    ("drop::0.1", "expected KIND:TARGET:ARG"),
    ("drop:p1:0.1:2", "expected KIND:TARGET:ARG"),
    ("drop:0x999:0.1", "unknown CAN ID '0x999': not in the DBC"),
    ("drop:0xZZ:0.1", "bad CAN ID '0xZZ'"),
    ("cut:p1:1-2", "cut needs a role"),
    ("cut:ecu1:200-150", "T0 < T1"),
    ("cut:ecu1:150", "cut needs an interval T0-T1"),
    ("cut:ecu1:-1-5", "cut start"),
    ("cut:ecu1:1-inf", "cut end must be a finite number"),
    ("delay:pos:0.1", "delay needs P@SECONDS"),
    ("delay:pos:0.1@0", "delay must be > 0 s"),
    ("delay:pos:2@0.1", "probability must be in [0, 1], got 2"),
    ("delay:pos:0.1@soon", "delay 'soon' is not a number"),
    ("drop:p1:0.1@0.05", "drop takes a probability"),
])
def test_parse_bad(text: str, fragment: str) -> None:
    with pytest.raises(FaultSpecError) as exc:
        parse_fault(text)
    msg = str(exc.value)
    assert msg.startswith(f"fault {text!r}: ")
    assert fragment in msg


def test_argtype_keeps_the_message() -> None:
    import argparse

    assert fault_argtype("drop:p1:0.05") == "drop:p1:0.05"
    with pytest.raises(argparse.ArgumentTypeError, match="unknown channel 'p9'"):
        fault_argtype("drop:p9:0.05")


def test_fault_params_from_mapping() -> None:
    fp = from_mapping(FaultParams, {"specs": ["drop:p1:0.05", "cut:ecu1:1-2"], "seed": 7},
                      "s.toml.faults")
    assert fp.specs == ("drop:p1:0.05", "cut:ecu1:1-2")
    assert [s.kind for s in fp.parsed()] == ["drop", "cut"]
    assert fp.seed_for(1) == 7 and FaultParams().seed_for(3) == 3
    assert fp.with_specs(["corrupt:*:0.01"]).specs[-1] == "corrupt:*:0.01"
    assert fp.active and not FaultParams().active
    with pytest.raises(ConfigError, match=r"s\.toml\.faults: specs\[1\]: fault 'drop:p9:0.1': "
                                          r"unknown channel 'p9'"):
        from_mapping(FaultParams, {"specs": ["drop:p1:0.1", "drop:p9:0.1"]}, "s.toml.faults")
    with pytest.raises(ConfigError, match="unknown key 'spec'"):
        from_mapping(FaultParams, {"spec": []}, "s.toml.faults")


# --- who applies what ------------------------------------------------------------------------


def test_roles_match_dphil_roles() -> None:
    from dphil.run.roles import ROLES as R

    assert R == ROLES


@pytest.mark.parametrize("channel, role", [
    ("p1", "controller"), ("beta6", "controller"), ("fb3", "ecu3"), ("pos", "plant"),
    ("sync", "plant"), ("hb_ecu2", "ecu2"), ("hb_controller", "controller"),
    ("ack_plant", "plant"), ("ack_ecu6", "ecu6"), ("fb9", None), ("nope", None),
])
def test_sender_of(channel: str, role: str | None) -> None:
    assert sender_of(channel) == role


def test_faults_for_role() -> None:
    specs = ["drop:p1:0.1", "drop:fb3:0.1", "drop:pos:0.1", "drop:0x181:0.1",
             "corrupt:*:0.01", "cut:ecu1:1-2", "delay:ecu2:0.1@0.1", "drop:hb_ecu4:0.5",
             "drop:ack_controller:0.1"]
    got = {r: [str(s) for s in faults_for_role(specs, r, CODEC)] for r in ROLES}
    assert got["controller"] == ["drop:p1:0.1", "corrupt:*:0.01", "drop:ack_controller:0.1"]
    assert got["ecu1"] == ["drop:0x181:0.1", "corrupt:*:0.01", "cut:ecu1:1-2"]
    assert got["ecu2"] == ["corrupt:*:0.01", "delay:ecu2:0.1@0.1"]
    assert got["ecu3"] == ["drop:fb3:0.1", "corrupt:*:0.01"]
    assert got["ecu4"] == ["corrupt:*:0.01", "drop:hb_ecu4:0.5"]
    assert got["plant"] == ["drop:pos:0.1", "corrupt:*:0.01"]
    with pytest.raises(ValueError, match="unknown role"):
        faults_for_role(specs, "ecu7")


def test_wrap_bus_only_when_needed(pair: Pair) -> None:
    assert wrap_bus(pair.tx, "plant", ["drop:p1:0.5"], 1) is pair.tx
    fb = wrap_bus(pair.tx, "controller", ["drop:p1:0.5"], 1)
    pair.buses.insert(0, fb)
    assert isinstance(fb, FaultyBus) and fb.inner is pair.tx


# --- drop: rate and determinism --------------------------------------------------------------


def _dropped(pair: Pair, seed: int, n: int, p: float = 0.05, arb: int = 0x101,
             noise: int | None = None) -> set[int]:
    fb = pair.faulty(pair.tx, "controller", [f"drop:0x{arb:X}:{p}", "drop:p2:0.5"], seed)
    for i in range(n):
        fb.send(frame(arb, i))
        if noise is not None:  # traffic on another, faulty channel in between
            fb.send(frame(noise, i))
    got = {index(m) for m in pair.received() if m.arbitration_id == arb}
    assert fb.injected.count("dropped", CODEC.channel_of(arb)) == n - len(got)
    return set(range(n)) - got


def test_drop_rate_binomial(pair: Pair) -> None:
    n, p = 10_000, 0.05
    k = len(_dropped(pair, 1, n, p))
    sd = math.sqrt(n * p * (1 - p))
    assert abs(k - n * p) < 5 * sd, k


def test_drop_deterministic() -> None:
    runs = {}
    for name, seed, noise in [("a", 1, None), ("b", 1, None), ("c", 2, None), ("d", 1, 0x102)]:
        p = Pair()
        try:
            runs[name] = _dropped(p, seed, 2000, noise=noise)
        finally:
            p.close()
    assert runs["a"] == runs["b"]  # same seed: the same frames
    assert runs["a"] != runs["c"]  # another seed: others
    assert runs["a"] == runs["d"]  # independent of another channel's traffic and faults


def test_drop_independent_of_role_and_spec_order(pair: Pair) -> None:
    a = pair.faulty(pair.tx, "controller", ["drop:p1:0.3", "corrupt:p3:0.5"], 5)
    b_inner = pair.other()
    b = pair.faulty(b_inner, "controller", ["corrupt:p3:0.5", "drop:p1:0.3"], 5)
    for i in range(500):
        a.send(frame(0x101, i))
    got_a = {index(m) for m in pair.received()}
    for i in range(500):
        b.send(frame(0x101, i))
    got_b = {index(m) for m in pair.received() if m.arbitration_id == 0x101}
    assert got_a == got_b


# --- corrupt ---------------------------------------------------------------------------------


def _bits(a: bytes, b: bytes) -> int:
    return sum(bin(x ^ y).count("1") for x, y in zip(a, b))


def test_corrupt_flips_one_bit_and_crc_catches_it(pair: Pair) -> None:
    fb = pair.faulty(pair.tx, "controller", ["corrupt:p1:1"], 3)
    sent = commands(3000)
    for m in sent:
        fb.send(m)
    got = pair.received()
    assert len(got) == len(sent)
    rx = fresh()
    positions = set()
    for s, r in zip(sent, got):
        assert _bits(bytes(s.data), bytes(r.data)) == 1
        positions.add(next(i * 8 + j for i in range(4) for j in range(8)
                           if (s.data[i] ^ r.data[i]) >> j & 1))
        assert rx.decode(r).status is DecodeStatus.CRC_ERROR
    assert positions == set(range(32))  # every payload bit gets hit
    assert fb.injected.count("corrupted", "p1") == len(sent)


def test_corrupt_never_applies_a_changed_value(pair: Pair) -> None:
    """Partial corruption on commands, position and feedback: a frame is either applied with
    exactly the value that was sent, or rejected."""
    tx = fresh()
    plant_bus = pair.other()
    ecu_bus = pair.other()
    ctrl = pair.faulty(pair.tx, "controller", ["corrupt:*:0.3"], 11)
    plant = pair.faulty(plant_bus, "plant", ["corrupt:*:0.3"], 11)
    ecu = pair.faulty(ecu_bus, "ecu2", ["corrupt:*:0.3"], 11)
    listener = pair.other()
    expect = []
    for i in range(1500):
        for bus, msg in ((ctrl, Command("p3", 0.5 * math.cos(i / 50))),
                         (plant, PositionMeasurement(i * 0.01, -i * 0.02, (i * 0.7) % 360)),
                         (ecu, ThrusterFeedback(2, 0.3, 1.0e4 + i, 10.0, 1))):
            f = tx.encode(msg, i * DT)
            expect.append((bytes(f.data), tx.quantize(msg)))
            bus.send(f)
    rx = fresh()
    statuses: dict[DecodeStatus, int] = {}
    got = pair.received(listener)
    assert len(got) == len(expect)
    for r, (data, value) in zip(got, expect):
        res = rx.decode(r)
        statuses[res.status] = statuses.get(res.status, 0) + 1
        if res.ok:  # (an intact frame may still be rejected: a gap after CRC errors)
            assert bytes(r.data) == data and res.message == value
    assert statuses[DecodeStatus.CRC_ERROR] == sum(
        b.injected.count("corrupted") for b in (ctrl, plant, ecu))
    assert statuses[DecodeStatus.CRC_ERROR] > 1000


# --- duplicate, reorder, delay ---------------------------------------------------------------


def test_duplicate_is_repeated(pair: Pair) -> None:
    fb = pair.faulty(pair.tx, "controller", ["duplicate:p1:1"], 1)
    for m in commands(20):
        fb.send(m)
    rx = fresh()
    statuses = [rx.decode(m).status for m in pair.received()]
    assert statuses == [DecodeStatus.OK, DecodeStatus.REPEATED] * 20
    assert fb.injected.count("duplicated", "p1") == 20


def test_reorder_swaps_with_the_next_frame_of_the_id(pair: Pair) -> None:
    fb = pair.faulty(pair.tx, "controller", ["reorder:p1:1"], 1)
    for i in range(6):
        fb.send(frame(0x101, i))
        fb.send(frame(0x102, 100 + i))  # other IDs pass straight through
    order = [index(m) for m in pair.received() if m.arbitration_id == 0x101]
    assert order == [1, 0, 3, 2, 5, 4]
    assert fb.injected.count("reordered", "p1") == 3


def test_reorder_detected_by_the_counters(pair: Pair) -> None:
    fb = pair.faulty(pair.tx, "controller", ["reorder:p1:1"], 1)
    for m in commands(4):
        fb.send(m)
    rx = fresh()
    statuses = [rx.decode(m).status for m in pair.received()]
    assert DecodeStatus.WRONG_SEQUENCE in statuses


def test_reorder_released_by_poll_after_max_hold(pair: Pair) -> None:
    clock = Clock()
    fb = pair.faulty(pair.tx, "controller", ["reorder:p1:1"], 1, clock=clock,
                   reorder_max_hold_s=0.05)
    fb.send(frame(0x101, 0))
    for k in range(1, 5):
        clock.k = k
        assert fb.poll() == 0
    clock.k = 5
    assert fb.poll() == 1
    assert [index(m) for m in pair.received()] == [0]


@pytest.mark.parametrize("start", [0, 3, 7, 29])
def test_delay_releases_at_the_right_sim_time(pair: Pair, start: int) -> None:
    clock = Clock()
    fb = pair.faulty(pair.tx, "plant", ["delay:pos:1@0.05"], 1, clock=clock)
    clock.k = start
    fb.send(frame(0x120, 7, start * DT))
    assert fb.held == 1
    for k in range(start, start + 5):
        clock.k = k
        fb.poll()
        assert pair.received() == [], k
    clock.k = start + 5
    assert fb.poll() == 1
    got = pair.received()
    assert [index(m) for m in got] == [7]
    assert got[0].timestamp == pytest.approx((start + 5) * DT)  # on the wire when released
    assert fb.held == 0 and fb.injected.count("delayed", "pos") == 1


def test_delay_released_by_a_later_send_and_without_clock(pair: Pair) -> None:
    fb = pair.faulty(pair.tx, "controller", ["delay:p1:1@0.02"], 1)  # time from timestamps
    fb.send(frame(0x101, 0, 0.0))
    fb.send(frame(0x102, 1, 0.01))
    fb.send(frame(0x102, 2, 0.02))
    assert [index(m) for m in pair.received()] == [1, 0, 2]


def test_release_all(pair: Pair) -> None:
    fb = pair.faulty(pair.tx, "controller", ["delay:p1:1@5", "reorder:p2:1"], 1)
    fb.send(frame(0x101, 0))
    fb.send(frame(0x102, 1))
    assert pair.received() == [] and fb.held == 2
    assert fb.release_all() == 2 and fb.held == 0
    assert sorted(index(m) for m in pair.received()) == [0, 1]


# --- cut -------------------------------------------------------------------------------------


def test_cut_blocks_both_directions_only_inside_the_interval(pair: Pair) -> None:
    clock = Clock()
    ecu = pair.faulty(pair.tx, "ecu1", ["cut:ecu1:1-2", "cut:ecu2:0-5"], 1, clock=clock)
    ctrl = pair.other()
    sent_in = []
    for k in range(300):
        clock.k = k
        ecu.send(frame(0x181, k, k * DT))
        ctrl.send(frame(0x101, k, k * DT))
        if k % 10 == 0:  # lockstep traffic is never cut
            ctrl.send(frame(0x681, k, k * DT))
        for m in pair.received(ecu):
            sent_in.append((m.arbitration_id, index(m)))
    out = [index(m) for m in pair.received() if m.arbitration_id == 0x181]
    inside = set(range(100, 200))
    assert set(out) == set(range(300)) - inside
    got_cmd = {i for a, i in sent_in if a == 0x101}
    assert got_cmd == set(range(300)) - inside
    assert {i for a, i in sent_in if a == 0x681} == set(range(0, 300, 10))
    assert ecu.injected.count("cut_tx", "fb1") == 100
    assert ecu.injected.count("cut_rx", "p1") == 100
    assert ecu.discarded_rx == 100
    assert not ecu.cut_active(0.99) and ecu.cut_active(1.0) and not ecu.cut_active(2.0)


def test_cut_rx_with_blocking_recv(pair: Pair) -> None:
    clock = Clock()
    clock.k = 150
    ecu = pair.faulty(pair.tx, "ecu1", ["cut:ecu1:1-2"], 1, clock=clock)
    ctrl = pair.other()
    ctrl.send(frame(0x101, 1))
    assert ecu.recv(timeout=0.02) is None
    clock.k = 200
    ctrl.send(frame(0x101, 2))
    m = ecu.recv(timeout=1.0)
    assert m is not None and index(m) == 2


# --- bus errors ------------------------------------------------------------------------------


def test_enobufs_raises_and_nothing_is_sent(pair: Pair) -> None:
    fb = pair.faulty(pair.tx, "controller", ["enobufs:p1:1"], 1)
    with pytest.raises(can.CanOperationError) as exc:
        fb.send(frame(0x101, 0))
    assert exc.value.error_code == errno.ENOBUFS
    assert pair.received() == []
    fb.send(frame(0x102, 1))  # other channels unaffected
    assert len(pair.received()) == 1
    assert fb.injected.count("enobufs", "p1") == 1


def test_busport_retries_enobufs_and_goes_on(pair: Pair, monkeypatch) -> None:
    import dphil.canbus.port

    monkeypatch.setattr(dphil.canbus.port, "SEND_RETRY_PAUSE_S", 0.0)
    fb = pair.faulty(pair.tx, "controller", ["enobufs:p1:0.5"], 4)
    port = BusPort(node=None, bus=fb, codec=fresh())  # type: ignore[arg-type]
    for i in range(200):
        port.send([Command("p1", 0.001 * i)], i * DT)
    got = pair.received()
    assert port.stats.sent == len(got)
    assert port.stats.send_retries == fb.injected.count("enobufs")
    assert port.stats.sent + port.stats.send_failed == 200
    assert port.stats.send_retries > 100


def test_error_frames_on_the_virtual_bus(pair: Pair) -> None:
    fb = pair.faulty(pair.tx, "controller", ["errorframe:p1:1"], 1)
    fb.send(frame(0x101, 0))
    got = pair.received()
    assert [m.is_error_frame for m in got] == [True, False]
    assert got[0].arbitration_id == ERROR_FRAME_ID and not got[0].is_extended_id
    assert fb.report()["error_frames_on"] == "tx"
    port = BusPort(node=None, bus=pair.rx, codec=fresh())  # type: ignore[arg-type]
    assert port.dispatch(got[0]) is None and port.stats.error_frames == 1


def test_error_frames_on_the_receive_side(pair: Pair) -> None:
    fb = pair.faulty(pair.tx, "controller", ["errorframe:p1:1"], 1, error_frames="rx",
                   can_filters=[{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
    fb.send(frame(0x101, 0))
    assert [m.is_error_frame for m in pair.received()] == [False]
    m = fb.recv(0)
    assert m is not None and m.is_error_frame  # bypasses the ID filters, like SocketCAN
    assert fb.recv(0) is None and fb.injected_rx == 1


def test_filters_pass_to_the_inner_bus(pair: Pair) -> None:
    fb = pair.faulty(pair.rx, "plant", ["drop:pos:0.5"], 1,
                   can_filters=[{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
    assert pair.rx.filters == fb.filters and fb.filters[0]["can_id"] == 0x181
    pair.tx.send(frame(0x181, 1))
    pair.tx.send(frame(0x101, 2))
    pair.tx.send(frame(0x181, 3))
    got = []
    while (m := fb.recv(0.05)) is not None:
        got.append(index(m))
    assert got == [1, 3]
    fb.set_filters(None)
    assert pair.rx.filters is None


def test_passthrough_and_shutdown(pair: Pair) -> None:
    fb = pair.faulty(pair.tx, "controller", ["drop:p1:0.1"], 1)
    assert "faulty controller" in fb.channel_info
    assert fb.state == pair.tx.state and fb.protocol == pair.tx.protocol
    fb.shutdown()
    fb.shutdown()  # idempotent


# --- counters --------------------------------------------------------------------------------


def test_report_is_json_and_events_capped(pair: Pair) -> None:
    fb = pair.faulty(pair.tx, "controller", ["drop:p1:1", "duplicate:p2:1"], 1, max_events=10)
    for i in range(30):
        fb.send(frame(0x101, i, i * DT))
        fb.send(frame(0x102, i, i * DT))
    rep = json.loads(json.dumps(fb.report()))
    assert rep["totals"]["dropped"] == 30 and rep["totals"]["duplicated"] == 30
    assert rep["channels"]["p1"] == {"dropped": 30} and rep["channels"]["p2"] == {
        "duplicated": 30}
    assert len(rep["events"]) == 10 and rep["events_total"] == 60
    assert rep["events"][0] == [0.0, "dropped", "p1", 0x101]
    assert rep["specs"] == ["drop:p1:1", "duplicate:p2:1"]


def test_sim_only_frames_only_when_named(pair: Pair) -> None:
    fb = pair.faulty(pair.tx, "controller", ["drop:*:1", "drop:controller:1"], 1)
    ack = fresh().encode(SimAck(int(NodeId.CONTROLLER), 3))
    fb.send(ack)
    fb.send(frame(0x101, 0))
    assert [m.arbitration_id for m in pair.received()] == [ack.arbitration_id]
    named = pair.faulty(pair.other(), "controller", ["drop:ack_controller:1"], 1)
    named.send(ack)
    assert pair.received() == []


def test_take_sent_matches_the_wire(pair: Pair) -> None:
    fb = pair.faulty(pair.tx, "controller", ["drop:p1:0.3", "duplicate:p1:0.3",
                                           "errorframe:p2:0.2", "reorder:p2:0.3"], 9,
                   track_sent=True)
    for i in range(300):
        fb.send(frame(0x101 + i % 2, i, i * DT))
    fb.release_all()
    sent = fb.take_sent()
    got = pair.received()
    assert [(m.arbitration_id, bytes(m.data), m.is_error_frame) for m in sent] == [
        (m.arbitration_id, bytes(m.data), m.is_error_frame) for m in got]
    assert fb.take_sent() == []


# --- anything goes ---------------------------------------------------------------------------

_TARGETS = ["*", "p1", "p2", "beta6", "pos", "fb1", "sync", "hb_controller", "0x101",
            "controller", "plant", "ecu1"]
_spec = st.one_of(
    st.builds(lambda k, t, p: f"{k}:{t}:{p}",
              st.sampled_from([k for k in KINDS if k not in ("cut", "delay")]),
              st.sampled_from(_TARGETS), st.floats(0, 1)),
    st.builds(lambda t, p, d: f"delay:{t}:{p}@{d}", st.sampled_from(_TARGETS),
              st.floats(0, 1), st.floats(0.001, 0.2)),
    st.builds(lambda r, a, b: f"cut:{r}:{min(a, b)}-{max(a, b) + 0.01}",
              st.sampled_from([*ROLES, "*"]), st.floats(0, 1), st.floats(0, 1)),
)
_IDS = [0x010, 0x101, 0x102, 0x107, 0x120, 0x181, 0x681, 0x701, 0x702, 0x711, 0x7FF]


@settings(max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(specs=st.lists(_spec, max_size=6), seed=st.integers(0, 2**32),
       role=st.sampled_from(ROLES), mode=st.sampled_from(["auto", "rx"]),
       traffic=st.lists(st.tuples(st.sampled_from(_IDS), st.integers(0, 8)), max_size=60))
def test_any_faults_never_raise_but_enobufs(specs, seed, role, mode, traffic) -> None:
    for s in specs:  # the generated text round-trips through the parser
        assert str(parse_fault(str(parse_fault(s)))) == str(parse_fault(s))
    p = Pair()
    try:
        clock = Clock()
        fb = p.faulty(p.tx, role, specs, seed, clock=clock, error_frames=mode,
                       track_sent=True)
        other = p.other()
        for k, (arb, dlc) in enumerate(traffic):
            clock.k = k * 3
            fb.poll()
            msg = can.Message(arbitration_id=arb, is_extended_id=False, data=bytes(range(dlc)),
                              timestamp=clock())
            try:
                fb.send(msg)
            except can.CanOperationError as exc:
                assert exc.error_code == errno.ENOBUFS
            other.send(frame(0x186, k))  # traffic to the node (cut on RX)
            while fb.recv(0) is not None:
                pass
        fb.release_all()
        assert len(fb.take_sent()) == sum(m.arbitration_id != 0x186 for m in p.received())
        json.dumps(fb.report())
    finally:
        p.close()


@given(st.text(max_size=30))
def test_parse_never_raises_anything_else(text: str) -> None:
    try:
        spec = parse_fault(text)
    except FaultSpecError:
        return
    assert isinstance(spec, FaultSpec) and parse_fault(str(spec)) == spec
