"""Bus-load accounting per CAN ID and logical channel: a python-can Listener and log analysis.

Why: self-triggered control is about sending fewer frames; this engine measures what actually
crossed the bus, bit-exactly (:mod:`dphil.canbus.framebits`), per CAN ID and per DBC channel,
from a live bus or from candump ``.log``, Vector ``.asc``, ``.blf`` and other python-can logs.

Definitions used in every report:

* load % = bits on the wire / (nominal bitrate x time) x 100; the mean load uses the log's
  duration (last minus first timestamp); the peak load is the largest over all sliding windows
  of the stated length (a window can always be slid to start at a frame, so windows starting
  at each frame are enough: two pointers over the sorted timestamps);
* each frame's bits are counted at its timestamp; error frames are counted, not given bits;
* inter-arrival = difference of consecutive timestamps of one ID; jitter = standard deviation of
  the inter-arrival times (and max - min as ``jitter_pp_s``); for command channels TC is the
  frame count, TTI_min / TTI_max the smallest / largest inter-arrival time.

Bad log lines are reported with file and line number, counted and skipped; a receiver never
raises out of :meth:`BusLoadMeter.on_message_received`.
"""

from __future__ import annotations

import math
import re
import threading
from array import array
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from dphil.canbus.framebits import BitCounter, Stuffing, message_bits
from dphil.errors import DbcError, LogFormatError
from dphil.protocol.messages import CHANNELS

DEFAULT_BITRATE = 250_000
DEFAULT_WINDOWS: tuple[float, ...] = (0.1, 1.0)
FD_MODEL = (
    "CAN FD: ISO 11898-1:2015 frame, header 22/41 bits, CRC field with fixed stuff bits (28 bits "
    "up to 16 bytes, 33 above), dynamic stuffing over header and data only; none/worst as the "
    "Linux kernel's can_frame_bits; all bits at the nominal bit time (BRS not time-weighted)"
)
_MAX_BAD_LINES_KEPT = 50
_MAX_TIMELINE_BINS = 20_000
_HEX = frozenset("0123456789abcdefABCDEF")
_CAN_ERR_FLAG = 0x20000000


@dataclass(frozen=True, slots=True)
class IdInfo:
    """What the DBC says about one CAN ID."""

    name: str
    channel: str
    sim_only: bool = False


class Names:
    """CAN ID -> message name, logical channel and simulation-only flag, from a DBC."""

    def __init__(self, infos: dict[tuple[int, bool], IdInfo] | None = None) -> None:
        self.infos = infos or {}

    @classmethod
    def from_dbc(cls, path: str | Path) -> Names:
        """Read any DBC; uses the ``Channel`` and ``SimOnly`` attributes where present."""
        import cantools

        try:
            db = cantools.database.load_file(str(path), strict=False)
        except FileNotFoundError:
            raise FileNotFoundError(f"DBC file not found: {path}") from None
        except Exception as exc:
            raise DbcError(f"{path}: not a valid DBC: {exc}") from exc
        infos = {}
        for msg in getattr(db, "messages", []):  # a diagnostics (CDD) database has none
            attrs = msg.dbc.attributes if msg.dbc else {}
            channel = attrs.get("Channel")
            sim = attrs.get("SimOnly")
            infos[(msg.frame_id, bool(msg.is_extended_frame))] = IdInfo(
                name=msg.name,
                channel=str(channel.value) if channel and channel.value else msg.name,
                sim_only=bool(sim.value) if sim is not None else False,
            )
        return cls(infos)

    def get(self, arbitration_id: int, is_extended: bool) -> IdInfo | None:
        """The DBC's info for an ID, None if the DBC does not define it."""
        return self.infos.get((arbitration_id, is_extended))


def raw_name(arbitration_id: int, is_extended: bool) -> str:
    """How an ID without a DBC name is shown: 0x123 (11-bit) or 0x12345678 (29-bit)."""
    return f"0x{arbitration_id:08X}" if is_extended else f"0x{arbitration_id:03X}"


@dataclass
class BusLoadReport:
    """The result of an analysis: JSON-ready ``data`` plus arrays for plots."""

    data: dict[str, Any]
    intervals: dict[str, np.ndarray] = field(default_factory=dict)  # channel -> inter-arrivals
    timeline_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    timeline_load: np.ndarray = field(default_factory=lambda: np.zeros(0))
    timeline_operational: np.ndarray = field(default_factory=lambda: np.zeros(0))


class BusLoadMeter(can.Listener):
    """Accumulates frames (live or from logs) and computes the bus-load report.

    Use as a python-can Listener (``can.Notifier(bus, [meter])``) or feed it with
    :meth:`add_classical` / :meth:`add_message` / :func:`analyse_log`.
    """

    def __init__(
        self,
        bitrate: float = DEFAULT_BITRATE,
        stuffing: Stuffing | str = Stuffing.EXACT,
        windows: Iterable[float] = DEFAULT_WINDOWS,
        names: Names | None = None,
    ) -> None:
        if not (isinstance(bitrate, int | float) and math.isfinite(bitrate) and bitrate > 0):
            raise ValueError(f"bitrate must be a positive number of bit/s, got {bitrate!r}")
        self.bitrate = float(bitrate)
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
        self._lock = threading.Lock()

    # --- input ----------------------------------------------------------------------------

    def add_classical(
        self,
        timestamp: float,
        arbitration_id: int,
        is_extended: bool,
        is_remote: bool,
        dlc: int,
        data: bytes,
    ) -> None:
        """Account one classical frame (the fast path used by the log parser)."""
        bits = self.counter.classical(arbitration_id, is_extended, is_remote, dlc, data)
        key = arbitration_id | is_extended << 31
        idx = self._keys.get(key)
        if idx is None:
            idx = self._keys[key] = len(self._key_list)
            self._key_list.append(key)
        self._ts.append(timestamp)
        self._bits.append(bits)
        self._key.append(idx)

    def add_message(self, msg: can.Message) -> None:
        """Account one python-can message (any kind; error frames are counted separately)."""
        ts = float(msg.timestamp or 0.0)
        if msg.is_error_frame:
            self.error_frames += 1
            self._error_ts.append(ts)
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
        key = int(msg.arbitration_id) | bool(msg.is_extended_id) << 31
        idx = self._keys.get(key)
        if idx is None:
            idx = self._keys[key] = len(self._key_list)
            self._key_list.append(key)
        self._ts.append(ts)
        self._bits.append(bits)
        self._key.append(idx)

    def add_error_frame(self, timestamp: float) -> None:
        """Count one error frame."""
        self.error_frames += 1
        self._error_ts.append(timestamp)

    def bad_line(self, where: str, reason: str) -> None:
        """Count and remember one unusable log line or record (``where`` = file:line)."""
        self.bad_lines += 1
        if len(self.bad_line_examples) < _MAX_BAD_LINES_KEPT:
            self.bad_line_examples.append(f"{where}: {reason}")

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
        if len(self.listener_error_examples) < _MAX_BAD_LINES_KEPT:
            self.listener_error_examples.append(f"{type(exc).__name__}: {exc}")

    def stop(self) -> None:
        """Nothing to release; present for the Listener interface."""

    @property
    def frames(self) -> int:
        """Frames accounted so far (error frames excluded)."""
        return len(self._ts)

    # --- report ---------------------------------------------------------------------------

    def _info(self, key: int) -> tuple[int, bool, IdInfo]:
        arb, ext = key & 0x7FFFFFFF, bool(key >> 31)
        info = self.names.get(arb, ext)
        if info is None:
            name = raw_name(arb, ext)
            info = IdInfo(name=name, channel=name)
        return arb, ext, info

    def report(self) -> BusLoadReport:
        """Compute all figures from what has been accounted so far."""
        with self._lock:
            ts = np.frombuffer(self._ts, dtype=np.float64).copy()
            bits = np.frombuffer(self._bits, dtype=np.uint32).astype(np.int64)
            keys = np.frombuffer(self._key, dtype=np.uint32).copy()
            key_list = list(self._key_list)
        order = np.argsort(ts, kind="stable")
        ts, bits, keys = ts[order], bits[order], keys[order]
        n = len(ts)
        duration = float(ts[-1] - ts[0]) if n >= 2 else 0.0
        infos = [self._info(k) for k in key_list]
        sim_mask = np.array([i[2].sim_only for i in infos], dtype=bool)
        is_sim = sim_mask[keys] if n else np.zeros(0, dtype=bool)

        def totals(sel: np.ndarray | None) -> dict[str, Any]:
            t = ts if sel is None else ts[sel]
            b = bits if sel is None else bits[sel]
            out: dict[str, Any] = {
                "frames": len(t),
                "bits": int(b.sum()),
                "frames_per_s": _rate(len(t), duration),
                "load_pct": self._load(int(b.sum()), duration),
                "peak_load_pct": None,
                "peak": {},
            }
            for w in self.windows:
                out["peak"][_wkey(w)] = self._peak(t, b, w)
            out["peak_load_pct"] = out["peak"][_wkey(self.windows[0])]["load_pct"]
            return out

        ids: list[dict[str, Any]] = []
        intervals: dict[str, np.ndarray] = {}
        grouped = np.argsort(keys, kind="stable")
        bounds = np.searchsorted(keys[grouped], np.arange(len(key_list) + 1))
        per_channel: dict[str, dict[str, Any]] = {}
        for k, (arb, ext, info) in enumerate(infos):
            sel = grouped[bounds[k] : bounds[k + 1]]
            t, b = ts[sel], bits[sel]
            gaps = np.diff(t)
            row: dict[str, Any] = {
                "arbitration_id": arb,
                "id_hex": raw_name(arb, ext),
                "extended": ext,
                "name": info.name,
                "channel": info.channel,
                "sim_only": info.sim_only,
                "frames": len(t),
                "bits": int(b.sum()),
                "frames_per_s": _rate(len(t), duration),
                "load_pct": self._load(int(b.sum()), duration),
                "peak": {_wkey(w): self._peak(t, b, w)["load_pct"] for w in self.windows},
                "interval_s": _interval_stats(gaps),
            }
            row["peak_load_pct"] = row["peak"][_wkey(self.windows[0])]
            if info.channel in CHANNELS:
                row["TC"] = len(t)
                row["TTI_min_s"] = row["interval_s"]["min"]
                row["TTI_max_s"] = row["interval_s"]["max"]
            ids.append(row)
            intervals[info.channel] = (
                np.concatenate([intervals[info.channel], gaps])
                if info.channel in intervals
                else gaps
            )
            ch = per_channel.setdefault(
                info.channel,
                {"channel": info.channel, "ids": [], "frames": 0, "bits": 0, "sim_only": True},
            )
            ch["ids"].append(arb)
            ch["frames"] += len(t)
            ch["bits"] += int(b.sum())
            ch["sim_only"] = ch["sim_only"] and info.sim_only
        ids.sort(key=lambda r: (r["extended"], r["arbitration_id"]))
        channels = []
        for ch in per_channel.values():
            mask = np.isin(
                keys, [i for i, inf in enumerate(infos) if inf[2].channel == ch["channel"]]
            )
            t = ts[mask]
            ch["frames_per_s"] = _rate(ch["frames"], duration)
            ch["load_pct"] = self._load(ch["bits"], duration)
            ch["peak"] = {_wkey(w): self._peak(t, bits[mask], w)["load_pct"] for w in self.windows}
            ch["peak_load_pct"] = ch["peak"][_wkey(self.windows[0])]
            ch["interval_s"] = _interval_stats(np.diff(t))
            if ch["channel"] in CHANNELS:
                ch["TC"] = ch["frames"]
                ch["TTI_min_s"] = ch["interval_s"]["min"]
                ch["TTI_max_s"] = ch["interval_s"]["max"]
            channels.append(ch)
        channels.sort(key=lambda c: min(c["ids"]) if c["ids"] else 0)

        data: dict[str, Any] = {
            "bitrate": self.bitrate,
            "stuffing": self.stuffing.value,
            "stuffing_model": _stuffing_model(self.stuffing),
            "fd_model": FD_MODEL,
            "windows_s": list(self.windows),
            "sources": list(self.sources),
            "start_s": float(ts[0]) if n else None,
            "duration_s": duration,
            "total": totals(None),
            "operational": totals(~is_sim),
            "sim_only": totals(is_sim),
            "error_frames": self.error_frames,
            "bad_lines": self.bad_lines,
            "bad_line_examples": list(self.bad_line_examples),
            "listener_errors": self.listener_errors,
            "listener_error_examples": list(self.listener_error_examples),
            "ids": ids,
            "channels": channels,
        }
        report = BusLoadReport(data, intervals)
        if n:
            report.timeline_t, report.timeline_load, report.timeline_operational = self._timeline(
                ts, bits, ~is_sim
            )
            data["timeline"] = {
                "bin_s": float(report.timeline_t[1] - report.timeline_t[0])
                if len(report.timeline_t) > 1
                else self.windows[0],
                "load_pct": [round(float(x), 4) for x in report.timeline_load],
            }
        return report

    def _load(self, nbits: int, duration: float) -> float | None:
        if duration <= 0:
            return None
        return 100.0 * nbits / (self.bitrate * duration)

    def _peak(self, t: np.ndarray, b: np.ndarray, window: float) -> dict[str, Any]:
        """Largest load over windows [t_i, t_i + window) starting at each frame."""
        if len(t) == 0:
            return {"load_pct": 0.0, "start_s": None, "bits": 0}
        cum = np.concatenate(([0], np.cumsum(b)))
        ends = np.searchsorted(t, t + window, side="left")
        in_window = cum[ends] - cum[: len(t)]
        i = int(np.argmax(in_window))
        best = int(in_window[i])
        return {
            "load_pct": 100.0 * best / (self.bitrate * window),
            "start_s": float(t[i]),
            "bits": best,
        }

    def _timeline(
        self, ts: np.ndarray, bits: np.ndarray, operational: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Load % in consecutive bins of the shortest window (coarser for very long logs)."""
        span = float(ts[-1] - ts[0])
        width = self.windows[0]
        if span / width > _MAX_TIMELINE_BINS:
            width = span / _MAX_TIMELINE_BINS
        nbins = int(span // width) + 1
        idx = np.minimum(((ts - ts[0]) / width).astype(np.int64), nbins - 1)
        total = np.bincount(idx, weights=bits, minlength=nbins)
        oper = np.bincount(idx[operational], weights=bits[operational], minlength=nbins)
        scale = 100.0 / (self.bitrate * width)
        return np.arange(nbins) * width, total * scale, oper * scale


def _wkey(window: float) -> str:
    return f"{window:g}s"


def _rate(frames: int, duration: float) -> float | None:
    return frames / duration if duration > 0 else None


def _interval_stats(gaps: np.ndarray) -> dict[str, float | None]:
    if len(gaps) == 0:
        return {"min": None, "mean": None, "max": None, "jitter_s": None, "jitter_pp_s": None}
    lo, hi = float(gaps.min()), float(gaps.max())
    return {
        "min": lo,
        "mean": float(gaps.mean()),
        "max": hi,
        "jitter_s": float(gaps.std()),
        "jitter_pp_s": hi - lo,
    }


def _stuffing_model(mode: Stuffing) -> str:
    return {
        Stuffing.EXACT: "exact: real bit stream, CRC-15 and stuff bits (canbusload -e)",
        Stuffing.WORST: "worst case: 55+10n / 80+10n bits (can-utils canbusload default)",
        Stuffing.NONE: "no stuffing: 47+8n / 67+8n bits (Linux can_frame_bits, canbusload -i)",
    }[mode]


# --- logs -------------------------------------------------------------------------------------


def read_candump(path: str | Path, meter: BusLoadMeter) -> int:
    """Feed a candump ``-L`` log to ``meter`` with a fast parser; returns frames accounted.

    Accepts what python-can's CanutilsLogReader accepts on good lines (same ID, flags, DLC and
    data), plus ``_X`` raw-DLC suffixes; a bad line (truncated, garbage, bad hex) is reported as
    ``file:line: reason`` through :meth:`BusLoadMeter.bad_line` and skipped.
    """
    path = Path(path)
    name = str(path)
    counter = meter.counter
    classical = counter.classical
    ts_append = meter._ts.append
    bits_append = meter._bits.append
    key_append = meter._key.append
    keys = meter._keys
    key_list = meter._key_list
    hexset = _HEX
    frames = 0
    isfinite = math.isfinite
    with path.open("r", encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            parts = line.split()
            if not parts:
                continue
            try:
                if len(parts) != 3 and not (len(parts) == 4 and parts[3] in ("R", "T", "r", "t")):
                    raise ValueError(f"expected '(time) channel frame', got {len(parts)} fields")
                stamp = parts[0]
                if stamp[0] != "(" or stamp[-1] != ")":
                    raise ValueError(f"bad timestamp {stamp!r}")
                ts = float(stamp[1:-1])
                if not isfinite(ts):
                    raise ValueError(f"bad timestamp {stamp!r}")
                frame = parts[2]
                sep = frame.find("#")
                if sep <= 0:
                    raise ValueError(f"no '#' after the CAN ID in {frame!r}")
                id_s = frame[:sep]
                if len(id_s) > 8 or not hexset.issuperset(id_s):
                    raise ValueError(f"bad CAN ID {id_s!r}")
                can_id = int(id_s, 16)
                ext = len(id_s) > 3
                rest = frame[sep + 1 :]
                if ext and can_id & _CAN_ERR_FLAG:
                    meter.add_error_frame(ts)
                    frames += 1
                    continue
                if not ext and can_id > 0x7FF:
                    raise ValueError(f"11-bit CAN ID {id_s!r} out of range")
                can_id &= 0x1FFFFFFF
                if rest[:1] == "#":  # CAN FD
                    if len(rest) < 2 or rest[1] not in hexset:
                        raise ValueError(f"bad CAN FD flags in {frame!r}")
                    flags = int(rest[1], 16)
                    data = bytes.fromhex(rest[2:]) if len(rest) % 2 == 0 else None
                    if data is None or len(data) > 64:
                        raise ValueError(f"bad CAN FD data {rest[2:]!r}")
                    meter.add_message(
                        can.Message(
                            timestamp=ts,
                            arbitration_id=can_id,
                            is_extended_id=ext,
                            is_fd=True,
                            bitrate_switch=bool(flags & 1),
                            error_state_indicator=bool(flags & 2),
                            data=data,
                            check=False,
                        )
                    )
                    frames += 1
                    continue
                if rest[:1] in ("R", "r"):
                    dlc = int(rest[1:], 16) if len(rest) > 1 else 0
                    if not 0 <= dlc <= 15 or len(rest) > 2:
                        raise ValueError(f"bad remote frame DLC {rest!r}")
                    bits = classical(can_id, ext, True, dlc, b"")
                else:
                    under = rest.find("_")
                    if under >= 0:  # raw DLC 9..15 suffix of an 8-byte frame
                        rest = rest[:under]
                    if len(rest) % 2 or len(rest) > 16:
                        raise ValueError(f"bad data {rest!r} (odd length or more than 8 bytes)")
                    data = bytes.fromhex(rest)
                    bits = classical(can_id, ext, False, len(data), data)
            except (ValueError, IndexError) as exc:
                meter.bad_line(f"{name}:{lineno}", str(exc))
                continue
            key = can_id | ext << 31
            idx = keys.get(key)
            if idx is None:
                idx = keys[key] = len(key_list)
                key_list.append(key)
            ts_append(ts)
            bits_append(bits)
            key_append(idx)
            frames += 1
    return frames


def read_with_python_can(path: str | Path, meter: BusLoadMeter) -> int:
    """Feed any log python-can reads (ASC, BLF, TRC, CSV, ...) to ``meter``.

    python-can's readers stop at a record they cannot parse; the error is reported with the
    file and the number of records read before it, and what was read is kept.
    """
    frames = 0
    try:
        reader = can.LogReader(str(path))
    except Exception as exc:
        raise LogFormatError(f"{path}: cannot open as a CAN log: {exc}") from exc
    try:
        for msg in reader:
            try:
                meter.add_message(msg)
                frames += 1
            except Exception as exc:  # one bad record: counted, skipped
                meter.bad_line(f"{path}:record {frames + 1}", f"{type(exc).__name__}: {exc}")
    except Exception as exc:
        meter.bad_line(
            f"{path}:after record {frames}", f"reader stopped: {type(exc).__name__}: {exc}"
        )
    finally:
        stop = getattr(reader, "stop", None)
        if stop:
            stop()
    return frames


class _LineFeed:
    """Text "file" over a list of lines that remembers the number of the line handed out last."""

    def __init__(self, header: list[str], lines: list[str], start: int) -> None:
        self._header = list(header)
        self._lines = lines
        self.pos = start  # index of the next body line
        self.closed = False

    def __iter__(self) -> _LineFeed:
        return self

    def __next__(self) -> str:
        if self._header:
            return self._header.pop(0)
        if self.pos >= len(self._lines):
            raise StopIteration
        self.pos += 1
        return self._lines[self.pos - 1]

    def close(self) -> None:
        self.closed = True


_ASC_DATA_LINE = re.compile(r"^\s*\d+\.\d+\s")


def read_asc(path: str | Path, meter: BusLoadMeter) -> int:
    """Feed a Vector ASC log to ``meter`` through python-can's ASCReader, surviving bad lines.

    python-can's reader stops at a line it cannot parse; here that line is reported as
    ``file:line``, counted, and reading resumes after it with the same header.
    """
    lines = Path(path).read_text(encoding="utf-8", errors="replace").splitlines(keepends=True)
    first = next((i for i, ln in enumerate(lines) if _ASC_DATA_LINE.match(ln)), len(lines))
    header, start, frames = lines[:first], first, 0
    while True:
        feed = _LineFeed(header, lines, start)
        try:
            for msg in can.ASCReader(feed):  # type: ignore[arg-type]
                try:
                    meter.add_message(msg)
                    frames += 1
                except Exception as exc:
                    meter.bad_line(f"{path}:{feed.pos}", f"{type(exc).__name__}: {exc}")
            return frames
        except Exception as exc:
            meter.bad_line(f"{path}:{feed.pos}", f"{type(exc).__name__}: {exc}")
            if feed.pos <= start:  # no progress: give up rather than loop
                return frames
            start = feed.pos


def analyse_log(
    path: str | Path,
    meter: BusLoadMeter | None = None,
    **kwargs: Any,
) -> BusLoadMeter:
    """Account a whole log file into a meter.

    ``.log``: own fast candump parser; ``.asc``: python-can's ASCReader, resumed after bad
    lines; anything else (``.blf``, ``.trc``, ...): python-can's LogReader.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"log file not found: {path}")
    meter = meter or BusLoadMeter(**kwargs)
    meter.sources.append(str(path))
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] == ".log":
        read_candump(path, meter)
    elif suffixes and suffixes[-1] == ".asc":
        read_asc(path, meter)
    else:
        read_with_python_can(path, meter)
    return meter
