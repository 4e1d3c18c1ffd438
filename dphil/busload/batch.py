"""Frames accounted in blocks: a Listener in front of a :class:`BusLoadMeter` that gathers plain
classical data frames and counts the stuff bits of a block of them at once
(:func:`~dphil.busload.vbits.classical_bits`).

Why: the HIL monitor sees every frame of a run; counting a frame's stuff bits on its own costs
microseconds, most of the monitor's time.  The figures are the meter's own per-frame ones,
frame for frame, whatever the order of the timestamps (tests/busload/test_batch.py): the
counted frames go to the meter one by one in arrival order (:meth:`BusLoadMeter.add_counted`,
so that its blocks end at the same frames; what is saved is the stuffing, counted for the
block), and any other frame (error, remote, CAN FD, a raw DLC above 8) first flushes what was
gathered and then takes the meter's per-frame path, as does a frame whose timestamp or ID is
out of range, so that each bad frame is counted as before.
"""

from __future__ import annotations

import can
import numpy as np

from dphil.busload.accounting import BusLoadMeter
from dphil.busload.vbits import classical_bits

__all__ = ["BlockMeter"]


class BlockMeter(can.Listener):
    """``meter``'s Listener, counting the bits of plain classical frames ``block`` at a time.

    Call :meth:`flush` (or :meth:`stop`) before reading the meter."""

    def __init__(self, meter: BusLoadMeter, block: int = 1024) -> None:
        self.meter = meter
        self.block = max(1, block)
        self._frames: list[can.Message] = []

    def on_message_received(self, msg: can.Message) -> None:
        data = msg.data
        if (msg.is_error_frame or msg.is_fd or msg.is_remote_frame or data is None
                or msg.dlc != len(data) or len(data) > 8):
            self.flush()  # arrival order: what was gathered goes first
            self.meter.on_message_received(msg)
            return
        self._frames.append(msg)
        if len(self._frames) >= self.block:
            self.flush()

    def flush(self) -> None:
        """Account the frames gathered.  If a KeyboardInterrupt stops it, the frames not yet
        accounted wait for the next flush (none is lost or counted twice, but for the one
        being accounted when it lands)."""
        frames = self._frames
        if not frames:
            return
        try:
            ts, keys, bits = _columns(frames, self.meter)
        except Exception:  # frames the vectorised path cannot take: the meter's own path
            ts, keys, bits = [], [], []
        done = 0
        try:
            for i, msg in enumerate(frames):
                if i >= len(ts) or not self._counted(ts[i], keys[i], bits[i]):
                    self.meter.on_message_received(msg)  # it names and counts what is wrong
                done = i + 1
        finally:
            del frames[:done]

    def _counted(self, timestamp: float, key: int, bits: int) -> bool:
        try:
            self.meter.add_counted(timestamp, key, bits)
        except ValueError:  # a timestamp or an ID out of range (refused before anything)
            return False
        return True

    def on_error(self, exc: Exception) -> None:
        self.meter.on_error(exc)

    def stop(self) -> None:
        self.flush()


def _columns(frames: list[can.Message], meter: BusLoadMeter) -> tuple[
        list[float], list[int], list[int]]:
    """(timestamps, key values, bits) of classical data frames, in their order (unchecked:
    :meth:`BusLoadMeter.add_counted` refuses a timestamp or an ID out of range)."""
    n = len(frames)
    ts = np.fromiter((float(m.timestamp or 0.0) for m in frames), np.float64, n)
    arb = np.fromiter((m.arbitration_id for m in frames), np.int64, n)
    ext = np.fromiter((bool(m.is_extended_id) for m in frames), np.bool_, n)
    length = np.fromiter((len(m.data) for m in frames), np.int64, n)
    bits = np.empty(n, np.int64)
    for extended in (False, True):
        for size in np.unique(length[ext == extended]).tolist():
            idx = np.flatnonzero((ext == extended) & (length == size))
            data = np.frombuffer(b"".join(bytes(frames[i].data) for i in idx.tolist()),
                                 np.uint8).reshape(len(idx), size)
            bits[idx] = classical_bits(arb[idx], extended, data, meter.stuffing)
    return ts.tolist(), (arb | (ext.astype(np.int64) << 31)).tolist(), bits.tolist()
