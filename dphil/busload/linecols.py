"""The columns of candump ``-L`` lines of one shape: where each field is, and its values for
many lines at once (the vectorised reader's parser, :mod:`dphil.busload.vectorised`).

A line ``(seconds) iface ID#HEX`` (classical, up to 8 bytes) or ``(seconds) iface ID##F HEX``
(CAN FD: one flags digit, BRS = 1 and ESI = 2, then up to 64 bytes), optionally followed by
`` R`` or `` T``, has its fields at fixed columns once its length and the lengths of its
fields are known: a template line, checked with a regular expression, gives them
(:func:`layout`), and every line of the same length with the same separators at the same
columns and digits, hex and printable characters where the template has them is decoded
column-wise (:func:`values`).  Anything else is for the line parser.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from dphil.busload.accounting import MAX_ABS_TIMESTAMP_S

_SIMPLE = re.compile(
    rb"\(([0-9]*)(\.?)([0-9]*)\) ([\x21-\x7e]+) ([0-9A-Fa-f]{1,8})#(#[0-9A-Fa-f])?"
    rb"((?:[0-9A-Fa-f]{2}){0,64})( [RTrt])?\Z"
)
_EXACT_DIGITS = 15  # a sum of up to 15 decimal digits is exact in a float64 matrix product
_PRINTABLE = bytes(range(0x21, 0x7F))
_HEX_DIGITS = b"0123456789abcdefABCDEF"
_CLASSICAL_HEX = 16  # at most 8 data bytes in a classical frame


@dataclass(frozen=True)
class Layout:
    """Columns of the fields of one line shape (all lines of a group have the same length)."""

    struct: np.ndarray  # columns of '(', ')', spaces, '#', '.'
    struct_bytes: np.ndarray
    int_digits: slice
    frac_digits: slice
    iface: slice
    ident: slice
    data: slice
    suffix: int | None
    flags: int | None  # the column of the CAN FD flags digit (None: a classical frame)

    @property
    def extended(self) -> bool:
        """A 29-bit ID (more than 3 hex digits)."""
        return self.ident.stop - self.ident.start > 3


def layout(line: bytes) -> Layout | None:
    """The layout of a simple classical or CAN FD line, None if ``line`` is not one."""
    m = _SIMPLE.match(line)
    if m is None or not (m.group(1) or m.group(3)) or len(m.group(1) + m.group(3)) > 17:
        return None
    fd = m.group(6) is not None
    if not fd and len(m.group(7)) > _CLASSICAL_HEX:
        return None
    close, sp2, hsh = m.end(3), m.end(4), m.end(5)
    struct = [0, close, close + 1, sp2, hsh]
    if fd:
        struct.append(hsh + 1)
    if m.group(2):
        struct.append(m.start(2))
    suffix = None
    if m.group(8):
        struct.append(m.start(8))
        suffix = m.start(8) + 1
    cols = np.array(struct, dtype=np.intp)
    return Layout(
        struct=cols,
        struct_bytes=np.frombuffer(line, dtype=np.uint8)[cols],
        int_digits=slice(1, m.end(1)),
        frac_digits=slice(m.start(3), close),
        iface=slice(close + 2, sp2),
        ident=slice(sp2 + 1, hsh),
        data=slice(m.start(7), m.end(7)),
        suffix=suffix,
        flags=hsh + 2 if fd else None,
    )


def _hex(cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(value, row is all hex) of ASCII hex digits, one row per line."""
    digit = cols - np.uint8(48)
    letter = (cols | np.uint8(32)) - np.uint8(97)
    is_digit = digit <= 9
    ok = np.asarray((is_digit | (letter <= 5)).all(axis=1))
    return np.where(is_digit, digit, letter + np.uint8(10)), ok


def _number(digits: np.ndarray) -> np.ndarray:
    """Rows of decimal digit values (0..9) as integers, exactly (int64)."""
    width = digits.shape[1]
    if width <= _EXACT_DIGITS:  # a float64 matrix product of integers below 2**53 is exact
        weights = 10.0 ** np.arange(width - 1, -1, -1)
        return (digits.astype(np.float64) @ weights).astype(np.int64)
    return digits.astype(np.int64) @ (10 ** np.arange(width - 1, -1, -1, dtype=np.int64))


def _timestamps(rows: np.ndarray, lay: Layout) -> tuple[np.ndarray, np.ndarray]:
    """(timestamps, row is valid) from the digit columns: one integer over a power of ten, the
    same double as ``float()`` gives (both are the correctly rounded quotient)."""
    whole, frac = rows[:, lay.int_digits] - np.uint8(48), rows[:, lay.frac_digits] - np.uint8(48)
    nf = frac.shape[1]
    exact = _number(whole) * 10**nf + _number(frac)
    ts = exact.astype(np.float64) / 10.0**nf
    return ts, (exact < 1 << 53) & (ts <= MAX_ABS_TIMESTAMP_S)


def all_valid(rows: np.ndarray, lay: Layout) -> bool:
    """Whether every row follows the layout (checked with a few C-speed calls on bytes)."""
    if rows[:, lay.struct].tobytes() != lay.struct_bytes.tobytes() * len(rows):
        return False
    if lay.suffix is not None and rows[:, lay.suffix].tobytes().translate(None, b"RTrt"):
        return False
    if lay.flags is not None and rows[:, lay.flags].tobytes().translate(None, _HEX_DIGITS):
        return False
    if rows[:, lay.iface].tobytes().translate(None, _PRINTABLE):
        return False
    for cols in (lay.int_digits, lay.frac_digits):
        digits = rows[:, cols]
        if digits.shape[1] and not digits.tobytes().isdigit():
            return False
    return _fromhex(_padded_id(rows, lay)) is not None and _fromhex(rows[:, lay.data]) is not None


def _padded_id(rows: np.ndarray, lay: Layout) -> np.ndarray:
    """The ID columns behind '0' columns, to 4 or 8 hex digits (2 or 4 whole bytes)."""
    ident = rows[:, lay.ident]
    width = ident.shape[1]
    padded = np.full((len(rows), 4 if width <= 4 else 8), ord("0"), dtype=np.uint8)
    padded[:, padded.shape[1] - width :] = ident
    return padded


def _fromhex(cols: np.ndarray) -> bytes | None:
    """The bytes of rows of an even number of hex digits, None if one is not hex."""
    try:
        out = bytes.fromhex(cols.tobytes().decode("ascii"))
    except ValueError:  # UnicodeDecodeError is a ValueError
        return None
    return out if len(out) * 2 == cols.size else None  # fromhex skips whitespace


def values(rows: np.ndarray, lay: Layout, checked: bool) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """(row is valid, timestamps, IDs, data bytes, CAN FD flags or None) of rows of one
    layout; ``checked``: every row is known to follow the layout's character classes."""
    ts, ok = _timestamps(rows, lay)
    ident = rows[:, lay.ident]
    width = ident.shape[1]
    flags = None
    if lay.flags is not None:
        flags, flags_ok = _hex(rows[:, lay.flags : lay.flags + 1])
        flags = flags[:, 0]
        ok &= flags_ok
    if checked:
        raw = _fromhex(_padded_id(rows, lay))
        assert raw is not None
        arb = np.frombuffer(raw, dtype=">u2" if width <= 4 else ">u4").astype(np.int64)
        data = np.frombuffer(_fromhex(rows[:, lay.data]) or b"", dtype=np.uint8)
        data = data.reshape(len(rows), -1) if len(rows) else data.reshape(0, 0)
    else:
        ok &= (rows[:, lay.struct] == lay.struct_bytes).all(axis=1)
        ok &= ((rows[:, lay.iface] - np.uint8(33)) <= 93).all(axis=1)
        if lay.suffix is not None:
            mark = rows[:, lay.suffix] | np.uint8(32)
            ok &= (mark == ord("r")) | (mark == ord("t"))
        for cols in (lay.int_digits, lay.frac_digits):
            ok &= ((rows[:, cols] - np.uint8(48)) <= 9).all(axis=1)
        nibbles, id_ok = _hex(ident)
        arb = nibbles.astype(np.int64) @ (16 ** np.arange(width - 1, -1, -1, dtype=np.int64))
        nibbles, data_ok = _hex(rows[:, lay.data])
        data = (nibbles[:, 0::2] << np.uint8(4)) | nibbles[:, 1::2]
        ok &= id_ok & data_ok
    ok &= arb <= (0x1FFFFFFF if width > 3 else 0x7FF)
    return ok, ts, arb, data, flags
