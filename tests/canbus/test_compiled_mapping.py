"""The compiled MappedCodec (dphil.canbus.mapping_compiled) against the reference path
(compiled=False), on the example vendor bus (29-bit IDs, big-endian position, value maps) and
on test_mapping's small layout (11-bit IDs, CRC in byte 6, counter without CRC, a negative
scale): the same frames, sender state, errors, decode results and statistics."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.canbus import e2e
from dphil.canbus.codec import EncodeError
from dphil.canbus.mapping import MappedCodec
from dphil.protocol.messages import (
    CHANNELS,
    Command,
    Heartbeat,
    NmtState,
    NodeId,
    PositionMeasurement,
    ThrusterFeedback,
    ThrusterStatus,
)
from tests.canbus.test_mapping import SMALL_DBC, SMALL_MAPPING
from tests.support.examples import examples

ROOT = Path(__file__).resolve().parents[2]
LAYOUTS = {
    "example": (cantools.database.load_file(str(ROOT / "examples/realbus/thrusters.dbc"),
                                            strict=True),
                tomllib.loads((ROOT / "examples/realbus/mapping.toml").read_text())),
    "small": (cantools.database.load_string(SMALL_DBC, strict=True),
              tomllib.loads(SMALL_MAPPING)),
}


def pair(layout: str) -> tuple[MappedCodec, MappedCodec]:
    db, tables = LAYOUTS[layout]
    return MappedCodec(db, tables, layout), MappedCodec(db, tables, layout, compiled=False)


def outcome(fn: Any, *args: Any) -> tuple[str, Any]:
    try:
        value = fn(*args)
    except Exception as exc:
        return "raises", (type(exc), str(exc))
    if isinstance(value, can.Message):
        value = (value.timestamp, value.arbitration_id, value.is_extended_id, value.is_fd,
                 value.dlc, bytes(value.data))
    return "ok", value


def test_every_mapped_message_is_compiled() -> None:
    for layout in LAYOUTS:
        fast, _ = pair(layout)
        assert set(fast.sources) == {s.name for s in fast._specs.values()}
        assert set(fast._encoders) == set(fast._by_key), layout


number = st.one_of(
    st.floats(-1.2, 1.2), st.floats(-400.0, 400.0), st.floats(-4e6, 4e6), st.floats(),
    st.integers(-3, 3), st.sampled_from([np.float64(0.5), np.float32(0.25), True, -0.0,
                                         1e300, -1e307, 1.7e308, 2.0**1001, np.int64(-1),
                                         "0.5", None, 1j, [0.5], 10**400]))
status = st.one_of(st.integers(-1, 17), st.sampled_from([*ThrusterStatus, 1.0, 0.5, np.int64(1),
                                                         np.float32(2.0), "1", None, True]))
messages = st.one_of(
    st.builds(Command, st.sampled_from(CHANNELS), number),
    st.builds(ThrusterFeedback, st.integers(1, 6), number, number, number, status),
    st.builds(PositionMeasurement, number, number, number),
    st.builds(Heartbeat, st.sampled_from(list(NodeId)).map(int),
              st.one_of(st.sampled_from(list(NmtState)).map(int), st.integers(-1, 130))),
)


@settings(max_examples=examples(60))
@given(st.sampled_from(sorted(LAYOUTS)), st.lists(messages, min_size=1, max_size=15))
def test_encode_quantize_and_sender_state_equal_the_reference(layout: str,
                                                             msgs: list[Any]) -> None:
    fast, ref = pair(layout)
    for msg in msgs:
        got = outcome(fast.quantize, msg)
        assert got == outcome(ref.quantize, msg), msg
        assert got[0] == "ok" or issubclass(got[1][0], EncodeError), (msg, got)
        got = outcome(fast.encode, msg, 0.5)
        assert got == outcome(ref.encode, msg, 0.5), msg
        assert got[0] == "ok" or issubclass(got[1][0], EncodeError), (msg, got)
        for arb, spec in fast._specs.items():
            assert spec.state == ref._specs[arb].state


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@pytest.mark.parametrize("value", [1e300, -1e300, 2.0**1001, -1e307, 1.7e308])
def test_huge_values_give_the_reference_outcome_never_an_overflow(layout: str,
                                                                  value: float) -> None:
    fast, ref = pair(layout)
    for msg in (*(Command(ch, value) for ch in CHANNELS),
                *(ThrusterFeedback(n, 0.0, value, value, 1) for n in (1, 6)),
                PositionMeasurement(value, value, value), PositionMeasurement(0.0, 0.0, value)):
        for fn, args in (("quantize", (msg,)), ("encode", (msg, 0.5))):
            got = outcome(getattr(fast, fn), *args)
            assert got == outcome(getattr(ref, fn), *args), msg
            assert got[0] == "ok" or issubclass(got[1][0], EncodeError), got


def _payload(codec: MappedCodec, arb: int, data: bytes, counter: int | None) -> bytes:
    """``data`` cut to the message's length, with the counter set and a valid CRC."""
    spec = codec._specs[arb]
    buf = bytearray(data.ljust(spec.length, b"\0")[:spec.length])
    if counter is not None and spec.counter is not None:
        sig = spec.cmsg.get_signal_by_name(spec.counter)
        raw = dict(spec.cmsg.decode(bytes(buf), decode_choices=False, scaling=False))
        raw[spec.counter] = counter % (1 << sig.length)
        buf = bytearray(spec.cmsg.encode(raw, scaling=False, strict=False))
    if spec.crc_byte is not None:
        head = bytes((spec.data_id & 0xFF, spec.data_id >> 8))
        buf[spec.crc_byte] = e2e.crc8_sae_j1850(
            head + bytes(buf[:spec.crc_byte]) + bytes(buf[spec.crc_byte + 1:]))
    return bytes(buf)


@st.composite
def frames(draw: Any, codec: MappedCodec) -> can.Message:
    ids = sorted(codec._specs)
    arb = draw(st.one_of(st.sampled_from(ids), st.integers(0, 2**29 - 1)))
    data = draw(st.binary(max_size=9))
    if arb in codec._specs and draw(st.booleans()):
        data = _payload(codec, arb, draw(st.binary(min_size=8, max_size=8)),
                        draw(st.one_of(st.none(), st.integers(0, 15))))
    spec = codec._specs.get(arb)
    ext = spec.extended if spec is not None and draw(st.booleans()) else draw(st.booleans())
    return can.Message(arbitration_id=arb, data=data, is_extended_id=ext,
                       is_remote_frame=draw(st.booleans()) and draw(st.booleans()),
                       is_fd=draw(st.booleans()) and draw(st.booleans()),
                       is_error_frame=draw(st.booleans()) and draw(st.booleans()), check=False)


@settings(max_examples=examples(60))
@given(st.sampled_from(sorted(LAYOUTS)), st.data())
def test_decode_equals_the_reference_on_any_frame(layout: str, data: Any) -> None:
    fast, ref = pair(layout)
    for frame in data.draw(st.lists(frames(fast), min_size=1, max_size=30)):
        got, want = fast.decode(frame), ref.decode(frame)
        assert got == want, frame
    assert fast.stats.to_dict() == ref.stats.to_dict()


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_round_trips_use_the_generated_path(layout: str) -> None:
    """Plain messages never reach the reference encoder, and decode as the reference does."""
    db, tables = LAYOUTS[layout]
    slow: list[Any] = []

    class Counting(MappedCodec):
        def _encode_reference(self, msg: Any, timestamp: float = 0.0) -> can.Message:
            slow.append(msg)
            return super()._encode_reference(msg, timestamp)

    tx, rx, ref = Counting(db, tables), MappedCodec(db, tables), MappedCodec(db, tables,
                                                                            compiled=False)
    rng = np.random.default_rng(3)
    sent = 0
    for _ in range(300):
        for (cls, key) in sorted(tx._by_key, key=str):
            msg = _plain(cls, key, rng)
            frame = tx.encode(msg)
            sent += 1
            assert rx.decode(frame) == ref.decode(frame)
    assert not slow and sent > 300
    assert rx.stats.to_dict() == ref.stats.to_dict()


def _plain(cls: type, key: Any, rng: np.random.Generator) -> Any:
    """A message inside every layout's ranges, with plain float and int values."""
    def u(lo: float, hi: float) -> float:
        return float(rng.uniform(lo, hi))

    if cls is Command:
        return Command(key, u(-0.8, 0.8) if key != "beta6" else u(-180, 180))
    if cls is ThrusterFeedback:
        return ThrusterFeedback(key, u(-1, 1), u(-6e4, 6e4), u(-180, 180),
                                int(ThrusterStatus.READY))
    if cls is PositionMeasurement:
        return PositionMeasurement(u(-500, 500), u(-500, 500), u(0, 360))
    return Heartbeat(key, int(NmtState.OPERATIONAL))
