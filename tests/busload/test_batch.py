"""BlockMeter: frames accounted a block at a time give the meter's per-frame figures, frame for
frame, whatever the mix of frames, bad ones included."""

from __future__ import annotations

import json
import math

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.busload.batch import BlockMeter
from dphil.busload.meter import BusLoadMeter
from tests.support.examples import examples


@st.composite
def _frame(draw: st.DrawFn, t: float) -> can.Message:
    kind = draw(st.sampled_from(["std", "std", "ext", "remote", "error", "fd", "raw_dlc",
                                 "bad_id", "bad_time"]))
    ext = kind == "ext"
    arb = draw(st.integers(0, 0x1FFFFFFF if ext else 0x7FF))
    data = draw(st.binary(max_size=8))
    if kind == "remote":
        return can.Message(timestamp=t, arbitration_id=arb, is_extended_id=False,
                           is_remote_frame=True, dlc=draw(st.integers(0, 8)))
    if kind == "error":
        return can.Message(timestamp=t, is_error_frame=True)
    if kind == "fd":
        return can.Message(timestamp=t, arbitration_id=arb, is_extended_id=False, is_fd=True,
                           bitrate_switch=draw(st.booleans()),
                           data=draw(st.sampled_from([b"", bytes(12), bytes(range(64))])))
    if kind == "raw_dlc":  # 8 data bytes, DLC 9..15 (a classical frame's raw DLC)
        return can.Message(timestamp=t, arbitration_id=arb, is_extended_id=False,
                           dlc=draw(st.integers(9, 15)), data=bytes(8))
    if kind == "bad_id":  # an 11-bit frame whose ID needs 29 bits: counted, not accounted
        return can.Message(timestamp=t, arbitration_id=0x800 + arb, is_extended_id=False,
                           data=data)
    stamp = math.nan if kind == "bad_time" else t
    return can.Message(timestamp=stamp, arbitration_id=arb, is_extended_id=ext, data=data)


@st.composite
def _frames(draw: st.DrawFn) -> list[can.Message]:
    gaps = draw(st.lists(st.floats(0.0, 0.02), max_size=120))
    t, out = 1.0, []
    for gap in gaps:
        t += gap
        out.append(draw(_frame(t)))
    return out


def _figures(meter: BusLoadMeter) -> tuple[str, int, int, int]:
    report = meter.report()
    return (json.dumps(report.data, sort_keys=True), meter.error_frames, meter.listener_errors,
            meter.frames)


@given(frames=_frames(), block=st.integers(1, 40), stuffing=st.sampled_from(
    ["exact", "worst", "none"]))
@settings(max_examples=examples(120), deadline=None)
def test_blocks_give_the_per_frame_figures(frames, block, stuffing):
    one, blocks = BusLoadMeter(stuffing=stuffing), BusLoadMeter(stuffing=stuffing)
    batched = BlockMeter(blocks, block)
    for msg in frames:
        one.on_message_received(msg)
        batched.on_message_received(msg)
    batched.stop()
    assert _figures(blocks) == _figures(one)


def test_frames_wait_for_their_block_and_a_flush():
    meter = BusLoadMeter()
    batched = BlockMeter(meter, block=3)
    msgs = [can.Message(timestamp=1.0 + i * 0.01, arbitration_id=0x120, data=bytes([i]))
            for i in range(4)]
    for msg in msgs[:2]:
        batched.on_message_received(msg)
    assert meter.frames == 0  # gathered, not accounted yet
    batched.on_message_received(msgs[2])
    assert meter.frames == 3  # a full block
    batched.on_message_received(msgs[3])
    batched.on_message_received(can.Message(timestamp=1.05, is_error_frame=True))
    assert meter.frames == 4 and meter.error_frames == 1  # another kind flushes first
