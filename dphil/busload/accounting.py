"""The bus-load meter: accounts frames (a python-can Listener, or fed by the log readers).

Bad input is never lost silently: a log line or record that cannot be used is counted in
``bad_lines`` with ``file:line: reason`` (at most :data:`MAX_BAD_LINES_KEPT` examples, each
short: input is echoed as an :func:`excerpt`), a frame the Listener cannot account in
``listener_errors``; both go into the report, its table and its JSON.
"""

from __future__ import annotations

import math
import threading
from array import array
from collections.abc import Iterable
from typing import Any, cast

import can
import numpy as np

from dphil.busload.figures import FD_MODEL, FD_MODEL_BRS, Figures, KeyInfo, stuffing_model
from dphil.busload.names import Names
from dphil.busload.results import BusLoadReport, ReportData
from dphil.canbus.framebits import BitCounter, Stuffing, fd_phase_bits, message_bits

DEFAULT_BITRATE = 250_000
DEFAULT_WINDOWS: tuple[float, ...] = (0.1, 1.0)
MAX_BAD_LINES_KEPT = 50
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


class BusLoadMeter(can.Listener):
    """Accumulates frames (live or from logs) and computes the bus-load report.

    Use as a python-can Listener (``can.Notifier(bus, [meter])``) or feed it with
    :meth:`add_classical` / :meth:`add_message` / :func:`dphil.busload.meter.analyse_log`.
    """

    def __init__(
        self,
        bitrate: float = DEFAULT_BITRATE,
        stuffing: Stuffing | str = Stuffing.EXACT,
        windows: Iterable[float] = DEFAULT_WINDOWS,
        names: Names | None = None,
        data_bitrate: float | None = None,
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
        self._fd_idx = array("Q")  # frames whose bus time is less than bits / bitrate
        self._fd_saving = array("d")  # ... by this many nominal bit times
        self.stuffing = Stuffing(stuffing)
        self.windows = tuple(float(w) for w in windows)
        if not self.windows or any(not (math.isfinite(w) and w > 0) for w in self.windows):
            raise ValueError(f"windows must be positive durations in seconds, got {windows!r}")
        self.names = names or Names()
        self.counter = BitCounter(self.stuffing)
        self._ts = array("d")
        self._bits = array("I")
        self._key = array("I")
        self._keys: dict[int, int] = {}  # arbitration_id | ext << 31 -> index
        self._key_list: list[int] = []
        self.error_frames = 0
        self._error_ts = array("d")
        self.bad_lines = 0
        self.bad_line_examples: list[str] = []
        self.listener_errors = 0
        self.listener_error_examples: list[str] = []
        self.sources: list[str] = []
        #: logs whose file header declares more than could be read (truncated or corrupt)
        self.incomplete_sources: list[str] = []
        self._lock = threading.Lock()

    # --- input ----------------------------------------------------------------------------

    def _index(self, key: int) -> int:
        idx = self._keys.get(key)
        if idx is None:
            idx = self._keys[key] = len(self._key_list)
            self._key_list.append(key)
        return idx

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
        bits = self.counter.classical(arbitration_id, is_extended, is_remote, dlc, data)
        self._ts.append(timestamp)
        self._bits.append(bits)
        self._key.append(self._index(arbitration_id | is_extended << 31))

    def add_message(self, msg: can.Message) -> None:
        """Account one python-can message (any kind; error frames are counted separately)."""
        ts = float(msg.timestamp or 0.0)
        if msg.is_error_frame:
            self.add_error_frame(ts)
            return
        if not msg.is_fd:
            data = bytes(msg.data or b"")
            if len(data) > 8 or not 0 <= msg.dlc <= 15:
                raise ValueError(f"classical frame with {len(data)} data bytes, DLC {msg.dlc}")
            arb = int(msg.arbitration_id)
            if not 0 <= arb <= (0x1FFFFFFF if msg.is_extended_id else 0x7FF):
                raise ValueError(f"CAN ID 0x{arb:X} out of range")
            self.add_classical(
                ts, arb, bool(msg.is_extended_id), bool(msg.is_remote_frame), int(msg.dlc), data
            )
            return
        bits = message_bits(msg, self.stuffing)
        if self.data_bitrate is not None and msg.bitrate_switch:
            _, data_bits = fd_phase_bits(int(msg.arbitration_id), bytes(msg.data or b""),
                                         is_extended=bool(msg.is_extended_id),
                                         error_state_indicator=bool(msg.error_state_indicator),
                                         stuffing=self.stuffing)
            self._fd_idx.append(len(self._ts))
            self._fd_saving.append(data_bits * (1.0 - self.bitrate / self.data_bitrate))
        self._ts.append(ts)
        self._bits.append(bits)
        self._key.append(self._index(int(msg.arbitration_id) | bool(msg.is_extended_id) << 31))

    def add_error_frame(self, timestamp: float) -> None:
        """Count one error frame."""
        self.error_frames += 1
        self._error_ts.append(timestamp)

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
        return len(self._ts)

    def fast_path(self) -> tuple[Any, Any, Any, dict[int, int], list[int]]:
        """The appenders of timestamps, bits and key indices, the key map and list (parsers)."""
        return self._ts.append, self._bits.append, self._key.append, self._keys, self._key_list

    # --- report ---------------------------------------------------------------------------

    def _infos(self, key_list: list[int]) -> list[KeyInfo]:
        out = []
        for key in key_list:
            arb, ext = key & 0x7FFFFFFF, bool(key >> 31)
            out.append((arb, ext, self.names.info(arb, ext)))
        return out

    def _figures(self) -> Figures:
        with self._lock:
            ts = np.frombuffer(self._ts, dtype=np.float64).copy()
            bits = np.frombuffer(self._bits, dtype=np.uint32).astype(np.int64)
            keys = np.frombuffer(self._key, dtype=np.uint32).copy()
            key_list = list(self._key_list)
            busy = None
            if len(self._fd_idx):  # bus time in nominal bit times: the data phase is shorter
                busy = bits.astype(np.float64)
                busy[np.frombuffer(self._fd_idx, dtype=np.uint64)] -= np.frombuffer(
                    self._fd_saving, dtype=np.float64)
        return Figures(ts, bits, keys, self._infos(key_list), self.bitrate, self.windows, busy)

    def report(self) -> BusLoadReport:
        """Compute all figures from what has been accounted so far."""
        fig = self._figures()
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
            "total": fig.totals(None),
            "operational": fig.totals(~fig.is_sim),
            "sim_only": fig.totals(fig.is_sim),
            "error_frames": self.error_frames,
            "bad_lines": self.bad_lines,
            "bad_line_examples": list(self.bad_line_examples),
            "listener_errors": self.listener_errors,
            "listener_error_examples": list(self.listener_error_examples),
            "ids": ids,
            "channels": channels,
        }
        report = BusLoadReport(cast(dict[str, Any], data), intervals)
        if fig.n:
            report.timeline_t, report.timeline_load, report.timeline_operational = fig.timeline()
            data["timeline"] = fig.timeline_json(report.timeline_t, report.timeline_load)
        return report
