"""Bits on the wire of many CAN frames at once (numpy), equal frame for frame to
:func:`dphil.canbus.framebits.frame_bits` (and so, for classical frames, to can-utils'
``canframelen``).

Why: counting stuff bits one frame at a time costs microseconds per frame in Python; here the
CRC-15 and the stuffing state machine of :mod:`dphil.canbus.framebits` (its own tables) step
through one byte of every frame at once, so a 64k-frame chunk costs a few dozen array operations.

The exact classical stream is SOF..CRC (header, data, CRC-15), stuff bits counted over all of
it, plus the 13 fixed-form bits.  Frames of one call share their data length ``n`` and ID
format, so no frame needs masking:

* the header (19 bits with an 11-bit ID, 39 with a 29-bit ID, SOF first) is fed as 5 bytes
  behind a neutral prefix ``...0101`` that ends in 1 just before SOF: alternating bits never
  stuff, and after SOF (0) the state is "last 0, run 1" as if the stream had started there;
* the CRC over the same 5 bytes is unchanged by leading zeros (initial value 0), then the ``n``
  data bytes, then the 15 CRC bits go through the stuffing tables as 7 + 8 bits.

CAN FD (:func:`fd_bits`): the same tables over the header and the data, without CRC (the CRC
field has fixed stuff bits only), see the notes there.
"""

from __future__ import annotations

import numpy as np

from dphil.canbus.framebits import _CRC15, _STUFF, Stuffing, fd_len2dlc

_T_CRC = np.array(_CRC15, dtype=np.intp)
_T_ST8 = np.array(_STUFF[8], dtype=np.intp)
_T_ST7 = np.array(_STUFF[7], dtype=np.intp)
_FOOTER_IFS = 13  # CRC delimiter, ACK slot, ACK delimiter, EOF 7, intermission 3
#: the neutral prefix in front of the 40-bit header word: alternating bits, 1 right before SOF
_PREFIX_STD = (0x5555555555 & ((1 << 21) - 1)) << 19  # 21 bits before a 19-bit header
_PREFIX_EXT = 1 << 39  # 1 bit before a 39-bit header


def _header(arb: np.ndarray, extended: bool, dlc: int) -> np.ndarray:
    """The unstuffed header SOF..DLC of data frames (RTR 0) as int64, as ``classical_stream``."""
    if extended:
        word = ((arb >> 18) & 0x7FF) << 2 | 0b11
        word = (word << 18 | (arb & 0x3FFFF)) << 3
        return word << 4 | dlc
    return ((arb & 0x7FF) << 3) << 4 | dlc


def classical_bits(
    arb: np.ndarray, extended: bool, data: np.ndarray, stuffing: Stuffing = Stuffing.EXACT
) -> np.ndarray:
    """Bits SOF..IFS of classical data frames with IDs ``arb`` and data ``data`` (uint8, one row
    of ``n`` <= 8 bytes per frame), all of one ID format; int64, one per frame."""
    count, n = data.shape
    if n > 8:
        raise ValueError(f"classical CAN frames with {n} data bytes (at most 8)")
    if stuffing is Stuffing.NONE:
        return np.full(count, (67 if extended else 47) + 8 * n, dtype=np.int64)
    if stuffing is Stuffing.WORST:
        return np.full(count, (80 if extended else 55) + 10 * n, dtype=np.int64)
    head = _header(arb.astype(np.int64), extended, n)
    fed = head | (_PREFIX_EXT if extended else _PREFIX_STD)
    crc = np.zeros(count, dtype=np.intp)
    state = np.zeros(count, dtype=np.intp)
    stuffed = np.zeros(count, dtype=np.intp)
    for shift in (32, 24, 16, 8, 0):
        byte = ((head >> shift) & 0xFF).astype(np.intp)
        crc = _T_CRC[(crc >> 7) ^ byte] ^ ((crc << 8) & 0x7FFF)
        entry = _T_ST8[(state << 8) | ((fed >> shift) & 0xFF).astype(np.intp)]
        stuffed += entry & 3
        state = entry >> 2
    for j in range(n):
        byte = data[:, j].astype(np.intp)
        crc = _T_CRC[(crc >> 7) ^ byte] ^ ((crc << 8) & 0x7FFF)
        entry = _T_ST8[(state << 8) | byte]
        stuffed += entry & 3
        state = entry >> 2
    entry = _T_ST7[(state << 7) | (crc >> 8)]
    stuffed += entry & 3
    entry = _T_ST8[((entry >> 2) << 8) | (crc & 0xFF)]
    stuffed += entry & 3
    return (stuffed + ((39 if extended else 19) + 8 * n + 15 + _FOOTER_IFS)).astype(np.int64)


# --- CAN FD -----------------------------------------------------------------------------------
# The header SOF..DLC (22 bits with an 11-bit ID, 41 with a 29-bit ID) behind a neutral prefix
# (alternating bits ending in 1 just before SOF, as above) is 3 or 6 whole bytes; then the data.
# Dynamic stuff bits are counted over header + data without the last bit (a stuff bit due after
# the last data bit is covered by the first fixed stuff bit of the CRC field), and for the data
# phase of a BRS frame those after the first 16 (35) bits, SOF up to the bit before BRS.
_FD_PREFIX = {False: (0b01 << 22, 3), True: (0b1010101 << 41, 6)}  # (prefix, header bytes)
_T_ST2 = np.array(_STUFF[2], dtype=np.intp)


def _fd_header(arb: np.ndarray, extended: bool, brs: np.ndarray, esi: np.ndarray,
               dlc: int) -> np.ndarray:
    """The unstuffed FD header SOF..DLC as int64, as ``fd_stream``."""
    tail = (0b10 << 2 | brs.astype(np.int64) << 1 | esi.astype(np.int64)) << 4 | dlc
    if extended:
        word = ((arb >> 18) & 0x7FF) << 2 | 0b11
        word = (word << 18 | (arb & 0x3FFFF)) << 1
        return word << 8 | tail
    return ((arb & 0x7FF) << 2) << 8 | tail


def fd_bits(arb: np.ndarray, extended: bool, brs: np.ndarray, esi: np.ndarray,
            data: np.ndarray, stuffing: Stuffing = Stuffing.EXACT) -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """(bits SOF..IFS, data-phase bits if sent with BRS) of CAN FD frames with IDs ``arb``,
    flags ``brs`` and ``esi`` and data ``data`` (uint8, one row of a valid FD length ``n`` per
    frame, padded), all of one ID format; int64, equal frame for frame to
    :func:`~dphil.canbus.framebits.frame_bits` and :func:`~dphil.canbus.framebits.fd_phase_bits`
    (the second only means something for the frames with BRS)."""
    count, n = data.shape
    hbits = (41 if extended else 22) + 8 * n
    fixed = (28 if n <= 16 else 33) + 2 + 7 + 3  # CRC field and delimiter; ACK, EOF, IFS
    arb_bits = 36 if extended else 17  # SOF .. BRS
    if stuffing is not Stuffing.EXACT:
        stuff = 0 if stuffing is Stuffing.NONE else (hbits - 1) // 4
        arb_stuff = 0 if stuffing is Stuffing.NONE else arb_bits // 4
        total = np.full(count, hbits + stuff + fixed, dtype=np.int64)
        return total, total - (arb_bits + arb_stuff + 1 + 2 + 7 + 3)
    prefix, nbytes = _FD_PREFIX[extended]
    fed = _fd_header(arb.astype(np.int64), extended, brs, esi, fd_len2dlc(n)) | prefix
    columns = [((fed >> (8 * k)) & 0xFF).astype(np.intp) for k in range(nbytes - 1, -1, -1)]
    columns += [data[:, j].astype(np.intp) for j in range(n)]
    state = np.zeros(count, dtype=np.intp)
    stuffed = np.zeros(count, dtype=np.intp)
    nominal = stuffed
    for k, byte in enumerate(columns[:-1]):
        if k == nbytes - 1:  # the split: 2 more header bits after these bytes (16 or 35 in all)
            nominal = stuffed + (_T_ST2[(state << 2) | (byte >> 6)] & 3)
        entry = _T_ST8[(state << 8) | byte]
        stuffed = stuffed + (entry & 3)
        state = entry >> 2
    if len(columns) == nbytes:  # no data: the split is in the last header byte
        nominal = stuffed + (_T_ST2[(state << 2) | (columns[-1] >> 6)] & 3)
    stuffed = stuffed + (_T_ST7[(state << 7) | (columns[-1] >> 1)] & 3)  # not the last bit
    total = (stuffed + (hbits + fixed)).astype(np.int64)
    return total, total - (nominal + (arb_bits + 1 + 2 + 7 + 3)).astype(np.int64)
