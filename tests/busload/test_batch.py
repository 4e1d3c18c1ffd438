"""BlockMeter: frames accounted a block at a time give the meter's per-frame figures, frame for
frame, whatever the mix of frames, bad ones included."""

from __future__ import annotations

import json
import math

import can
import pytest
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
    # mostly forward, sometimes back: frames out of order, within the reorder margin or late
    gaps = draw(st.lists(st.one_of(st.floats(-0.004, 0.01), st.floats(-0.5, 0.0)), max_size=160))
    t, out = 1.0, []
    for gap in gaps:
        t += gap
        out.append(draw(_frame(t)))
    return out


def _figures(meter: BusLoadMeter) -> tuple[str, int, int, int, int]:
    late = meter.late_frames
    report = meter.report()
    return (json.dumps(report.data, sort_keys=True), meter.error_frames, meter.listener_errors,
            meter.frames, late)


def _meter(stuffing: str, margin: int | None, meter_block: int) -> BusLoadMeter:
    meter = BusLoadMeter(stuffing=stuffing, reorder_margin=margin)
    meter.block_frames = meter_block  # small: the meter accounts many blocks of its own
    return meter


@given(frames=_frames(), block=st.integers(1, 40), stuffing=st.sampled_from(
    ["exact", "worst", "none"]), margin=st.sampled_from([None, 0, 2, 5]),
       meter_block=st.sampled_from([1, 7, 16, 65536]))
@settings(max_examples=examples(200), deadline=None)
def test_blocks_give_the_per_frame_figures(frames, block, stuffing, margin, meter_block):
    one = _meter(stuffing, margin, meter_block)
    blocks = _meter(stuffing, margin, meter_block)
    batched = BlockMeter(blocks, block)
    for msg in frames:
        one.on_message_received(msg)
        batched.on_message_received(msg)
    batched.stop()
    assert _figures(blocks) == _figures(one)


def test_blocks_end_where_the_meter_ends_them_frame_by_frame():
    """Seeded streams a little out of order into a meter with small blocks: the meter's own
    blocks (and so its late frames and reorder margin) end at the same frames either way."""
    import random

    for seed in range(25):
        rnd = random.Random(seed)
        one, blocks = _meter("exact", 4, 16), _meter("exact", 4, 16)
        batched = BlockMeter(blocks, block=5)
        t = 1.0
        for _ in range(120):
            t += rnd.uniform(-0.004, 0.01)
            msg = (can.Message(timestamp=t, is_error_frame=True) if rnd.random() < 0.05 else
                   can.Message(timestamp=t, arbitration_id=rnd.randrange(0x800),
                               data=bytes(rnd.randrange(9))))
            one.on_message_received(msg)
            batched.on_message_received(msg)
        batched.stop()
        assert _figures(blocks) == _figures(one), seed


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


def _plain(n: int) -> list[can.Message]:
    return [can.Message(timestamp=1.0 + i * 0.001, arbitration_id=0x100 + i % 9,
                        is_extended_id=i % 5 == 0, data=bytes([i & 0xFF] * (i % 9)))
            for i in range(n)]


def test_valid_frames_take_the_counted_path_not_the_per_frame_one():
    one, blocks = BusLoadMeter(), BusLoadMeter()
    per_frame = []
    blocks.on_message_received = per_frame.append  # type: ignore[method-assign]
    batched = BlockMeter(blocks, block=64)
    for msg in _plain(500):
        one.on_message_received(msg)
        batched.on_message_received(msg)
    batched.stop()
    assert per_frame == [] and blocks.frames == 500  # every frame counted a block at a time
    assert _figures(blocks) == _figures(one)


def test_an_interrupt_inside_a_block_loses_no_frame():
    one, blocks = BusLoadMeter(), BusLoadMeter()
    add, calls = blocks.add_counted, [0]

    def interrupted(*frame: object) -> None:
        calls[0] += 1
        if calls[0] == 4:
            raise KeyboardInterrupt  # before the 4th frame is accounted
        add(*frame)  # type: ignore[arg-type]

    blocks.add_counted = interrupted  # type: ignore[method-assign]
    batched = BlockMeter(blocks, block=10)
    msgs = _plain(10)
    for msg in msgs[:9]:
        batched.on_message_received(msg)
    with pytest.raises(KeyboardInterrupt):
        batched.on_message_received(msgs[9])  # the block is full: flushed, and cut short
    assert blocks.frames == 3
    batched.stop()  # the other 7 now
    for msg in msgs:
        one.on_message_received(msg)
    assert _figures(blocks) == _figures(one)
