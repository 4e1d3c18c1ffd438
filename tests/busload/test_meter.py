"""Bus-load engine: fast candump parser vs python-can, bad lines, windows, Listener, formats."""

from __future__ import annotations

import random
import time
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.busload.meter import BusLoadMeter, Names, analyse_log, read_candump
from dphil.canbus.codec import Codec
from dphil.canbus.framebits import frame_bits, message_bits
from dphil.protocol.messages import Command, Heartbeat, NodeId, SimAck, SimSync
from dphil.resources import dbc_path
from tests.busload.framelog import FrameLog, recorded
from tests.support.examples import examples


def _variety(n: int = 300, seed: int = 3) -> list[can.Message]:
    rnd = random.Random(seed)
    msgs = []
    t = 1000.0
    for _ in range(n):
        t += rnd.uniform(0.0001, 0.01)
        kind = rnd.randrange(5)
        ext = kind == 1
        arb = rnd.randrange(0x20000000 if ext else 0x800)
        if kind == 2:
            msgs.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=arb,
                    is_extended_id=False,
                    is_remote_frame=True,
                    dlc=rnd.randrange(9),
                )
            )
        elif kind == 3:
            n_fd = rnd.choice([0, 5, 8, 12, 16, 20, 64])
            msgs.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=arb,
                    is_extended_id=False,
                    is_fd=True,
                    bitrate_switch=rnd.random() < 0.5,
                    error_state_indicator=rnd.random() < 0.2,
                    data=rnd.randbytes(n_fd),
                )
            )
        else:
            msgs.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=arb,
                    is_extended_id=ext,
                    data=rnd.randbytes(rnd.randrange(9)),
                )
            )
    return msgs


def _write_log(path: Path, msgs: list[can.Message]) -> None:
    with can.CanutilsLogWriter(str(path), channel="vcan0") as w:
        for m in msgs:
            w.on_message_received(m)


def _arrays(frames: FrameLog) -> tuple[list[float], list[int], list[int]]:
    return frames.ts, frames.bits, frames.keys


def test_fast_parser_equals_python_can(tmp_path: Path) -> None:
    log = tmp_path / "v.log"
    _write_log(log, _variety())
    fast, fast_frames = recorded(log, stuffing="exact")
    ref = BusLoadMeter(stuffing="exact")
    ref_frames = FrameLog(ref)
    for msg in can.CanutilsLogReader(str(log)):
        ref.on_message_received(msg)
    assert fast.bad_lines == 0 and ref.listener_errors == 0
    assert fast.frames == ref.frames == 300
    assert _arrays(fast_frames) == _arrays(ref_frames)
    assert fast.report().data["ids"] == ref.report().data["ids"]


def test_fast_parser_handles_rx_tx_suffix_and_error_frames(tmp_path: Path) -> None:
    log = tmp_path / "x.log"
    log.write_text(
        "(1.000000) can0 123#1122 R\n"
        "(1.001000) can0 12345678#R\n"
        "(1.002000) can0 20000080#0000000000000000\n"
        "(1.003000) can0 321#11223344556677AA_C T\n"
    )
    meter, frames = recorded(log)
    assert meter.bad_lines == 0
    assert meter.frames == 3 and meter.error_frames == 1
    bits = frames.bits
    assert bits[0] == frame_bits(0x123, b"\x11\x22")
    assert bits[1] == frame_bits(0x12345678, is_extended=True, is_remote=True, dlc=0)
    assert bits[2] == frame_bits(0x321, bytes.fromhex("11223344556677AA"))
    assert meter.report().data["error_frames"] == 1


BAD = [
    "(1.5) vcan0 123#11223",  # odd hex digits (truncated)
    "(1.6) vcan0 123#11ZZ",  # bad hex
    "garbage line",
    "(1.7) vcan0",  # truncated
    "(abc) vcan0 123#00",  # bad timestamp
    "1.8 vcan0 123#00",  # no parentheses
    "(1.9) vcan0 XYZ#00",  # bad ID
    "(2.0) vcan0 923#00",  # 11-bit ID out of range
    "(2.1) vcan0 123#001122334455667788",  # 9 bytes classical
    "(2.2) vcan0 123#R99",  # bad remote DLC
    "(2.3) vcan0 123##Z00",  # bad FD flags
    "(2.4) vcan0 1_3#00",  # underscore is not hex
]


def test_bad_lines_reported_counted_skipped(tmp_path: Path) -> None:
    log = tmp_path / "bad.log"
    good = ["(1.0) vcan0 101#00000000", "(3.0) vcan0 101#00000001"]
    log.write_text("\n".join([good[0], *BAD, good[1]]) + "\n")
    meter = analyse_log(log)
    assert meter.frames == 2
    assert meter.bad_lines == len(BAD)
    for i, example in enumerate(meter.bad_line_examples):
        assert example.startswith(f"{log}:{i + 2}: ")
    data = meter.report().data
    assert data["bad_lines"] == len(BAD) and data["duration_s"] == pytest.approx(2.0)


def _brute_peak(ts: np.ndarray, bits: np.ndarray, w: float) -> int:
    return max(int(bits[(ts >= t) & (ts < t + w)].sum()) for t in ts)


@settings(max_examples=examples(60), deadline=None)
@given(
    st.lists(st.tuples(st.floats(0, 5), st.integers(0, 8)), min_size=1, max_size=60),
    st.sampled_from([0.01, 0.1, 1.0]),
)
def test_peak_window_equals_brute_force(frames: list[tuple[float, int]], w: float) -> None:
    meter = BusLoadMeter(windows=(w,))
    for t, n in frames:
        meter.add_classical(t, 0x100 + n, False, False, n, bytes(n))
    data = meter.report().data
    ts = np.array(sorted(t for t, _ in frames))
    order = sorted(frames, key=lambda f: f[0])
    bits = np.array([frame_bits(0x100 + n, bytes(n)) for _, n in order])
    assert data["total"]["peak"][f"{w:g}s"]["bits"] == _brute_peak(ts, bits, w)


def test_statistics_and_command_channels() -> None:
    codec = Codec.from_dbc()
    meter = BusLoadMeter(bitrate=125_000, names=Names.from_dbc(dbc_path()))
    times = [0.0, 0.1, 0.3, 0.6, 1.0]
    expected_bits = 0
    for t in times:
        frame = codec.encode(Command("p2", t / 2), timestamp=t)
        expected_bits += message_bits(frame)
        meter.on_message_received(frame)
        meter.on_message_received(codec.encode(SimSync(int(t * 10)), timestamp=t))
    meter.on_message_received(codec.encode(Heartbeat(NodeId.ECU1, 5), timestamp=0.5))
    meter.on_message_received(codec.encode(SimAck(NodeId.ECU2, 1), timestamp=0.5))
    meter.on_message_received(
        can.Message(timestamp=0.7, arbitration_id=0x7F0, is_extended_id=False, data=b"\x01")
    )
    meter.on_message_received(can.Message(timestamp=0.8, is_error_frame=True))
    data = meter.report().data
    row = next(r for r in data["ids"] if r["arbitration_id"] == 0x102)
    assert (row["name"], row["channel"], row["frames"], row["TC"]) == ("Cmd_p2", "p2", 5, 5)
    assert row["bits"] == expected_bits
    assert row["load_pct"] == pytest.approx(100 * expected_bits / (125_000 * 1.0))
    assert row["interval_s"]["min"] == pytest.approx(0.1)
    assert row["interval_s"]["max"] == pytest.approx(0.4)
    assert row["interval_s"]["mean"] == pytest.approx(0.25)
    assert row["interval_s"]["jitter_s"] == pytest.approx(np.std([0.1, 0.2, 0.3, 0.4]))
    assert (row["TTI_min_s"], row["TTI_max_s"]) == (
        row["interval_s"]["min"],
        row["interval_s"]["max"],
    )
    raw = next(r for r in data["ids"] if r["arbitration_id"] == 0x7F0)
    assert raw["name"] == "0x7F0" and "TC" not in raw
    assert data["sim_only"]["frames"] == 6
    assert data["operational"]["frames"] == data["total"]["frames"] - 6 == 7
    assert data["error_frames"] == 1
    sync = next(c for c in data["channels"] if c["channel"] == "sync")
    assert sync["sim_only"] and sync["frames"] == 5


def test_listener_never_raises_and_records_errors() -> None:
    meter = BusLoadMeter()
    meter.on_message_received(object())  # type: ignore[arg-type]
    bad = can.Message(arbitration_id=1, data=bytes(8), is_extended_id=False)
    bad.data = bytearray(12)  # classical frame with 12 bytes
    meter.on_message_received(bad)
    meter.on_error(RuntimeError("bus went away"))
    assert meter.listener_errors == 3
    assert "bus went away" in meter.listener_error_examples[-1]


def test_listener_on_a_bus_with_notifier() -> None:
    meter = BusLoadMeter()
    channel = f"dphil-busload-{time.monotonic_ns()}"
    with (
        can.Bus(interface="virtual", channel=channel) as rx,
        can.Bus(interface="virtual", channel=channel) as tx,
    ):
        notifier = can.Notifier(rx, [meter], timeout=0.05)  # its stop waits one timeout
        try:
            for i in range(20):
                tx.send(
                    can.Message(arbitration_id=0x101, data=bytes([i]) * 4, is_extended_id=False)
                )
            deadline = time.monotonic() + 5.0
            while meter.frames < 20 and time.monotonic() < deadline:
                time.sleep(0.01)
        finally:
            notifier.stop()
    assert meter.frames == 20
    assert meter.report().data["ids"][0]["frames"] == 20


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_asc_and_blf_through_python_can(tmp_path: Path, suffix: str) -> None:
    msgs = [m for m in _variety(120, seed=5) if not m.is_fd]
    path = tmp_path / f"run{suffix}"
    with can.Logger(str(path)) as writer:
        for m in msgs:
            writer.on_message_received(m)
    meter = analyse_log(path)
    assert meter.frames == len(msgs) and meter.bad_lines == 0
    assert meter.report().data["total"]["bits"] == sum(message_bits(m) for m in msgs)


def test_asc_bad_lines_reported_and_skipped(tmp_path: Path) -> None:
    path = tmp_path / "g.asc"
    msgs = [
        can.Message(timestamp=0.1 * i, arbitration_id=0x101, is_extended_id=False, data=bytes(4))
        for i in range(10)
    ]
    with can.Logger(str(path)) as writer:
        for m in msgs:
            writer.on_message_received(m)
    lines = path.read_text().splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.strip()[:1].isdigit())
    lines.insert(first + 3, "   0.350000 1  1zz Rx d 8 GG HH")
    lines.insert(first + 6, "   0.650000 1  101 Rx d 4 00 0X 00 00")
    path.write_text("\n".join(lines) + "\n")
    meter = analyse_log(path)
    assert meter.frames == 10
    assert meter.bad_lines == 2
    assert meter.bad_line_examples[0].startswith(f"{path}:{first + 4}: ")
    assert meter.bad_line_examples[1].startswith(f"{path}:{first + 7}: ")


def test_missing_log_and_bad_settings(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="nope"):
        analyse_log(tmp_path / "nope.log")
    with pytest.raises(ValueError, match="bitrate"):
        BusLoadMeter(bitrate=0)
    with pytest.raises(ValueError, match="windows"):
        BusLoadMeter(windows=(0.0,))
    with pytest.raises(ValueError):
        BusLoadMeter(stuffing="sometimes")


def test_read_candump_speed_smoke(tmp_path: Path) -> None:
    log = tmp_path / "s.log"
    rnd = random.Random(1)
    log.write_text(
        "".join(
            f"({i * 1e-3:.6f}) vcan0 {0x100 + i % 16:03X}#{rnd.randbytes(8).hex()}\n"
            for i in range(20_000)
        )
    )
    meter = BusLoadMeter()
    assert read_candump(log, meter) == 20_000  # speed: bench/bench_busload.py
    meter.report()


def test_a_frame_torn_by_a_stop_signal_does_not_break_the_report():
    """Ctrl-C or SIGTERM can land between the appends of one frame in the meter's buffer;
    the report covers the whole frames (the torn one is dropped), it does not fail."""
    import can

    from dphil.busload.meter import BusLoadMeter

    meter = BusLoadMeter()
    for k in range(20):
        meter.on_message_received(can.Message(timestamp=0.01 * k, arbitration_id=0x100,
                                              data=b"\x01\x02", is_extended_id=False))
    meter._pending.ts.append(0.5)  # the next frame's timestamp, then the signal
    data = meter.report().data
    assert data["total"]["frames"] == 20
