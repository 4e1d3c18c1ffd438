"""E2E CRC-8 and alive-counter classification."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dphil.canbus import e2e
from dphil.canbus.e2e import AliveCounter, CounterChecker, E2EStatus


def _crc8_bitwise(data: bytes) -> int:
    """Plain bit-by-bit CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF)."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def test_crc8_check_value() -> None:
    assert e2e.crc8_sae_j1850(b"123456789") == 0x4B
    assert e2e.crc8_sae_j1850(b"") == 0x00


@given(st.binary(max_size=64))
def test_crc8_matches_bitwise(data: bytes) -> None:
    assert e2e.crc8_sae_j1850(data) == _crc8_bitwise(data)


def test_crc8_matches_crccheck() -> None:
    crccheck = pytest.importorskip("crccheck.crc")
    for data in (b"123456789", bytes(range(40)), b"\xff" * 7):
        assert e2e.crc8_sae_j1850(data) == crccheck.Crc8SaeJ1850.calc(data)


@given(st.integers(0, 0xFFFF), st.binary(min_size=2, max_size=8), st.integers(0, 14))
def test_protect_then_check(data_id: int, payload: bytes, counter: int) -> None:
    frame = e2e.protect(data_id, bytearray(payload), counter)
    assert e2e.crc_ok(data_id, frame)
    assert e2e.counter_of(frame) == counter
    expected = _crc8_bitwise(bytes([data_id & 0xFF, data_id >> 8]) + bytes(frame[1:]))
    assert frame[0] == expected
    # another data ID (a misrouted frame) or one flipped bit is caught
    assert not e2e.crc_ok(data_id ^ 0x0100, frame)
    flipped = bytearray(frame)
    flipped[-1] ^= 0x01
    assert not e2e.crc_ok(data_id, flipped)


def test_protect_rejects_bad_counter() -> None:
    with pytest.raises(ValueError, match="alive counter"):
        e2e.protect(1, bytearray(4), 15)


def test_alive_counter_wraps_at_15() -> None:
    c = AliveCounter()
    assert [c.next() for _ in range(17)] == [*range(15), 0, 1]


def test_classification_sequence() -> None:
    ch = CounterChecker(max_delta=3)
    assert ch.check(5).status is E2EStatus.INITIAL
    assert ch.check(6).status is E2EStatus.OK
    assert ch.check(6).status is E2EStatus.REPEATED
    r = ch.check(9)
    assert (r.status, r.lost) == (E2EStatus.OK_SOME_LOST, 2)
    assert ch.check(14).status is E2EStatus.WRONG_SEQUENCE
    assert ch.check(0).status is E2EStatus.OK  # resynchronised on 14; 14 -> 0 wraps
    assert ch.check(15).status is E2EStatus.ERROR
    assert ch.check(1).status is E2EStatus.OK


@given(st.integers(0, 14), st.integers(1, 14), st.integers(1, 14))
def test_delta_classification(start: int, delta: int, max_delta: int) -> None:
    ch = CounterChecker(max_delta=max_delta)
    ch.check(start)
    r = ch.check((start + delta) % 15)
    if delta == 1:
        assert r.status is E2EStatus.OK
    elif delta <= max_delta:
        assert r.status is E2EStatus.OK_SOME_LOST and r.lost == delta - 1
    else:
        assert r.status is E2EStatus.WRONG_SEQUENCE
    assert r.status.accepted == (delta <= max_delta)


def test_check_frame_and_max_delta_validation() -> None:
    ch = CounterChecker()
    frame = e2e.protect(0xD101, bytearray(4), 3)
    assert ch.check_frame(0xD101, frame).status is E2EStatus.INITIAL
    assert ch.check_frame(0xD102, frame).status is E2EStatus.ERROR
    with pytest.raises(ValueError):
        CounterChecker(max_delta=15)
