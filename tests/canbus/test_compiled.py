"""The compiled Codec (dphil.canbus.compiled) against the reference path (compiled=False):
the same frames, quantised messages, errors, decode results and statistics, for valid and
invalid messages and for random frames (random payloads, payloads with a valid CRC)."""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.canbus import codegen, e2e
from dphil.canbus.codec import Codec, DecodeStatus, EncodeError
from dphil.canbus.decoding import CodecStats
from dphil.protocol.messages import (
    CHANNELS,
    Command,
    Heartbeat,
    NmtCommand,
    NmtState,
    NodeId,
    PositionMeasurement,
    SimAck,
    SimSync,
    ThrusterFeedback,
)
from tests.support.examples import examples

CODEC = Codec.from_dbc()
DB = CODEC.db
IDS = sorted(CODEC._by_id)


def pair(max_delta: int = e2e.DEFAULT_MAX_DELTA) -> tuple[Codec, Codec]:
    return Codec(DB, max_delta), Codec(DB, max_delta, compiled=False)


def outcome(fn: Any, *args: Any) -> tuple[str, Any]:
    """What a call gives: ("ok", value) or ("raises", exception type and text)."""
    try:
        value = fn(*args)
    except Exception as exc:
        return "raises", (type(exc), str(exc))
    if isinstance(value, can.Message):  # can.Message has no __eq__: compare what it carries
        value = (value.timestamp, value.arbitration_id, value.is_extended_id, value.is_fd,
                 value.is_remote_frame, value.dlc, bytes(value.data), type(value.data))
    return "ok", value


def test_every_dphil_message_is_compiled() -> None:
    fast = Codec(DB)
    assert len(fast.sources) == len(fast._by_id) == 32
    assert set(fast._encoders) == set(fast._quantizers) == set(fast._by_key)
    for name, text in fast.sources.items():
        assert text.count("\ndef ") + text.startswith("def ") == 3, name  # decode, encode, q.
        compile(text, name, "exec")  # readable Python, on its own


def test_code_is_compiled_once_per_process() -> None:
    Codec(DB)
    before = len(codegen._CODE)
    Codec(DB)
    assert len(codegen._CODE) == before


# --- messages: encode byte for byte, quantize, errors ------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
number = st.one_of(
    st.floats(-2e6, 2e6), st.floats(-1.5, 1.5), finite, st.floats(),  # nan, inf
    st.integers(-5, 5), st.integers(-2**40, 2**40), st.booleans(),
    st.sampled_from([np.float64(0.25), np.float32(0.5), -0.0, 180.0, -180.0, 359.995, 1e-9,
                     1e300, -1e307, 1.7e308, 2.0**1001]),  # angles: wrapped or EncodeError
    st.sampled_from([np.int64(1), np.float16(0.5), 10**400, "0.5", None, 1j, [0.5]]),
)
integer = st.one_of(st.integers(-3, 300), st.integers(-2**33, 2**33), st.sampled_from(
    [*NmtState, 1.0, 2.5, True, np.int64(5), np.float32(4.0), float("nan"), "5", None, 10**400]))
node = st.one_of(st.sampled_from(list(NodeId)), st.integers(0, 0x80))
messages = st.one_of(
    st.builds(Command, st.sampled_from([*CHANNELS, "p7"]), number),
    st.builds(ThrusterFeedback, st.integers(0, 7), number, number, number, integer),
    st.builds(PositionMeasurement, number, number, number),
    st.builds(SimSync, integer),
    st.builds(SimAck, node, integer),
    st.builds(Heartbeat, node, integer),
    st.builds(NmtCommand, integer, integer),
)


@settings(max_examples=examples(100))
@given(st.lists(messages, min_size=1, max_size=20))
def test_encode_and_quantize_equal_the_reference(msgs: list[Any]) -> None:
    fast, ref = pair()
    for msg in msgs:
        got = outcome(fast.quantize, msg)
        assert got == outcome(ref.quantize, msg), msg
        assert got[0] == "ok" or got[1][0] is EncodeError, (msg, got)
        for ts in (0.0, 1.25):
            got = outcome(fast.encode, msg, ts)
            assert got == outcome(ref.encode, msg, ts), msg
            assert got[0] == "ok" or got[1][0] is EncodeError, (msg, got)


HUGE = [1e300, -1e300, 2.0**1001, -1e307, 1.7e308, -1.7e308]


@pytest.mark.parametrize("value", HUGE)
def test_huge_values_give_the_reference_outcome_never_an_overflow(value: float) -> None:
    fast, ref = pair()
    for msg in (Command("beta6", value), Command("p1", value),
                ThrusterFeedback(1, 0.0, value, value, 1), PositionMeasurement(value, 0.0, value),
                PositionMeasurement(0.0, 0.0, value)):
        for fn in ("quantize", "encode"):
            got = outcome(getattr(fast, fn), msg)
            assert got == outcome(getattr(ref, fn), msg), msg
            assert got[0] == "ok" or got[1][0].__name__ == "EncodeError", got


valid = st.one_of(
    st.builds(Command, st.sampled_from(CHANNELS[:6]), st.floats(-1.0, 1.0)),
    st.builds(Command, st.just("beta6"), st.floats(-1e4, 1e4)),
    st.builds(ThrusterFeedback, st.integers(1, 6), st.floats(-1.0, 1.0), st.floats(-1e6, 1e6),
              st.floats(-720.0, 720.0), st.integers(0, 15)),
    st.builds(PositionMeasurement, st.floats(-1310.7, 1310.7), st.floats(-1310.7, 1310.7),
              st.floats(-720.0, 720.0)),
    st.builds(SimSync, st.integers(0, 2**32 - 1)),
    st.builds(SimAck, st.sampled_from(list(NodeId)).map(int), st.integers(0, 2**32 - 1)),
    st.builds(Heartbeat, st.sampled_from(list(NodeId)).map(int),
              st.sampled_from(list(NmtState)).map(int)),
    st.builds(NmtCommand, st.sampled_from([1, 2, 128, 129, 130]), st.integers(0, 127)),
)


@settings(max_examples=examples(100))
@given(st.lists(valid, min_size=1, max_size=30), st.data())
def test_valid_messages_round_trip_as_the_reference(msgs: list[Any], data: Any) -> None:
    """Frames of valid messages (some dropped, some repeated: counters skip and repeat) decode
    to equal results, and the statistics agree."""
    (ftx, frx), (rtx, rrx) = pair(), pair()
    for msg in msgs:
        f, r = ftx.encode(msg), rtx.encode(msg)
        assert outcome(lambda m: m, f) == outcome(lambda m: m, r)
        for _ in range(data.draw(st.sampled_from([1, 1, 1, 0, 2]))):  # sent, lost, repeated
            got, want = frx.decode(f), rrx.decode(r)
            assert got == want and hash(got) == hash(want) and repr(got) == repr(want)
            assert type(got) is type(want) and type(got.message) is type(want.message)
        assert frx.quantize(msg) == rrx.quantize(msg)
    assert frx.stats.to_dict() == rrx.stats.to_dict()
    assert frx.stats.total() == rrx.stats.total() and frx.stats.rejected() == rrx.stats.rejected()


# --- frames: random payloads, payloads with a valid CRC, every frame type ---------------------


def _frame(arb: int, data: bytes, ext: bool = False, rtr: bool = False, fd: bool = False,
           err: bool = False) -> can.Message:
    return can.Message(arbitration_id=arb, data=data, is_extended_id=ext, is_remote_frame=rtr,
                       is_fd=fd, is_error_frame=err, check=False)


def _with_crc(arb: int, data: bytes) -> bytes:
    """``data`` with dphil's E2E CRC in byte 0 (if the message is protected)."""
    spec = CODEC._by_id.get(arb)
    if spec is None or spec.data_id is None or len(data) < 2:
        return data
    out = bytearray(data)
    out[0] = e2e.e2e_crc(spec.data_id, out)
    return bytes(out)


frames = st.builds(
    _frame,
    st.one_of(st.sampled_from(IDS), st.integers(0, 0x7FF), st.integers(0, 2**29 - 1)),
    st.one_of(st.binary(max_size=9), st.binary(min_size=8, max_size=8), st.binary(max_size=64)),
    st.booleans(), st.booleans(), st.booleans(), st.booleans())
LENGTH = {arb: spec.length for arb, spec in CODEC._by_id.items()}
protected = st.sampled_from(IDS).flatmap(lambda arb: st.binary(
    min_size=LENGTH[arb], max_size=LENGTH[arb]).map(lambda d: _frame(arb, _with_crc(arb, d))))


@settings(max_examples=examples(100))
@given(st.lists(st.one_of(frames, protected, protected), min_size=1, max_size=40),
       st.integers(1, 14))
def test_decode_equals_the_reference_on_any_frame(seq: list[can.Message], max_delta: int
                                                  ) -> None:
    fast, ref = pair(max_delta)
    for i, frame in enumerate(seq):
        got, want = fast.decode(frame), ref.decode(frame)
        assert got == want, frame
        if i == len(seq) // 2:
            fast.reset_receiver()
            ref.reset_receiver()
    assert fast.stats.to_dict() == ref.stats.to_dict()


def test_valid_crc_payloads_reach_every_status() -> None:
    fast, ref = pair()
    rng = np.random.default_rng(7)
    seen = set()
    for _ in range(3000):
        arb = int(rng.choice(IDS))
        data = _with_crc(arb, rng.bytes(LENGTH[arb]))
        got, want = fast.decode(_frame(arb, data)), ref.decode(_frame(arb, data))
        assert got == want
        seen.add(got.status)
    assert {DecodeStatus.OK, DecodeStatus.OK_SOME_LOST, DecodeStatus.REPEATED,
            DecodeStatus.WRONG_SEQUENCE, DecodeStatus.OUT_OF_RANGE} <= seen


class _Weird:
    """A frame-like object whose data cannot become bytes."""

    arbitration_id = 0x101
    is_error_frame = is_extended_id = is_remote_frame = is_fd = False
    data = (1, 2, 300, 4)


@pytest.mark.parametrize("frame", [object(), None, _Weird(), _frame(0x101, b"")])
def test_garbage_decodes_as_the_reference(frame: Any) -> None:
    fast, ref = pair()
    assert fast.decode(frame) == ref.decode(frame)
    assert fast.stats.to_dict() == ref.stats.to_dict()


def test_an_invalid_max_delta_behaves_as_the_reference() -> None:
    fast, ref = pair(20)  # not compiled: the reference raises per frame, counted as such
    frame = Codec(DB).encode(Command("p1", 0.5))
    assert fast.decode(frame) == ref.decode(frame)
    assert fast.decode(frame).status is DecodeStatus.DECODE_ERROR


# --- the statistics' new layout gives the old report ---------------------------------------------


class _OldStats:
    """CodecStats as it was (nested defaultdicts), for comparison."""

    def __init__(self) -> None:
        self.counts: Any = defaultdict(lambda: defaultdict(int))
        self.lost: Any = defaultdict(int)

    def add(self, name: str, status: DecodeStatus, lost: int = 0) -> None:
        self.counts[name][status.value] += 1
        if lost:
            self.lost[name] += lost


@given(st.lists(st.tuples(st.sampled_from(["A", "B", "0x7FF"]), st.sampled_from(DecodeStatus),
                          st.integers(0, 3))))
def test_stats_report_as_before(adds: list[tuple[str, DecodeStatus, int]]) -> None:
    new, old = CodecStats(), _OldStats()
    for a in adds:
        new.add(*a)
        old.add(*a)
    assert new.counts == {k: dict(v) for k, v in old.counts.items()}
    assert dict(new.lost) == dict(old.lost)
    assert new.total() == len(adds)
    for status in DecodeStatus:
        assert new.total(status) == sum(c.get(status.value, 0) for c in old.counts.values())


def test_plain_messages_never_reach_the_reference() -> None:
    slow: list[Any] = []

    class Counting(Codec):
        def _encode_reference(self, msg: Any, timestamp: float = 0.0) -> can.Message:
            slow.append(msg)
            return super()._encode_reference(msg, timestamp)

        def _quantize_reference(self, msg: Any) -> Any:
            slow.append(msg)
            return super()._quantize_reference(msg)

    tx = Counting(DB)
    plain = [Command("p3", 0.25), Command("beta6", -179.0), ThrusterFeedback(2, -0.5, 3e5, 90.0, 1),
             PositionMeasurement(1.5, -2.5, 359.0), SimSync(7), SimAck(int(NodeId.ECU1), 7),
             Heartbeat(int(NodeId.PLANT), int(NmtState.OPERATIONAL)), NmtCommand(1, 0)]
    for msg in plain:
        tx.quantize(msg)
        tx.encode(msg)
    assert slow == []


def test_built_objects_are_the_frozen_dataclasses() -> None:
    """construct() fills a plain twin of the dataclass, then gives it the dataclass's class."""
    import dataclasses

    tx, rx = Codec(DB), Codec(DB)
    res = rx.decode(tx.encode(ThrusterFeedback(2, 0.5, 1e4, 10.0, 1)))
    for obj in (res, res.message, tx.quantize(Command("p1", 0.5))):
        assert dataclasses.is_dataclass(obj) and not hasattr(obj, "__dict__")
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(obj, dataclasses.fields(obj)[0].name, 0)
    assert res.message == tx.quantize(ThrusterFeedback(2, 0.5, 1e4, 10.0, 1))
    assert codegen.twin(DecodeStatus) is None  # not a dataclass: built by its class
