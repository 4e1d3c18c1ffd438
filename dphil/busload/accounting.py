"""The bus-load meter: accounts frames (a python-can Listener, or fed by the log readers).

Memory does not grow with the number of frames: frames wait in a reorder buffer
(:mod:`~dphil.busload.pending`), then go in blocks of tens of thousands into running statistics
(:mod:`~dphil.busload.stream`); the report is computed from those.  Frames come one at a time
(:meth:`BusLoadMeter.add_classical`, :meth:`~BusLoadMeter.add_message`, the Listener) or a chunk
at a time (:meth:`~BusLoadMeter.add_frames`, the vectorised candump reader).

Bad input is never lost silently: a log line or record that cannot be used is counted in
``bad_lines`` with ``file:line: reason`` (at most :data:`MAX_BAD_LINES_KEPT` examples, each
short: input is echoed as an :func:`excerpt`), a frame the Listener cannot account in
``listener_errors``; both go into the report, its table and its JSON.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable
from typing import Any, cast

import can
import numpy as np

from dphil.busload.figures import FD_MODEL, FD_MODEL_BRS, Figures, stuffing_model
from dphil.busload.keys import KeyRegistry
from dphil.busload.names import Names
from dphil.busload.pending import (
    BLOCK_FRAMES,
    REORDER_MARGIN,
    FrameHook,
    Frames,
    Pending,
    split,
)
from dphil.busload.results import BusLoadReport, ReportData
from dphil.busload.stream import StreamState
from dphil.canbus.framebits import BitCounter, Stuffing, fd_phase_bits, message_bits

DEFAULT_BITRATE = 250_000
DEFAULT_WINDOWS: tuple[float, ...] = (0.1, 1.0)
MAX_BAD_LINES_KEPT = 50
#: inter-arrival times kept per channel for the HTML report's histograms, when asked for
#: (``interval_samples``; the default 0 keeps none and leaves ``BusLoadReport.intervals`` empty)
HISTOGRAM_SAMPLES = 1024
#: timestamps beyond this many seconds from 0 are refused (differences would overflow)
MAX_ABS_TIMESTAMP_S = 1e12
#: input echoed in a message (a bad line can be megabytes long) is cut to this many characters
EXCERPT_CHARS = 60
_MAX_REASON_CHARS = 200


def excerpt(text: str, limit: int = EXCERPT_CHARS) -> str:
    """``text`` quoted, cut to ``limit`` characters with its full length said when longer."""
    if len(text) <= limit:
        return repr(text)
    return f"{text[:limit]!r}... ({len(text)} characters)"


def _short(reason: str) -> str:
    """A reason cut to a readable length (python-can's messages may quote whole lines)."""
    if len(reason) <= _MAX_REASON_CHARS:
        return reason
    return f"{reason[:_MAX_REASON_CHARS]}... ({len(reason)} characters)"


def _range_error(ts: float) -> str:
    return f"timestamp {ts!r} out of range (at most {MAX_ABS_TIMESTAMP_S:g} s from 0)"


class BusLoadMeter(can.Listener):
    """Accumulates frames (live or from logs) and computes the bus-load report.

    Use as a python-can Listener (``can.Notifier(bus, [meter])``) or feed it with
    :meth:`add_classical` / :meth:`add_message` / :meth:`add_frames` /
    :func:`dphil.busload.meter.analyse_log`.
    """

    def __init__(
        self,
        bitrate: float = DEFAULT_BITRATE,
        stuffing: Stuffing | str = Stuffing.EXACT,
        windows: Iterable[float] = DEFAULT_WINDOWS,
        names: Names | None = None,
        data_bitrate: float | None = None,
        interval_samples: int = 0,
        reorder_margin: int | None = REORDER_MARGIN,
    ) -> None:
        if not (isinstance(bitrate, int | float) and math.isfinite(bitrate) and bitrate > 0):
            raise ValueError(f"bitrate must be a positive number of bit/s, got {bitrate!r}")
        if data_bitrate is not None and not (
                isinstance(data_bitrate, int | float) and math.isfinite(data_bitrate)
                and data_bitrate >= bitrate):
            raise ValueError(f"data bitrate must be a number of bit/s >= the nominal {bitrate!r}, "
                             f"got {data_bitrate!r}")
        self.bitrate = float(bitrate)
        #: CAN FD data-phase bitrate: BRS frames' data phase counts at this bit time
        self.data_bitrate = None if data_bitrate is None else float(data_bitrate)
        self.stuffing = Stuffing(stuffing)
        self.windows = tuple(float(w) for w in windows)
        if not self.windows or any(not (math.isfinite(w) and w > 0) for w in self.windows):
            raise ValueError(f"windows must be positive durations in seconds, got {windows!r}")
        self.names = names or Names()
        self.counter = BitCounter(self.stuffing)
        self._state = StreamState(self.windows, interval_samples)
        self._keys = KeyRegistry(self.names, self._state.add_keys)
        self._pending = Pending()
        #: frames held back from each block for frames that arrive out of order; None: every
        #: frame waits for the report (exact for any order; memory grows with the frames)
        self.reorder_margin = reorder_margin
        #: frames gathered before a block is accounted (at least; more with long windows)
        self.block_frames = BLOCK_FRAMES
        self._pending.key_values = self._keys.values_of
        self._accounted = 0
        self.error_frames = 0
        self.bad_lines = 0
        self.bad_line_examples: list[str] = []
        self.listener_errors = 0
        self.listener_error_examples: list[str] = []
        #: frames the kernel dropped on the listening socket before the meter saw them (its
        #: receive queue was full: dphil.canbus.rxqueue), set by whoever owns the socket with
        #: :meth:`note_rx_dropped`; None: not counted (the kernel cannot say)
        self.rx_dropped: int | None = None
        self.rx_watched = False  # a kernel receive queue was watched (live on SocketCAN)
        self.sources: list[str] = []
        #: logs whose file header declares more than could be read (truncated or corrupt)
        self.incomplete_sources: list[str] = []
        self._lock = threading.RLock()  # a full buffer is flushed from inside add_message

    # --- input ----------------------------------------------------------------------------

    def note_rx_dropped(self, frames: int | None) -> None:
        """How many frames the kernel has dropped so far on the socket this meter listens on
        (None: it cannot say, and then it never can); in the report as ``rx_dropped``."""
        unknown = frames is None or (self.rx_watched and self.rx_dropped is None)
        self.rx_watched = True
        self.rx_dropped = None if unknown else frames

    def add_classical(
        self,
        timestamp: float,
        arbitration_id: int,
        is_extended: bool,
        is_remote: bool,
        dlc: int,
        data: bytes,
    ) -> None:
        """Account one classical frame (``dlc`` 9..15 with 8 data bytes: a raw DLC)."""
        if not -MAX_ABS_TIMESTAMP_S <= timestamp <= MAX_ABS_TIMESTAMP_S:  # also refuses NaN
            raise ValueError(_range_error(timestamp))
        bits = self.counter.classical(arbitration_id, is_extended, is_remote, dlc, data)
        self._append(timestamp, bits, self._keys.one(arbitration_id | is_extended << 31))

    def add_counted(self, timestamp: float, key: int, bits: int) -> None:
        """Account one classical frame whose bits are counted already (key value
        ``arbitration_id | extended << 31``): what :meth:`add_classical` does after counting,
        so that blocks are accounted at the same frames (dphil.busload.batch)."""
        if not -MAX_ABS_TIMESTAMP_S <= timestamp <= MAX_ABS_TIMESTAMP_S:  # also refuses NaN
            raise ValueError(_range_error(timestamp))
        if not (0 <= key < 1 << 32 and key & 0x7FFFFFFF <= (0x1FFFFFFF if key >> 31 else 0x7FF)
                and 0 <= bits < 1 << 16):
            raise ValueError(f"not a counted classical frame: key 0x{key:X}, {bits} bits")
        with self._lock:
            self._append(timestamp, bits, self._keys.one(key))

    def _append(self, timestamp: float, bits: int, key: int) -> None:
        pending = self._pending
        pending.ts.append(timestamp)
        pending.bits.append(bits)
        pending.key.append(key)
        if len(pending.ts) >= self.block_frames:
            self.flush_if_full()

    def add_message(self, msg: can.Message) -> None:
        """Account one python-can message (any kind; error frames are counted separately)."""
        ts = float(msg.timestamp or 0.0)
        if not -MAX_ABS_TIMESTAMP_S <= ts <= MAX_ABS_TIMESTAMP_S:
            raise ValueError(_range_error(ts))
        if msg.is_error_frame:
            self.add_error_frame(ts)
            return
        arb = int(msg.arbitration_id)
        if not msg.is_fd:
            data = bytes(msg.data or b"")
            if len(data) > 8 or not 0 <= msg.dlc <= 15:
                raise ValueError(f"classical frame with {len(data)} data bytes, DLC {msg.dlc}")
            if not 0 <= arb <= (0x1FFFFFFF if msg.is_extended_id else 0x7FF):
                raise ValueError(f"CAN ID 0x{arb:X} out of range")
            self.add_classical(
                ts, arb, bool(msg.is_extended_id), bool(msg.is_remote_frame), int(msg.dlc), data
            )
            return
        bits, saving = self.fd_bits(msg)
        if saving:
            self._pending.fd_idx.append(len(self._pending.ts))
            self._pending.fd_saving.append(saving)
        self._append(ts, bits, self._keys.one(arb | bool(msg.is_extended_id) << 31))

    def fd_bits(self, msg: can.Message) -> tuple[int, float]:
        """(bits, bus time saved in nominal bit times by a faster data phase) of an FD frame."""
        if self.data_bitrate is None or not msg.bitrate_switch:
            return message_bits(msg, self.stuffing), 0.0
        nominal, data_bits = fd_phase_bits(int(msg.arbitration_id), bytes(msg.data or b""),
                                           is_extended=bool(msg.is_extended_id),
                                           error_state_indicator=bool(msg.error_state_indicator),
                                           stuffing=self.stuffing)  # adding up to the bits
        return nominal + data_bits, data_bits * (1.0 - self.bitrate / self.data_bitrate)

    def add_frames(self, ts: np.ndarray, keys: np.ndarray, bits: np.ndarray,
                   saving: np.ndarray | None = None) -> None:
        """Account a chunk of frames, in arrival order: timestamps (finite, within
        :data:`MAX_ABS_TIMESTAMP_S`), key values ``arbitration_id | extended << 31`` (IDs in
        range), bits and optionally the bus time each saves (CAN FD with BRS)."""
        if not len(ts):
            return
        ts = np.asarray(ts, dtype=np.float64)
        if not bool(np.all(np.abs(ts) <= MAX_ABS_TIMESTAMP_S)):  # NaN is not <=
            raise ValueError(_range_error(float(ts[~(np.abs(ts) <= MAX_ABS_TIMESTAMP_S)][0])))
        with self._lock:
            index = self._keys.lookup(np.asarray(keys, dtype=np.int64))
            self._pending.append_piece((ts, index.astype(np.int32),
                                        np.asarray(bits, dtype=np.int32), saving))
            if len(self._pending) >= self._block_frames():
                self._flush()

    def add_error_frame(self, timestamp: float) -> None:
        """Count one error frame (it has no length on the wire)."""
        del timestamp
        self.error_frames += 1

    def bad_line(self, where: str, reason: str) -> None:
        """Count and remember one unusable log line or record (``where`` = file:line)."""
        self.bad_lines += 1
        if len(self.bad_line_examples) < MAX_BAD_LINES_KEPT:
            self.bad_line_examples.append(f"{where}: {_short(reason)}")

    def incomplete(self, source: str, reason: str) -> None:
        """A log that holds less than its header declares: counted as a bad line, and noted."""
        self.incomplete_sources.append(source)
        self.bad_line(source, reason)

    def on_message_received(self, msg: can.Message) -> None:
        """Listener entry point: never raises; a frame that cannot be accounted is counted."""
        try:
            with self._lock:
                self.add_message(msg)
        except Exception as exc:
            self._listener_error(exc)

    def on_error(self, exc: Exception) -> None:
        """Called by the Notifier when receiving failed: recorded, and the Notifier goes on."""
        self._listener_error(exc)

    def _listener_error(self, exc: BaseException) -> None:
        self.listener_errors += 1
        if len(self.listener_error_examples) < MAX_BAD_LINES_KEPT:
            self.listener_error_examples.append(_short(f"{type(exc).__name__}: {exc}"))

    def stop(self) -> None:
        """Nothing to release; present for the Listener interface."""

    @property
    def frames(self) -> int:
        """Frames accounted so far (error frames excluded)."""
        return self._accounted + len(self._pending)

    @property
    def late_frames(self) -> int:
        """Frames that came more than the reorder margin out of time order (see stream),
        including waiting frames already older than what was accounted."""
        with self._lock:
            return self._state.late_frames + self._pending.older_than(self._state.frontier)

    def set_frame_hook(self, hook: FrameHook | None) -> None:
        """Call ``hook(timestamps, key values, bits)`` with every frame as it is accepted (in
        arrival order, in pieces); for tests and tools."""
        self._pending.hook = hook

    def fast_path(self) -> tuple[Any, Any, Any, dict[int, int], Any]:
        """For the scalar candump parser: the appenders of timestamps, bits and key indices, the
        key map, and the register function for a new key; call :meth:`flush_if_full` often."""
        p = self._pending
        return p.ts.append, p.bits.append, p.key.append, self._keys.index, self._keys.one

    def flush_if_full(self) -> None:
        """Account a block if enough frames are waiting (the fast path's appends do not)."""
        if len(self._pending) >= self._block_frames():
            self.flush()

    def flush(self) -> None:
        """Account waiting frames, all but the reorder margin."""
        with self._lock:
            self._flush()

    def _block_frames(self) -> float:
        if self.reorder_margin is None:
            return math.inf
        return max(self.block_frames, 2 * self._state.tail_frames, 4 * self.reorder_margin)

    def _flush(self) -> None:
        if self.reorder_margin is None:
            return
        frames = self._late(self._pending.take())
        keep = min(self.reorder_margin, len(frames[0]) // 4)
        now, later = split(frames, len(frames[0]) - keep)
        self._state.commit(*now, final=False)
        self._accounted += len(now[0])
        self._pending.put_back(later)

    def _late(self, frames: Frames, state: StreamState | None = None) -> Frames:
        """Frames older than the stream's frontier go to its late count; the rest returned."""
        state = state or self._state
        at = int(np.searchsorted(frames[0], state.frontier, side="left"))
        late, rest = split(frames, at)
        state.add_late(*late)
        if state is self._state:
            self._accounted += at
        return rest

    # --- report ---------------------------------------------------------------------------

    def _finished(self) -> StreamState:
        """A copy of the running state with every waiting frame accounted and every window
        closed (the meter itself goes on)."""
        self._pending.seal()
        state = self._state.copy()
        frames = self._pending.take()
        self._pending.put_back(frames)
        rest = self._late(frames, state)
        state.commit(*rest, final=True)
        return state

    def report(self) -> BusLoadReport:
        """Compute all figures from what has been accounted so far."""
        with self._lock:  # the rows read the ID registry, which a Listener may be adding to
            state = self._finished()
            fig = Figures(state, self._keys, self.bitrate, self.windows)
            ids, channels, intervals = fig.rows()
        data: ReportData = {
            "bitrate": self.bitrate,
            "data_bitrate": self.data_bitrate,
            "stuffing": self.stuffing.value,
            "stuffing_model": stuffing_model(self.stuffing),
            "fd_model": FD_MODEL if self.data_bitrate is None else FD_MODEL_BRS,
            "windows_s": list(self.windows),
            "sources": list(self.sources),
            "start_s": fig.start_s,
            "duration_s": fig.duration,
            "total": fig.totals(0),
            "operational": fig.totals(1),
            "sim_only": fig.totals(2),
            "error_frames": self.error_frames,
            "bad_lines": self.bad_lines,
            "bad_line_examples": list(self.bad_line_examples),
            "listener_errors": self.listener_errors,
            "listener_error_examples": list(self.listener_error_examples),
            "ids": ids,
            "channels": channels,
        }
        if state.late_frames:
            data["late_frames"] = state.late_frames
        if self.rx_watched:
            data["rx_dropped"] = self.rx_dropped
        report = BusLoadReport(cast(dict[str, Any], data), intervals)
        if fig.n:
            report.timeline_t, report.timeline_load, report.timeline_operational = fig.timeline()
            data["timeline"] = fig.timeline_json(report.timeline_t, report.timeline_load)
        return report
