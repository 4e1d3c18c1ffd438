"""The vectorised candump reader and bit counter equal the line parser and frame_bits, frame for
frame (bits, IDs, timestamps), bad line for bad line, on any text and at any chunk size."""

from __future__ import annotations

import json
import random
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dphil.busload import vectorised
from dphil.busload.meter import BusLoadMeter, read_candump, read_candump_lines
from dphil.busload.report import to_json
from dphil.busload.vbits import classical_bits, fd_bits
from dphil.canbus.framebits import FD_LENGTHS, Stuffing, fd_phase_bits, frame_bits
from tests.busload.framelog import FrameLog
from tests.support.examples import examples

TMP = settings(
    max_examples=examples(80), deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


# --- bits -----------------------------------------------------------------------------------------


@settings(max_examples=examples(60), deadline=None)
@given(
    ext=st.booleans(),
    n=st.integers(0, 8),
    ids=st.lists(st.integers(0, 0x1FFFFFFF), min_size=1, max_size=40),
    seed=st.integers(0, 2**32 - 1),
    mode=st.sampled_from(list(Stuffing)),
)
def test_classical_bits_equal_frame_bits(
    ext: bool, n: int, ids: list[int], seed: int, mode: Stuffing
) -> None:
    rng = np.random.default_rng(seed)
    arb = np.array([i if ext else i & 0x7FF for i in ids], dtype=np.int64)
    data = rng.integers(0, 256, (len(ids), n), dtype=np.uint8)
    data[0] = 0  # long runs of equal bits: the most stuff bits
    if len(ids) > 1:
        data[1] = 0xFF
    got = classical_bits(arb, ext, data, mode)
    want = [frame_bits(int(a), bytes(d), is_extended=ext, stuffing=mode) for a, d in zip(arb, data)]
    assert got.tolist() == want


@settings(max_examples=examples(80), deadline=None)
@given(
    ext=st.booleans(),
    n=st.sampled_from(FD_LENGTHS),
    ids=st.lists(st.integers(0, 0x1FFFFFFF), min_size=1, max_size=30),
    seed=st.integers(0, 2**32 - 1),
    mode=st.sampled_from(list(Stuffing)),
)
def test_fd_bits_equal_frame_bits_and_the_data_phase(
    ext: bool, n: int, ids: list[int], seed: int, mode: Stuffing
) -> None:
    rng = np.random.default_rng(seed)
    arb = np.array([i if ext else i & 0x7FF for i in ids], dtype=np.int64)
    brs, esi = rng.random(len(ids)) < 0.5, rng.random(len(ids)) < 0.5
    data = rng.integers(0, 256, (len(ids), n), dtype=np.uint8)
    data[0] = 0
    if len(ids) > 1:
        data[1] = 0xFF
    total, data_phase = fd_bits(arb, ext, brs, esi, data, mode)
    for i, (a, d) in enumerate(zip(arb.tolist(), data, strict=True)):
        want = frame_bits(a, bytes(d), is_extended=ext, is_fd=True, bitrate_switch=bool(brs[i]),
                          error_state_indicator=bool(esi[i]), stuffing=mode)
        assert total[i] == want
        if brs[i]:  # the data phase is only defined with a bit-rate switch
            _, phase = fd_phase_bits(a, bytes(d), is_extended=ext,
                                     error_state_indicator=bool(esi[i]), stuffing=mode)
            assert data_phase[i] == phase


def test_classical_bits_refuses_nine_bytes() -> None:
    with pytest.raises(ValueError, match="9 data bytes"):
        classical_bits(np.zeros(1, dtype=np.int64), False, np.zeros((1, 9), dtype=np.uint8))


# --- lines ----------------------------------------------------------------------------------------


@st.composite
def simple_lines(draw: st.DrawFn) -> str:
    """Lines of the shape the vectorised reader handles, and near misses of it."""
    ts = draw(st.one_of(
        st.floats(0, 2e9, allow_nan=False).map(lambda t: f"{t:.6f}"),
        st.from_regex(r"\A[0-9]{0,17}\.?[0-9]{0,9}\Z"),
        st.sampled_from(["0", ".5", "5.", "1e3", "-1.5", "9" * 16, "1" * 17, "1" * 18, ""]),
    ))
    iface = draw(st.sampled_from(["vcan0", "can1", "x", "a)b", "c#d", "v\u00e9", "t\tx", ""]))
    width = draw(st.sampled_from([3, 3, 8, 8, 1, 2, 4, 5, 7, 9]))
    ident = f"{draw(st.integers(0, 16**width - 1)):0{width}X}"
    if draw(st.booleans()):
        ident = ident.lower()
    data = draw(st.binary(max_size=9)).hex()
    if draw(st.booleans()):
        data = data.upper()
    tail = draw(st.sampled_from(["", "", "", " R", " T", " r", " t", " x", "  ", " R T"]))
    return f"({ts}) {iface} {ident}#{data}{tail}"


@st.composite
def fd_lines(draw: st.DrawFn) -> str:
    """CAN FD lines (``ID##<flags><data>``, any length up to 65 bytes, valid or not) and near
    misses of them."""
    width = draw(st.sampled_from([3, 3, 8, 8, 2, 9]))
    ident = f"{draw(st.integers(0, 16**width - 1)):0{width}X}"
    flags = draw(st.sampled_from([*"0123456789abcdefABCDEF", "g", "", "##"]))
    data = draw(st.binary(max_size=65)).hex()
    if draw(st.booleans()):
        data = data.upper()
    if draw(st.integers(0, 9)) == 0:
        data = data[:-1]  # an odd number of hex digits
    tail = draw(st.sampled_from(["", "", " R", " t", " x"]))
    ts = draw(st.sampled_from(["1.5", "1700000000.123456", "2", "", "1e3"]))
    return f"({ts}) {draw(st.sampled_from(['can0', 'c#d']))} {ident}##{flags}{data}{tail}"


OTHER = st.sampled_from([
    "(1.0) vcan0 123##1112233", "(1.0) vcan0 123##0", "(1.0) vcan0 12345678##3" + "ab" * 12,
    "(1.0) vcan0 123#R", "(1.0) vcan0 123#R8_F", "(1.0) vcan0 123#R5",
    "(1.0) vcan0 20000080#0000000000000000", "(1.0) vcan0 40000123#00",
    "(1.0) vcan0 123#1122334455667788_9", "(1.0) vcan0 123#1122334455667788_Z",
    "(1.0) vcan0 923#00", "(1.0)  vcan0 123#00", " (1.0) vcan0 123#00", "(nan) vcan0 123#00",
    "(1e13) vcan0 123#00", "(1.0) vcan0 123#0", "garbage", "", "   ", "\x00\x01",
])

LINES = st.lists(st.one_of(simple_lines(), fd_lines(), OTHER, st.text(max_size=30)),
                 max_size=40)


def _both(path: Path, data_bitrate: float | None = None) -> tuple[tuple[object, ...], ...]:
    """(frames, error frames, bad lines, examples, frame lists, report) of both readers."""
    out = []
    for reader in (read_candump, read_candump_lines):
        meter = BusLoadMeter(windows=(0.01, 1.0), data_bitrate=data_bitrate)
        log = FrameLog(meter)
        frames = reader(path, meter)
        report = json.loads(to_json(meter.report().data))
        out.append((frames, meter.frames, meter.error_frames, meter.bad_lines,
                    meter.bad_line_examples, log.ts, log.keys, log.bits, report))
    return out[0], out[1]


@TMP
@given(lines=LINES, eol=st.sampled_from(["\n", "\r\n"]), last=st.booleans(),
       chunk=st.sampled_from([1 << 21, 64, 7]), data_bitrate=st.sampled_from([None, 2e6]))
def test_vectorised_reader_equals_the_line_parser(
    tmp_path: Path, lines: list[str], eol: str, last: bool, chunk: int,
    data_bitrate: float | None,
) -> None:
    lines = [ln.replace("\r", " ").replace("\n", " ") for ln in lines]
    path = tmp_path / "any.log"
    path.write_bytes((eol.join(lines) + (eol if last else "")).encode("utf-8"))
    with mock.patch.object(vectorised, "CHUNK_BYTES", chunk):
        fast, slow = _both(path, data_bitrate)
    assert fast == slow


def test_random_logs_of_common_lines_equal_frame_for_frame(tmp_path: Path) -> None:
    rnd = random.Random(7)
    lines, t = [], 1_700_000_000.0
    for _ in range(3000):
        t += rnd.uniform(0, 0.002)
        ext = rnd.random() < 0.3
        ident = f"{rnd.randrange(1 << 29):08X}" if ext else f"{rnd.randrange(0x800):03X}"
        data = rnd.randbytes(rnd.randrange(9)).hex()
        lines.append(f"({t:.6f}) can{rnd.randrange(2)} {ident}#{data}")
    path = tmp_path / "r.log"
    path.write_text("\n".join(lines) + "\n")
    with mock.patch.object(vectorised, "CHUNK_BYTES", 4096):
        fast, slow = _both(path)
    assert fast == slow
    assert fast[1] == 3000 and fast[3] == 0
    assert fast[5] == [float(ln[1:ln.index(")")]) for ln in lines]  # timestamps as float()


@pytest.mark.parametrize("mode", list(Stuffing))
def test_random_fd_logs_equal_frame_for_frame(tmp_path: Path, mode: Stuffing) -> None:
    """CAN FD lines of every length (padded on the wire) and flag, now vectorised too."""
    rnd = random.Random(11)
    lines, t = [], 1_700_000_000.0
    for _ in range(1000):
        t += rnd.uniform(0, 0.002)
        ext = rnd.random() < 0.5
        ident = f"{rnd.randrange(1 << 29):08X}" if ext else f"{rnd.randrange(0x800):03X}"
        data = rnd.choice([rnd.randbytes(rnd.randrange(65)), bytes(rnd.randrange(65)),
                           b"\xff" * rnd.randrange(65)]).hex()
        sep = "#" if rnd.random() < 0.2 else f"##{rnd.randrange(16):X}"
        lines.append(f"({t:.6f}) can0 {ident}{sep}{data[:16] if sep == '#' else data}")
    path = tmp_path / "fd.log"
    path.write_text("\n".join(lines) + "\n")
    for data_bitrate in (None, 2e6, 250e3):
        out = []
        for reader in (read_candump, read_candump_lines):
            meter = BusLoadMeter(bitrate=250e3, stuffing=mode, data_bitrate=data_bitrate)
            log = FrameLog(meter)
            reader(path, meter)
            out.append((meter.bad_lines, log.ts, log.keys, log.bits, to_json(meter.report().data)))
        assert out[0] == out[1]
        assert out[0][0] == 0


def test_a_lone_carriage_return_is_a_line_break_as_for_python(tmp_path: Path) -> None:
    path = tmp_path / "cr.log"
    path.write_bytes(b"(1.0) vcan0 123#00\r(2.0) vcan0 123#01\n(3.0) vcan0 12Z#00\n")
    fast, slow = _both(path)
    assert fast == slow
    assert fast[1] == 2 and fast[4][0].startswith(f"{path}:3: ")


@pytest.mark.parametrize("digits", ["1234567890.123456", "9007199254740.993", "0.1", "123.",
                                    "00012.5000", "999999999999.999"])
def test_timestamps_are_the_doubles_float_gives(tmp_path: Path, digits: str) -> None:
    path = tmp_path / "t.log"
    path.write_text(f"({digits}) vcan0 123#00\n")
    meter = BusLoadMeter()
    log = FrameLog(meter)
    read_candump(path, meter)
    if float(digits) <= 1e12:
        assert log.ts == [float(digits)]
    else:
        assert meter.bad_lines == 1


def test_timestamps_beyond_the_range_are_bad_lines(tmp_path: Path) -> None:
    path = tmp_path / "big.log"
    path.write_text("(1e308) vcan0 123#00\n(-1e308) vcan0 123#00\n(2000000000000.0) x 1#00\n"
                    "(5.0) vcan0 123#00\n")
    meter = BusLoadMeter()
    assert read_candump(path, meter) == 1
    assert meter.bad_lines == 3 and "more than 1e+12 s" in meter.bad_line_examples[0]
    assert json.loads(to_json(meter.report().data))["total"]["frames"] == 1
