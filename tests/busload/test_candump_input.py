"""candump bad input: raw DLCs (len8_dlc), flag bits in IDs, huge lines, any text at all."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dphil.busload.meter import BusLoadMeter, analyse_log, read_candump
from dphil.canbus.framebits import frame_bits
from tests.busload.framelog import recorded
from tests.support.examples import examples

TMP = settings(
    max_examples=examples(60), deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


# --- an independent reference: the bit list SOF..CRC written out, stuffed bit by bit ----------


def _bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - i)) & 1 for i in range(width)]


def _reference_exact(can_id: int, ext: bool, remote: bool, dlc_field: int, data: bytes) -> int:
    if ext:
        head = [0, *_bits(can_id >> 18, 11), 1, 1, *_bits(can_id & 0x3FFFF, 18), int(remote), 0, 0]
    else:
        head = [0, *_bits(can_id, 11), int(remote), 0, 0]
    body = head + _bits(dlc_field, 4)
    if not remote:
        body += [b for byte in data for b in _bits(byte, 8)]
    crc = 0
    for b in body:
        fb = b ^ (crc >> 14) & 1
        crc = (crc << 1) & 0x7FFF
        crc ^= 0x4599 if fb else 0
    body += _bits(crc, 15)
    stuffed, last, run = 0, None, 0
    for b in body:
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            stuffed += 1
            last, run = 1 - b, 1
    return len(body) + stuffed + 13  # CRC delimiter, ACK, ACK delimiter, EOF 7, IFS 3


def _one(tmp_path: Path, line: str, **kwargs: object) -> BusLoadMeter:
    log = tmp_path / "one.log"
    log.write_text(line + "\n")
    return analyse_log(log, **kwargs)


def _bits_of(tmp_path: Path, line: str, **kwargs: object) -> tuple[BusLoadMeter, list[int]]:
    log = tmp_path / "one.log"
    log.write_text(line + "\n")
    meter, frames = recorded(log, **kwargs)
    return meter, frames.bits


# --- raw DLC 9..15 ------------------------------------------------------------------------------


def test_raw_dlc_changes_the_bits_of_the_example_in_the_issue(tmp_path: Path) -> None:
    data = bytes.fromhex("1122334455667788")
    plain, plain_bits = _bits_of(tmp_path, "(1.0) vcan0 123#1122334455667788")
    raw9, raw9_bits = _bits_of(tmp_path, "(1.0) vcan0 123#1122334455667788_9")
    assert plain.bad_lines == raw9.bad_lines == 0
    assert plain_bits == [112] == [_reference_exact(0x123, False, False, 8, data)]
    assert raw9_bits == [111] == [_reference_exact(0x123, False, False, 9, data)]


@settings(
    max_examples=examples(150), deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    ext=st.booleans(),
    can_id=st.integers(0, 0x1FFFFFFF),
    data=st.binary(min_size=8, max_size=8),
    dlc=st.integers(9, 15),
    lower=st.booleans(),
)
def test_raw_dlc_field_goes_into_the_bit_pattern(
    tmp_path: Path, ext: bool, can_id: int, data: bytes, dlc: int, lower: bool
) -> None:
    can_id = can_id if ext else can_id & 0x7FF
    ident = f"{can_id:08X}" if ext else f"{can_id:03X}"
    digit = f"{dlc:x}" if lower else f"{dlc:X}"
    meter, bits = _bits_of(tmp_path, f"(5.0) can0 {ident}#{data.hex().upper()}_{digit}")
    assert meter.bad_lines == 0 and meter.frames == 1
    assert bits == [_reference_exact(can_id, ext, False, dlc, data)]
    for mode in ("none", "worst"):  # lengths without stuffing do not depend on the DLC field
        _, other = _bits_of(tmp_path, f"(5.0) can0 {ident}#{data.hex()}_{digit}", stuffing=mode)
        assert other == [frame_bits(can_id, data, is_extended=ext, stuffing=mode)]


@pytest.mark.parametrize(("rest", "dlc"), [("R8_F", 15), ("R8_9", 9), ("r8_c", 12), ("R", 0)])
def test_remote_frame_with_raw_dlc_accepted(tmp_path: Path, rest: str, dlc: int) -> None:
    meter, bits = _bits_of(tmp_path, f"(1.0) vcan0 2A5#{rest}")
    assert meter.bad_lines == 0 and meter.frames == 1
    assert bits == [_reference_exact(0x2A5, False, True, dlc, b"")]


BAD_RAW = [
    "123#1122334455667788_Z",  # not a hex digit
    "123#1122334455667788_8",  # 8 is not a raw DLC
    "123#1122334455667788_0",
    "123#1122334455667788_",  # nothing after the underscore
    "123#1122334455667788_9A",  # two digits
    "123#1122334455667788_9_9",
    "123#11223344556677_9",  # raw DLC after 7 bytes
    "123#_9",
    "123#R5_F",  # raw DLC of a remote frame needs R8
    "123#R8_8",
    "123#R8_Z",
    "123#R8_",
]


@pytest.mark.parametrize("frame", BAD_RAW)
def test_bad_raw_dlc_is_a_bad_line(tmp_path: Path, frame: str) -> None:
    meter = _one(tmp_path, f"(1.0) vcan0 {frame}")
    assert (meter.frames, meter.error_frames, meter.bad_lines) == (0, 0, 1)
    example = meter.bad_line_examples[0]
    assert example.startswith(f"{tmp_path / 'one.log'}:1: ")
    assert "allowed" in example or "not hex" in example


# --- CAN IDs with flag bits ---------------------------------------------------------------------


@settings(
    max_examples=examples(100), deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(st.integers(0x20000000, 0xFFFFFFFF))
def test_id_flag_bits_are_a_bad_line_not_masked(tmp_path: Path, can_id: int) -> None:
    meter = _one(tmp_path, f"(1.0) vcan0 {can_id:08X}#0011")
    if can_id & 0xE0000000 == 0x20000000:  # the error flag alone: an error frame
        assert (meter.frames, meter.error_frames, meter.bad_lines) == (0, 1, 0)
    else:
        assert (meter.frames, meter.error_frames, meter.bad_lines) == (0, 0, 1)
        assert f"CAN ID '{can_id:08X}' has flag bits" in meter.bad_line_examples[0]
        assert "1FFFFFFF" in meter.bad_line_examples[0]


def test_highest_29_bit_id_is_still_a_frame(tmp_path: Path) -> None:
    meter = _one(tmp_path, "(1.0) vcan0 1FFFFFFF#00")
    assert (meter.frames, meter.bad_lines) == (1, 0)
    assert meter.report().data["ids"][0]["arbitration_id"] == 0x1FFFFFFF


# --- huge lines ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "line",
    [
        "(1.0) vcan0 123#" + "A" * 10_000_001,  # 10 MB of data
        "(1.0) vcan0 123#" + "Z" * 10_000_000,
        "(1.0) vcan0 " + "7" * 10_000_000 + "#00",  # 10 MB of CAN ID
        "(" + "1" * 10_000_000 + " vcan0 123#00",  # 10 MB of timestamp
        "(1.0) vcan0 123##1" + "0" * 10_000_000,  # 10 MB of CAN FD data
    ],
)
def test_a_huge_bad_line_is_cut_when_echoed(tmp_path: Path, line: str) -> None:
    meter = _one(tmp_path, line)
    assert meter.bad_lines == 1
    (example,) = meter.report().data["bad_line_examples"]
    assert len(example) < 300
    assert "characters)" in example  # says how long the echoed text really was


def test_bad_line_reason_is_cut_whatever_the_reader() -> None:
    meter = BusLoadMeter()
    meter.bad_line("x.asc:3", "ValueError: " + "Q" * 1_000_000)
    assert (
        len(meter.bad_line_examples[0]) < 300 and "1000012 characters" in meter.bad_line_examples[0]
    )


# --- any text: never raises, every line counted once --------------------------------------------

CANDUMPISH = st.from_regex(
    r"\A\((-?[0-9]{1,3}\.[0-9]{0,6}|nan|inf|x)\) (vcan0|can1)"
    r" [0-9A-Fa-fZ]{0,9}#{0,3}[0-9A-Fa-fRrZ_]{0,20}( [RTx])?\Z"
)


@TMP
@given(st.lists(st.one_of(CANDUMPISH, st.text(max_size=40)), max_size=30))
def test_every_line_is_a_frame_an_error_frame_or_a_bad_line(
    tmp_path: Path, lines: list[str]
) -> None:
    lines = [ln.replace("\r", " ").replace("\n", " ") for ln in lines]
    log = tmp_path / "any.log"
    log.write_text("".join(f"{ln}\n" for ln in lines), encoding="utf-8")
    meter = BusLoadMeter()
    frames = read_candump(log, meter)
    with log.open(encoding="utf-8") as fh:  # a line as Python's text files split them
        nonblank = sum(1 for ln in fh if ln.split())
    assert frames == meter.frames + meter.error_frames
    assert meter.frames + meter.error_frames + meter.bad_lines == nonblank
    assert meter.listener_errors == 0
    meter.report()
