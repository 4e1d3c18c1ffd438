"""Log files into a meter: one registry from file suffix to reader (as python-can's readers).

:data:`READERS` maps a suffix to a function ``reader(path, meter) -> frames``: dphil's
vectorised candump reader for ``.log``, python-can's ASCReader resumed after bad lines for
``.asc``, python-can's BLFReader checked against the file header for ``.blf``, and
python-can's own reader for every other suffix python-can reads (``.csv``, ``.trc``,
``.mf4``, ``.db``, and ``.gz`` of those).  Nothing is lost silently: a record python-can
yields with fewer data bytes than its DLC, a record the meter cannot account and a reader that
stops early are counted as bad lines; a BLF file holding less than its header declares is
counted too and noted in :attr:`BusLoadMeter.incomplete_sources`.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import can
from can.io.player import MESSAGE_READERS as PYTHON_CAN_READERS

from dphil.busload import blf
from dphil.busload.accounting import BusLoadMeter
from dphil.busload.vectorised import read_candump
from dphil.errors import LogFormatError

log = logging.getLogger(__name__)

#: reader(path, meter) -> frames accounted
Reader = Callable[[Path, BusLoadMeter], int]


def _describe(exc: BaseException) -> str:
    text = str(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _account(meter: BusLoadMeter, msg: can.Message) -> None:
    """Account one record of a python-can reader; a record shorter than its DLC is refused."""
    if not (msg.is_error_frame or msg.is_remote_frame):
        n = len(msg.data or b"")
        want = msg.dlc if msg.is_fd else min(msg.dlc, 8)
        if n < want:
            raise ValueError(f"DLC {msg.dlc} but {n} data bytes (a frame needs all its bytes)")
    meter.add_message(msg)


def _feed(records: Iterable[can.Message], path: Path, meter: BusLoadMeter) -> tuple[int, int]:
    """Account every record; returns (frames accounted, records read)."""
    frames = count = 0
    try:
        for msg in records:
            count += 1
            try:
                _account(meter, msg)
                frames += 1
            except Exception as exc:  # one bad record: counted, skipped
                meter.bad_line(f"{path}:record {count}", _describe(exc))
    except Exception as exc:
        meter.bad_line(f"{path}:after record {count}", f"reader stopped: {_describe(exc)}")
    return frames, count


def read_with_python_can(path: Path, meter: BusLoadMeter) -> int:
    """Feed any log python-can reads (CSV, TRC, MF4, ...) to ``meter``.

    python-can's readers stop at a record they cannot parse; the error is reported with the
    file and the number of records read before it, and what was read is kept.
    """
    try:
        reader = can.LogReader(str(path))
    except Exception as exc:
        raise LogFormatError(f"{path}: cannot open as a CAN log: {_describe(exc)}") from exc
    try:
        return _feed(reader, path, meter)[0]
    finally:
        reader.stop()


def read_blf(path: Path, meter: BusLoadMeter) -> int:
    """Feed a BLF log through python-can's BLFReader, then check it against its header."""
    try:
        header = blf.read_header(path)
        reader = can.BLFReader(str(path))
    except Exception as exc:
        raise LogFormatError(f"{path}: not a BLF file: {_describe(exc)}") from exc
    try:
        frames, records = _feed(reader, path, meter)
    finally:
        reader.stop()
    warning = blf.check(path, records, header)
    if warning:
        meter.incomplete(str(path), warning)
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


#: a line with a CAN frame's shape (timestamp, channel, ID, direction) whatever its values
_ASC_FRAME_LIKE = re.compile(r"^\s*\S+\s+(?:CANFD\s+)?\d+\s+(?:\S+\s+){0,2}(?:Rx|Tx)\b")


def read_asc(path: Path, meter: BusLoadMeter) -> int:
    """Feed a Vector ASC log to ``meter`` through python-can's ASCReader, surviving bad lines.

    python-can's reader stops at a line it cannot parse; here that line is reported as
    ``file:line``, counted, and reading resumes after it with the same header.  A frame line
    with fewer data bytes than its DLC is a bad line too (python-can would give a shorter frame).
    A line with a frame's shape (timestamp, channel, ID, Rx/Tx) that the reader passed over
    without a frame (a corrupt timestamp, say) is a bad line as well: nothing is lost unseen.
    """
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines(keepends=True)
    first = next((i for i, ln in enumerate(lines) if _ASC_DATA_LINE.match(ln)), len(lines))
    cut = None  # a last line without its end of line, in a log without End TriggerBlock:
    if (lines and not lines[-1].endswith(("\n", "\r")) and lines[-1].strip()  # cut off
            and not any(_ASC_END.match(ln) for ln in lines[first:])):  # (its last byte
        cut, lines = lines[-1], lines[:-1]  # "0" of "01" would read as 0x00): not read
    header, start, frames = lines[:first], first, 0
    seen: set[int] = set()  # line numbers that gave a frame or a bad-line report
    while True:
        feed = _LineFeed(header, lines, start)
        try:
            for msg in can.ASCReader(feed):  # type: ignore[arg-type]
                seen.add(feed.pos)
                try:
                    _account(meter, msg)
                    frames += 1
                except Exception as exc:
                    meter.bad_line(f"{path}:{feed.pos}", _describe(exc))
            break
        except Exception as exc:
            seen.add(feed.pos)
            meter.bad_line(f"{path}:{feed.pos}", _describe(exc))
            if feed.pos <= start:  # no progress: give up rather than loop
                break
            start = feed.pos
    for i in range(first, len(lines)):
        if i + 1 not in seen and _ASC_FRAME_LIKE.match(lines[i]):
            seen.add(i + 1)
            meter.bad_line(f"{path}:{i + 1}", f"{lines[i].strip()!r}: a frame line python-can's "
                           "ASC reader passed over without a frame (skipped)")
    if cut is not None:
        meter.bad_line(f"{path}:{len(lines) + 1}", f"{cut.strip()[:60]!r}: the log ends inside "
                       "this line (cut short)")
    _asc_end(path, lines, first, seen, meter, cut_said=cut is not None)
    return frames


_ASC_END = re.compile(r"^\s*End\s+TriggerBlock", re.IGNORECASE)


def _asc_end(path: Path, lines: list[str], first: int, seen: set[int],
             meter: BusLoadMeter, cut_said: bool = False) -> None:
    """An ASC log ends with ``End TriggerBlock``; without it, it was cut short (a recording
    stopped by a kill, a copy cut off): said, and a last line cut inside is a bad line."""
    if first >= len(lines) or any(_ASC_END.match(ln) for ln in lines[first:]):
        return
    last = max(i for i in range(first, len(lines)) if lines[i].strip()) \
        if any(ln.strip() for ln in lines[first:]) else None
    if (not cut_said and last is not None and last + 1 not in seen
            and lines[last].lstrip()[:1].isdigit()):
        meter.bad_line(f"{path}:{last + 1}", f"{lines[last].strip()[:60]!r}: the log ends "
                       "inside this line (cut short)")
    meter.incomplete(str(path), "no 'End TriggerBlock': the log was cut short; the frames "
                                "before the cut are counted")


#: file suffix (lower case) -> reader; python-can's suffixes first, dphil's own readers over them
READERS: dict[str, Reader] = {suffix: read_with_python_can for suffix in PYTHON_CAN_READERS}
READERS.update({".gz": read_with_python_can, ".log": read_candump, ".asc": read_asc})
READERS[".blf"] = read_blf


def reader_for(path: Path) -> Reader:
    """The registered reader of a log file, by its last suffix (case-insensitive)."""
    suffix = path.suffix.lower()
    reader = READERS.get(suffix)
    if reader is None:
        raise LogFormatError(
            f"{path}: unknown log format {suffix or '(no suffix)'!r}; "
            f"known: {', '.join(sorted(READERS))}"
        )
    return reader


def _check_path(path: Path) -> None:
    if path.is_dir():
        raise IsADirectoryError(f"log {path}: is a directory, not a log file")
    if not path.exists():
        raise FileNotFoundError(f"log file not found: {path}")
    if not path.is_file():
        raise LogFormatError(f"log {path}: not a regular file")


def analyse_log(path: str | Path, meter: BusLoadMeter | None = None, **kwargs: Any) -> BusLoadMeter:
    """Account a whole log file into a meter (a new one from ``kwargs`` if none is given).

    The reader is chosen by suffix from :data:`READERS`; an unknown suffix, a directory or a
    missing file is refused before anything is read.  A new meter's memory does not grow with
    the log; if the log is out of time order beyond the meter's reorder margin, it is read a
    second time into a meter that keeps every frame until the report (exact for any order).
    """
    path = Path(path)
    _check_path(path)
    reader = reader_for(path)
    own = meter is None
    meter = meter or BusLoadMeter(**kwargs)
    meter.sources.append(str(path))
    reader(path, meter)
    if own and meter.late_frames and "reorder_margin" not in kwargs:
        log.info("%s: %d frames out of time order by more than %d frames: analysed again, "
                 "holding every frame until the report", path, meter.late_frames,
                 meter.reorder_margin)
        return analyse_log(path, None, reorder_margin=None, **kwargs)
    return meter
