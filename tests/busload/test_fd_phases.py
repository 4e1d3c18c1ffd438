"""CAN FD with bit-rate switch: the data phase counts at the data bitrate (ISO 11898-1), checked
against a frame laid out bit by bit here, independently of dphil.canbus.framebits."""

from __future__ import annotations

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dphil.busload.meter import BusLoadMeter
from dphil.canbus.framebits import fd_phase_bits, frame_bits


def _bits(value: int, n: int) -> list[int]:
    return [(value >> (n - 1 - i)) & 1 for i in range(n)]


def reference(arb: int, data: bytes) -> tuple[int, int]:
    """(nominal, data-phase) bit times of an 11-bit FD frame with BRS, up to 16 data bytes."""
    assert len(data) in (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16)
    dlc = {12: 9, 16: 10}.get(len(data), len(data))
    arbitration = [0, *_bits(arb, 11), 0, 0, 1, 0, 1]  # SOF ID RRS IDE FDF res BRS
    rest = [0, *_bits(dlc, 4), *[b for byte in data for b in _bits(byte, 8)]]  # ESI DLC data
    stuffed_nominal = stuffed_data = 0
    run_bit, run = None, 0
    stream = arbitration + rest
    for pos, bit in enumerate(stream):
        run = run + 1 if bit == run_bit else 1
        run_bit = bit
        if run == 5 and pos < len(stream) - 1:  # a stuff bit follows (not after the last bit)
            if pos < len(arbitration) - 1:
                stuffed_nominal += 1
            else:
                stuffed_data += 1
            run_bit, run = 1 - bit, 1
    crc_field = 4 + 17 + 6  # stuff count, CRC-17, fixed stuff bits (<= 16 bytes)
    nominal = len(arbitration) + stuffed_nominal + 1 + 2 + 7 + 3  # CRC delim, ACK, EOF, IFS
    return nominal, len(rest) + stuffed_data + crc_field


@given(st.integers(0, 0x7FF), st.sampled_from([0, 1, 3, 8, 12, 16]).flatmap(
    lambda n: st.binary(min_size=n, max_size=n)))
def test_phases_equal_a_frame_laid_out_by_hand(arb, data):
    assert fd_phase_bits(arb, data) == reference(arb, data)
    assert sum(reference(arb, data)) == frame_bits(arb, data, is_fd=True, bitrate_switch=True)


def test_load_at_500k_2m_is_the_bus_time_of_the_frames():
    arb, data = 0x123, bytes(range(8))
    nominal, data_phase = reference(arb, data)
    seconds_per_frame = nominal / 500_000 + data_phase / 2_000_000
    meter = BusLoadMeter(bitrate=500_000, data_bitrate=2_000_000)
    n = 101
    for k in range(n):  # 101 frames, 10 ms apart: 1.00 s
        meter.add_message(can.Message(timestamp=k * 0.01, arbitration_id=arb, data=data,
                                      is_fd=True, bitrate_switch=True, is_extended_id=False))
    rep = meter.report().data
    assert rep["total"]["bits"] == n * (nominal + data_phase)  # bits stay bits
    assert rep["total"]["load_pct"] == pytest.approx(100 * n * seconds_per_frame / 1.0)
    assert rep["data_bitrate"] == 2_000_000 and "data bitrate" in rep["fd_model"]
    plain = BusLoadMeter(bitrate=500_000)  # without --data-bitrate: every bit nominal
    for k in range(n):
        plain.add_message(can.Message(timestamp=k * 0.01, arbitration_id=arb, data=data,
                                      is_fd=True, bitrate_switch=True, is_extended_id=False))
    assert plain.report().data["total"]["load_pct"] > rep["total"]["load_pct"]


def test_data_bitrate_below_nominal_is_refused():
    with pytest.raises(ValueError, match="data bitrate"):
        BusLoadMeter(bitrate=500_000, data_bitrate=250_000)
