"""The candump ``-L`` line parser: one log line -> one accounted frame, or one counted bad line.

The vectorised reader (:mod:`dphil.busload.vectorised`) takes the common classical lines a chunk
at a time and hands every other line to :func:`parse_line`, with its line number; reading a
whole log here (:func:`read_candump_lines`) is the reference it is tested against.

Accepts what python-can's CanutilsLogReader accepts on good lines (same ID, flags, DLC and
data) and what can-utils' candump writes, including Linux ``len8_dlc`` raw DLCs (``_9`` .. ``_F``
after 8 data bytes, ``R8_9`` .. ``R8_F`` for remote frames), whose DLC field value is used for
the bit pattern.  Refused as a bad line (``file:line: reason``, the input echoed as a short
excerpt): wrong field count, bad timestamp (or one more than 1e12 s from 0), an ID that is
not 1..8 hex digits, an 11-bit ID above 7FF, a 29-bit ID with flag bits other than the error
flag (``40000123``: masking it would count a different frame), odd or non-hex data, more than
8 (64 for FD) bytes, a raw-DLC suffix that is not ``_9`` .. ``_F`` after exactly 8 bytes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import can

from dphil.busload.accounting import MAX_ABS_TIMESTAMP_S, BusLoadMeter, excerpt

_HEX = frozenset("0123456789abcdefABCDEF")
_RAW_DLC = {c: int(c, 16) for c in "9ABCDEFabcdef"}
_CAN_ERR_FLAG = 0x20000000
_ID_FLAGS = 0xE0000000  # EFF, RTR and ERR flags of a Linux can_id
_EFF_MASK = 0x1FFFFFFF
_DIRECTIONS = ("R", "T", "r", "t")
_REMOTE = ("R", "r")


def _head(parts: list[str]) -> tuple[float, int, bool, str]:
    """(timestamp, CAN ID, extended, text after the ``#``) of a split candump line."""
    if len(parts) != 3 and not (len(parts) == 4 and parts[3] in _DIRECTIONS):
        raise ValueError(f"expected '(time) channel ID#data [R|T]', got {len(parts)} fields")
    stamp = parts[0]
    if stamp[0] != "(" or stamp[-1] != ")":
        raise ValueError(f"bad timestamp {excerpt(stamp)} (expected '(seconds)')")
    try:
        ts = float(stamp[1:-1])
    except ValueError:
        raise ValueError(f"bad timestamp {excerpt(stamp)} (not a number)") from None
    if not math.isfinite(ts):
        raise ValueError(f"bad timestamp {excerpt(stamp)} (not finite)")
    if abs(ts) > MAX_ABS_TIMESTAMP_S:
        raise ValueError(f"bad timestamp {excerpt(stamp)} (more than {MAX_ABS_TIMESTAMP_S:g} s "
                         "from 0)")
    frame = parts[2]
    sep = frame.find("#")
    if sep <= 0:
        raise ValueError(f"no '#' after the CAN ID in {excerpt(frame)}")
    id_s = frame[:sep]
    if len(id_s) > 8 or not _HEX.issuperset(id_s):
        raise ValueError(f"bad CAN ID {excerpt(id_s)} (1 to 8 hex digits)")
    can_id = int(id_s, 16)
    ext = len(id_s) > 3
    if not ext and can_id > 0x7FF:
        raise ValueError(f"11-bit CAN ID {id_s!r} out of range (000 to 7FF)")
    if can_id > _EFF_MASK and can_id & _ID_FLAGS != _CAN_ERR_FLAG:
        raise ValueError(
            f"CAN ID {id_s!r} has flag bits above 1FFFFFFF set (29-bit IDs are 00000000 to "
            "1FFFFFFF; 2xxxxxxx is an error frame)"
        )
    return ts, can_id, ext, frame[sep + 1 :]


def _hex_bytes(text: str, what: str) -> bytes:
    try:
        return bytes.fromhex(text)
    except ValueError:
        raise ValueError(f"bad {what} {excerpt(text)} (not hex)") from None


def _fd_message(ts: float, can_id: int, ext: bool, rest: str) -> can.Message:
    """A CAN FD frame ``ID##<flags><data>``; ``rest`` starts with the second ``#``."""
    if len(rest) < 2 or rest[1] not in _HEX:
        raise ValueError(f"bad CAN FD flags in {excerpt(rest)} (one hex digit after '##')")
    flags = int(rest[1], 16)
    if len(rest) % 2 or len(rest) > 130:
        raise ValueError(
            f"bad CAN FD data {excerpt(rest[2:])} (an even number of hex digits, at most 64 bytes)"
        )
    return can.Message(
        timestamp=ts,
        arbitration_id=can_id,
        is_extended_id=ext,
        is_fd=True,
        bitrate_switch=bool(flags & 1),
        error_state_indicator=bool(flags & 2),
        data=_hex_bytes(rest[2:], "CAN FD data"),
        check=False,
    )


def _remote_dlc(rest: str) -> int:
    """The DLC of a remote frame: ``R`` (0), ``R<hex digit>``, or ``R8_9`` .. ``R8_F``."""
    if len(rest) == 1:
        return 0
    if len(rest) == 2 and rest[1] in _HEX:
        return int(rest[1], 16)
    if len(rest) == 4 and rest[1:3] == "8_" and rest[3] in _RAW_DLC:
        return _RAW_DLC[rest[3]]
    raise ValueError(f"bad remote frame DLC {excerpt(rest)} (allowed: R, R0 to RF, R8_9 to R8_F)")


def _classical(rest: str) -> tuple[bool, int, bytes]:
    """(remote, DLC field value, data) of a classical frame from the text after the ``#``."""
    if rest[:1] in _REMOTE:
        return True, _remote_dlc(rest), b""
    under = rest.find("_")
    if under < 0:
        if len(rest) % 2 or len(rest) > 16:
            raise ValueError(f"bad data {excerpt(rest)} (odd length or more than 8 bytes)")
        data = _hex_bytes(rest, "data")
        return False, len(data), data
    suffix = rest[under:]
    dlc = _RAW_DLC.get(suffix[1:]) if len(suffix) == 2 else None
    if dlc is None or under != 16:
        raise ValueError(
            f"bad raw DLC suffix {excerpt(suffix)} after {under // 2} data bytes "
            "(allowed: _9 to _F after exactly 8 bytes)"
        )
    return False, dlc, _hex_bytes(rest[:under], "data")


#: what one line is: nothing (blank), an error frame, or a frame (timestamp, key, bits, saving)
LineResult = tuple[float, int, int, float] | str | None
ERROR_FRAME = "error frame"


def parse_line(line: str, meter: BusLoadMeter) -> LineResult:
    """One candump line: None (blank), :data:`ERROR_FRAME`, or (timestamp, key value
    ``arbitration_id | extended << 31``, bits, bus time saved); ValueError or IndexError for a
    bad line.  The key of a frame is not registered with the meter."""
    parts = line.split()
    if not parts:
        return None
    ts, can_id, ext, rest = _head(parts)
    if can_id > _EFF_MASK:  # the error flag, and only it (checked by _head)
        return ERROR_FRAME
    if rest[:1] == "#":
        bits, saving = meter.fd_bits(_fd_message(ts, can_id, ext, rest))
        return ts, can_id | ext << 31, bits, saving
    remote, dlc, data = _classical(rest)
    return ts, can_id | ext << 31, meter.counter.classical(can_id, ext, remote, dlc, data), 0.0


def read_lines(lines: Iterable[str], name: str, meter: BusLoadMeter, first_line: int = 1) -> int:
    """Account candump lines one by one; returns frames accounted (error frames included)."""
    classical = meter.counter.classical
    ts_append, bits_append, key_append, keys, register = meter.fast_path()
    frames = 0
    for lineno, line in enumerate(lines, first_line):
        parts = line.split()
        if not parts:
            continue
        try:
            ts, can_id, ext, rest = _head(parts)
            if can_id > _EFF_MASK:  # the error flag, and only it (checked by _head)
                meter.add_error_frame(ts)
                frames += 1
                continue
            if rest[:1] == "#":
                meter.add_message(_fd_message(ts, can_id, ext, rest))
                frames += 1
                continue
            if (len(rest) <= 16 and not len(rest) % 2 and rest[:1] not in _REMOTE
                    and "_" not in rest):
                data = _hex_bytes(rest, "data")  # the common case: plain data, inline
                bits = classical(can_id, ext, False, len(data), data)
            else:
                remote, dlc, data = _classical(rest)
                bits = classical(can_id, ext, remote, dlc, data)
        except (ValueError, IndexError) as exc:
            meter.bad_line(f"{name}:{lineno}", str(exc))
            continue
        key = can_id | ext << 31
        idx = keys.get(key)
        if idx is None:
            idx = register(key)
        ts_append(ts)
        bits_append(bits)
        key_append(idx)
        frames += 1
        if not frames & 0xFFF:
            meter.flush_if_full()
    return frames


def read_candump_lines(path: str | Path, meter: BusLoadMeter) -> int:
    """Feed a candump ``-L`` log to ``meter`` line by line (the reference for the vectorised
    reader, :func:`dphil.busload.vectorised.read_candump`); returns frames accounted.

    A bad line (truncated, garbage, bad hex, ...) is reported as ``file:line: reason`` through
    :meth:`BusLoadMeter.bad_line` and skipped.
    """
    path = Path(path)
    with path.open("r", encoding="utf-8", errors="replace") as fh:
        return read_lines(fh, str(path), meter)
