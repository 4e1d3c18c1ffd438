"""The vectorised candump ``-L`` reader: a chunk of lines parsed and counted with numpy.

Why: parsing and bit counting one line at a time in Python is the cost of ``dphil busload`` on
a big log.  Here the file is read in chunks of :data:`CHUNK_BYTES` (ending at a newline) as
byte arrays, and the common lines ``(seconds) iface ID#HEX`` and ``(seconds) iface ID##FHEX``
(CAN FD; optionally `` R``/`` T``) are handled for all lines of a chunk at once:

* lines are grouped by length; within a group, a template (the first line, checked with a
  regular expression) gives the column of every field, and every line with the same layout
  (same separators at the same columns, digits, hex and printable characters where the
  template has them) is decoded column-wise (:mod:`dphil.busload.linecols`): timestamp digits
  into an integer divided by a power of ten (one correctly rounded division, the same double as
  ``float()``), ID, FD flags and data from hex;
* bits for all those frames: :func:`dphil.busload.vbits.classical_bits` (CRC-15 and stuffing
  tables stepped across frames) and :func:`dphil.busload.vbits.fd_bits` (the stuffing tables
  over header and data, and the data phase of BRS frames), equal to the line parser's;
* every other line (remote, error frames, raw DLC ``_N``, 11-bit IDs above 7FF, more than 15
  significant timestamp digits, whitespace other than single spaces, non-ASCII, bad lines, ...)
  goes to the line parser (:mod:`dphil.busload.candump`), with its line number, so frames,
  error frames, bad lines and their messages are exactly the line parser's.

A chunk holding a lone carriage return (a line break for Python's text files, not for this
reader) goes to the line parser whole.
"""

from __future__ import annotations

import io
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from dphil.busload.accounting import BusLoadMeter
from dphil.busload.candump import ERROR_FRAME, parse_line, read_lines
from dphil.busload.linecols import Layout, all_valid, layout, values
from dphil.busload.vbits import classical_bits, fd_bits
from dphil.canbus.framebits import fd_padded_len

#: bytes read at a time (cut back to the last newline)
CHUNK_BYTES = 1 << 21
#: frames counted per call of the bit counter (small enough to stay in the CPU caches)
BITS_BATCH = 1 << 14
#: lines of other lengths go to the line parser (a 64-byte CAN FD line has some 170 characters)
_MIN_LINE, _MAX_LINE = len("(0) a 1#"), 240
_TEMPLATES_PER_LENGTH = 16


@dataclass
class _Decoded:
    """The frames of one chunk found by the vectorised parser, by line position."""

    lines: list[np.ndarray]
    ts: list[np.ndarray]
    keys: list[np.ndarray]
    bits: list[np.ndarray]
    saving: list[np.ndarray | None]  # bus time saved (CAN FD with BRS at a data bitrate)


def _batched(count: int) -> list[slice]:
    return [slice(i, i + BITS_BATCH) for i in range(0, count, BITS_BATCH)]


def _fd_frames(arb: np.ndarray, extended: bool, flags: np.ndarray, data: np.ndarray,
               meter: BusLoadMeter) -> tuple[np.ndarray, np.ndarray | None]:
    """(bits, bus time saved or None) of CAN FD frames, as :meth:`BusLoadMeter.fd_bits`: the
    data padded with zeros to a valid length, BRS = flags bit 0, ESI = bit 1."""
    n = fd_padded_len(data.shape[1])
    if n != data.shape[1]:
        padded = np.zeros((len(data), n), dtype=np.uint8)
        padded[:, : data.shape[1]] = data
        data = padded
    brs, esi = (flags & 1) > 0, (flags & 2) > 0
    parts = [fd_bits(arb[s], extended, brs[s], esi[s], data[s], meter.stuffing)
             for s in _batched(len(arb))]
    bits = np.concatenate([p[0] for p in parts])
    if meter.data_bitrate is None or not brs.any():
        return bits, None
    data_bits = np.concatenate([p[1] for p in parts])
    return bits, np.where(brs, data_bits * (1.0 - meter.bitrate / meter.data_bitrate), 0.0)


def _decode(rows: np.ndarray, lay: Layout, meter: BusLoadMeter,
            out: _Decoded, lines: np.ndarray) -> np.ndarray:
    """Decode the rows that follow ``lay``; returns which did (they go into ``out``)."""
    ok, ts, arb, data, flags = values(rows, lay, all_valid(rows, lay))
    if not ok.any():
        return ok
    sel = np.flatnonzero(ok) if not ok.all() else slice(None)
    arb, data = arb[sel], data[sel]
    saving = None
    if flags is None:
        bits = np.concatenate([classical_bits(arb[s], lay.extended, data[s], meter.stuffing)
                               for s in _batched(len(arb))])
    else:
        bits, saving = _fd_frames(arb, lay.extended, flags[sel], data, meter)
    out.lines.append(lines[sel])
    out.ts.append(ts[sel])
    out.keys.append(arb | (1 << 31) if lay.extended else arb)
    out.bits.append(bits)
    out.saving.append(saving)
    return ok


def _vector_lines(b: np.ndarray, data: bytes, starts: np.ndarray, length: np.ndarray,
                  meter: BusLoadMeter, out: _Decoded) -> np.ndarray:
    """Decode every simple line it can; returns a mask of the lines done."""
    done = np.zeros(len(starts), dtype=bool)
    cand = np.flatnonzero((length >= _MIN_LINE) & (length <= _MAX_LINE)
                          & (b[np.minimum(starts, len(b) - 1)] == ord("(")))
    if not len(cand):
        return done
    order = cand[np.argsort(length[cand].astype(np.uint8), kind="stable")]
    lens = length[order]
    bounds = np.flatnonzero(np.diff(lens)) + 1
    for group in np.split(order, bounds):
        size = int(length[group[0]])
        view = sliding_window_view(b, size)
        remaining = group
        for _ in range(_TEMPLATES_PER_LENGTH):
            if not len(remaining):
                break
            s = int(starts[remaining[0]])
            lay = layout(data[s : s + size])
            if lay is None:
                remaining = remaining[1:]
                continue
            ok = _decode(view[starts[remaining]], lay, meter, out, remaining)
            done[remaining[ok]] = True
            ok[0] = True  # a template that fails its own checks goes to the line parser
            remaining = remaining[~ok]
    return done


def _scalar_lines(data: bytes, starts: np.ndarray, stops: np.ndarray, todo: np.ndarray,
                  name: str, first_line: int, meter: BusLoadMeter) -> tuple[list[tuple[
                      int, float, int, int, float]], int]:
    """The line parser on the lines ``todo``: (position, frame) of each frame, error frames."""
    frames = []
    errors = 0
    for i in todo.tolist():
        text = data[starts[i] : stops[i]].decode("utf-8", errors="replace")
        try:
            got = parse_line(text, meter)
        except (ValueError, IndexError) as exc:
            meter.bad_line(f"{name}:{first_line + i}", str(exc))
            continue
        if got == ERROR_FRAME:
            meter.add_error_frame(0.0)
            errors += 1
        elif isinstance(got, tuple):
            frames.append((i, *got))
    return frames, errors


def read_chunk(data: bytes, name: str, first_line: int, meter: BusLoadMeter) -> tuple[int, int]:
    """Account the lines of ``data`` (whole lines; the last may lack its newline), numbered
    from ``first_line``; returns (lines, frames accounted, error frames included)."""
    if b"\r" in data and re.search(rb"\r(?!\n)", data):
        text = list(io.TextIOWrapper(io.BytesIO(data), encoding="utf-8", errors="replace"))
        return len(text), read_lines(text, name, meter, first_line)
    b = np.frombuffer(data, dtype=np.uint8)
    ends = np.flatnonzero(b == ord("\n"))
    if not len(ends) or ends[-1] != len(b) - 1:
        ends = np.append(ends, len(b))
    starts = np.concatenate(([0], ends[:-1] + 1))
    stops = ends.copy()
    crlf = (ends > starts) & (b[np.maximum(ends - 1, 0)] == ord("\r"))
    stops[crlf] -= 1
    out = _Decoded([], [], [], [], [])
    done = _vector_lines(b, data, starts, stops - starts, meter, out)
    scalar, errors = _scalar_lines(data, starts, stops, np.flatnonzero(~done), name,
                                   first_line, meter)
    ts, keys, bits, saving = _merged(out, scalar)
    meter.add_frames(ts, keys, bits, saving)
    return len(ends), len(ts) + errors


def _merged(out: _Decoded, scalar: list[tuple[int, float, int, int, float]]) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """(timestamps, keys, bits, bus time saved or None if none is) of the frames of the
    vectorised and the line parser, in line order."""
    if scalar:
        pos, s_ts, s_keys, s_bits, s_saving = (np.array(c) for c in zip(*scalar, strict=True))
        out.lines.append(pos)
        out.ts.append(s_ts.astype(np.float64))
        out.keys.append(s_keys.astype(np.int64))
        out.bits.append(s_bits.astype(np.int64))
        out.saving.append(s_saving.astype(float))
    if not out.lines:
        return np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), None
    lines, ts, keys, bits = (np.concatenate(c) for c in (out.lines, out.ts, out.keys, out.bits))
    saving = None
    if any(s is not None and s.any() for s in out.saving):
        saving = np.concatenate([np.zeros(len(p)) if s is None else s
                                 for p, s in zip(out.lines, out.saving, strict=True)])
    if len(out.lines) > 1:
        order = np.argsort(lines, kind="stable")  # line order: IDs are listed as first seen
        ts, keys, bits = ts[order], keys[order], bits[order]
        saving = None if saving is None else saving[order]
    return ts, keys, bits, saving


def _chunks(fh: BinaryIO) -> Iterator[bytes]:
    """The file in pieces of whole lines (the last one may lack its newline)."""
    rest = bytearray()
    while True:
        block = fh.read(CHUNK_BYTES)
        if not block:
            if rest:
                yield bytes(rest)
            return
        cut = block.rfind(b"\n")
        if cut < 0:
            rest += block  # a line longer than a chunk: read on
            continue
        rest += block[: cut + 1]
        yield bytes(rest)
        rest = bytearray(block[cut + 1 :])


def read_candump(path: str | Path, meter: BusLoadMeter) -> int:
    """Feed a candump ``-L`` log to ``meter``; returns frames accounted (error frames included).

    A bad line (truncated, garbage, bad hex, ...) is reported as ``file:line: reason`` through
    :meth:`BusLoadMeter.bad_line` and skipped, exactly as by the line parser.
    """
    path = Path(path)
    frames, line = 0, 1
    with path.open("rb") as fh:
        for chunk in _chunks(fh):
            lines, got = read_chunk(chunk, str(path), line, meter)
            line += lines
            frames += got
    return frames
