"""Bits on the wire per CAN frame: no stuffing, worst-case stuffing, and exact stuffing.

Why: bus load is bits on the wire over time, and the number of bits depends on the frame format
and on the stuff bits, which depend on the content.  This module is the one place that knows the
frame length; everything else asks it.

Every count includes SOF to EOF plus the 3-bit intermission (IFS), so consecutive frames at 100 %
load are exactly ``bits`` bit times apart.

Classical CAN (ISO 11898-1), ``n`` data bytes:

* ``none``:  47 + 8n (11-bit ID), 67 + 8n (29-bit ID) -- Linux ``can_frame_bits(false, eff,
  false, true, n)`` and can-utils ``canbusload -i``;
* ``worst``: 55 + 10n, 80 + 10n -- the kernel's ``L + (L - 1) // 4`` over SOF..CRC, equal to
  can-utils' default mode;
* ``exact``: the real bit stream SOF..CRC (CRC-15, polynomial 0x4599, initial 0, over SOF..data)
  with a complementary stuff bit after every 5 equal bits (a stuff bit starts the next run, and a
  stuff bit after the last CRC bit counts), plus the 13 fixed-form bits -- can-utils
  ``canbusload -e``.

Remote frames carry no data field on the wire: their DLC field carries the requested length but
``n`` is 0 (as the kernel's ``can_skb_get_frame_len``; can-utils counts ``len`` data bytes for a
remote frame, which matters only for remote frames with DLC > 0).

CAN FD model (ISO 11898-1:2015; can-utils does not handle FD, and the kernel gives none/worst only):
header SOF..DLC of 22 bits (11-bit ID: SOF, ID, RRS, IDE, FDF, res, BRS, ESI, DLC) or 41 bits
(29-bit ID, with SRR, IDE and the 18-bit extension), then the data, then the CRC field with fixed
stuff bits: stuff count 4 + CRC-17 + 6 fixed stuff bits (n <= 16) or 4 + CRC-21 + 7 (n >= 20),
CRC delimiter 1, ACK slot, ACK delimiter, EOF 7 and IFS 3.

* ``none`` and ``worst`` equal the kernel's ``can_frame_bits(true, eff, stuffing, true, n)``
  (worst: ``L + (L - 1) // 4`` dynamic stuff bits over header + data);
* ``exact`` counts the dynamic stuff bits over header + data from the real bits; a stuff
  condition right after the last data bit is covered by the first fixed stuff bit (not counted
  twice).  The CRC field has fixed stuffing only, so its length does not depend on the CRC value.

``frame_bits`` counts bits, all alike.  For the time a BRS frame takes, :func:`fd_phase_bits`
splits them into the nominal phase (SOF to BRS, the CRC delimiter, ACK, EOF, IFS) and the data
phase (ESI, DLC, data, the CRC field without its delimiter, and the stuff bits among them), as
ISO 11898-1 switches at the sample points of BRS and of the CRC delimiter; counting those two
bits whole at the nominal rate errs by less than one bit time.  The bus-load meter weights the
data phase at ``--data-bitrate``; without it every bit is a nominal bit time (an upper bound,
as the kernel's ``can_frame_bits``).
"""

from __future__ import annotations

from enum import StrEnum

import can

#: Valid CAN FD data lengths; a length in between is padded up to the next one on the wire.
FD_LENGTHS: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
_FOOTER_IFS = 3 + 7 + 3  # CRC delimiter, ACK slot, ACK delimiter; EOF; intermission
_FD_FOOTER_IFS = 2 + 7 + 3  # ACK slot, ACK delimiter; EOF; intermission (CRC delim in CRC field)


class Stuffing(StrEnum):
    """How stuff bits are counted."""

    NONE = "none"
    WORST = "worst"
    EXACT = "exact"


_LEN2DLC = tuple(next(code for code, valid in enumerate(FD_LENGTHS) if n <= valid)
                 for n in range(65))


def fd_len2dlc(length: int) -> int:
    """The CAN FD DLC code for a data length (rounded up to the next valid length)."""
    if length > 64:
        raise ValueError(f"CAN FD data length {length} exceeds 64 bytes")
    return _LEN2DLC[max(length, 0)]


def fd_padded_len(length: int) -> int:
    """The number of data bytes an FD frame of ``length`` bytes carries on the wire."""
    return FD_LENGTHS[fd_len2dlc(length)]


# --- CRC-15 (classical CAN) -------------------------------------------------------------------


def _crc15_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 7
        for _ in range(8):
            crc = ((crc << 1) ^ 0x4599) if crc & 0x4000 else crc << 1
            crc &= 0x7FFF
        table.append(crc)
    return tuple(table)


_CRC15 = _crc15_table()


def crc15(stream: int, nbits: int) -> int:
    """CAN CRC-15 of the ``nbits``-bit stream ``stream`` (MSB first, initial value 0).

    With initial value 0 leading zero bits do not change the CRC, so the stream is left-padded
    to whole bytes and processed byte-wise.
    """
    table = _CRC15
    crc = 0
    for byte in stream.to_bytes((nbits + 7) // 8, "big"):
        crc = table[((crc >> 7) ^ byte) & 0xFF] ^ ((crc << 8) & 0x7FFF)
    return crc


# --- stuff-bit counting, table driven ---------------------------------------------------------
# State 0: no bit seen yet; state 1 + 4*b + (run - 1): last bit b, run of 1..4 equal bits (a run
# of 5 is immediately followed by a stuff bit, which starts a run of 1 of the other value).


def _stuff_step(state: int, bit: int) -> tuple[int, int]:
    """One bit through the stuffing state machine: (new state, stuff bits inserted)."""
    if state == 0:
        return 1 + 4 * bit, 0
    last, run = (state - 1) // 4, (state - 1) % 4 + 1
    if bit != last:
        return 1 + 4 * bit, 0
    if run == 4:  # fifth equal bit: stuff bit of the other value follows
        return 1 + 4 * (1 - bit), 1
    return state + 1, 0


def _stuff_tables() -> tuple[list[int], ...]:
    """For chunk widths 1..8: flat list [state << k | chunk] -> new_state << 2 | stuff count."""
    tables: list[list[int]] = [[]]
    for width in range(1, 9):
        table = []
        for state in range(9):
            for chunk in range(1 << width):
                s, count = state, 0
                for i in range(width - 1, -1, -1):
                    s, c = _stuff_step(s, (chunk >> i) & 1)
                    count += c
                table.append(s << 2 | count)
        tables.append(table)
    return tuple(tables)


_STUFF = _stuff_tables()
_STUFF8 = _STUFF[8]


def stuff_count(stream: int, nbits: int) -> int:
    """Number of stuff bits in the ``nbits``-bit stream (MSB first), starting with no history.

    A stuff bit due right after the last bit is counted (as for the classical CRC sequence).
    """
    head = nbits % 8
    state = 0
    total = 0
    if head:
        entry = _STUFF[head][stream >> (nbits - head)]
        total = entry & 3
        state = entry >> 2
        stream &= (1 << (nbits - head)) - 1
    table = _STUFF8
    for byte in stream.to_bytes((nbits - head) // 8, "big"):
        entry = table[state << 8 | byte]
        total += entry & 3
        state = entry >> 2
    return total


def _fd_dynamic_stuff(stream: int, nbits: int, split: int = 0) -> int:
    """Dynamic stuff bits of an FD header + data; one due after the last bit is not counted.
    With ``split``, only those inserted after one of the first ``split`` bits.

    A stuff bit is due after the bit that completes a run of five, so leaving the last bit out
    of the stream (or all bits after the first ``split``) and counting the rest with the stuffing
    tables of :func:`stuff_count` gives the count, equal to the bit-by-bit
    :func:`_fd_dynamic_stuff_reference` (tests/canbus/test_framebits.py)."""
    fed = nbits - 1 if not split else min(nbits - 1, split)
    if fed <= 0:
        return 0
    return stuff_count(stream >> (nbits - fed), fed)


def _fd_dynamic_stuff_reference(stream: int, nbits: int, split: int = 0) -> int:
    """:func:`_fd_dynamic_stuff` one bit at a time through the state machine (the reference)."""
    state, total = 0, 0
    for i in range(nbits - 1, -1, -1):
        state, c = _stuff_step(state, (stream >> i) & 1)
        if c and i > 0 and (not split or nbits - i <= split):
            total += 1
    return total


# --- the bit streams --------------------------------------------------------------------------


def classical_stream(
    arbitration_id: int, data: bytes, is_extended: bool, is_remote: bool, dlc: int
) -> tuple[int, int]:
    """Unstuffed classical bit stream SOF..data (before CRC) as (int, number of bits)."""
    n = 0 if is_remote else len(data)
    rtr = 1 if is_remote else 0
    code = dlc if is_remote or (n == 8 and 8 < dlc < 16) else n  # 8 bytes, DLC 9..15: raw
    if is_extended:
        # SOF, base ID 11, SRR=1, IDE=1, ID ext 18, RTR, r1=0, r0=0, DLC 4
        header = (arbitration_id >> 18) & 0x7FF
        header = (header << 2 | 0b11) << 18 | (arbitration_id & 0x3FFFF)
        header = (header << 3 | rtr << 2) << 4 | (code & 0xF)
        hbits = 39
    else:
        # SOF, ID 11, RTR, IDE=0, r0=0, DLC 4
        header = ((arbitration_id & 0x7FF) << 3 | rtr << 2) << 4 | (code & 0xF)
        hbits = 19
    if n:
        return header << (8 * n) | int.from_bytes(data[:n], "big"), hbits + 8 * n
    return header, hbits


def fd_stream(
    arbitration_id: int, data: bytes, is_extended: bool, brs: bool, esi: bool
) -> tuple[int, int]:
    """Unstuffed FD bit stream SOF..data (before the stuff count) as (int, number of bits)."""
    n = fd_padded_len(len(data))
    payload = bytes(data).ljust(n, b"\x00")
    code = fd_len2dlc(n)
    tail = (0b10 << 2 | int(brs) << 1 | int(esi)) << 4 | code  # FDF=1, res=0, BRS, ESI, DLC
    if is_extended:
        # SOF, base 11, SRR=1, IDE=1, ext 18, RRS=0, then tail (8 bits)
        header = ((arbitration_id >> 18) & 0x7FF) << 2 | 0b11
        header = (header << 18 | (arbitration_id & 0x3FFFF)) << 1
        header = header << 8 | tail
        hbits = 41
    else:
        # SOF, ID 11, RRS=0, IDE=0, then tail
        header = ((arbitration_id & 0x7FF) << 2) << 8 | tail
        hbits = 22
    return header << (8 * n) | int.from_bytes(payload, "big"), hbits + 8 * n


def _fd_crc_field(n: int) -> int:
    """FD stuff count + CRC + fixed stuff bits + CRC delimiter (28 or 33 bits)."""
    return 28 if n <= 16 else 33


def frame_bits(
    arbitration_id: int,
    data: bytes = b"",
    *,
    is_extended: bool = False,
    is_remote: bool = False,
    dlc: int | None = None,
    is_fd: bool = False,
    bitrate_switch: bool = False,
    error_state_indicator: bool = False,
    stuffing: Stuffing | str = Stuffing.EXACT,
) -> int:
    """Bits on the wire of one frame, SOF to the end of the intermission.

    ``dlc`` matters for remote frames (the requested length in their DLC field) and for raw
    DLCs 9..15 of 8-byte classical frames (Linux ``len8_dlc``), which go into the DLC field; for
    other data frames the DLC is ``len(data)``.  Raises ValueError for data longer than allowed.
    """
    mode = Stuffing(stuffing)
    data = bytes(data)
    if is_fd:
        if is_remote:
            raise ValueError("CAN FD has no remote frames")
        n = fd_padded_len(len(data))
        hbits = (41 if is_extended else 22) + 8 * n
        fixed = _fd_crc_field(n) + _FD_FOOTER_IFS
        if mode is Stuffing.NONE:
            return hbits + fixed
        if mode is Stuffing.WORST:
            return hbits + (hbits - 1) // 4 + fixed
        stream, nbits = fd_stream(
            arbitration_id, data, is_extended, bitrate_switch, error_state_indicator
        )
        return nbits + _fd_dynamic_stuff(stream, nbits) + fixed
    if len(data) > 8:
        raise ValueError(f"classical CAN frame with {len(data)} data bytes (at most 8)")
    if dlc is None:
        dlc = len(data)
    n = 0 if is_remote else len(data)
    if mode is Stuffing.NONE:
        return (67 if is_extended else 47) + 8 * n
    if mode is Stuffing.WORST:
        return (80 if is_extended else 55) + 10 * n
    stream, nbits = classical_stream(arbitration_id, data, is_extended, is_remote, dlc)
    stream = stream << 15 | crc15(stream, nbits)
    nbits += 15
    return nbits + stuff_count(stream, nbits) + _FOOTER_IFS


def fd_phase_bits(arbitration_id: int, data: bytes, *, is_extended: bool = False,
                  error_state_indicator: bool = False,
                  stuffing: Stuffing | str = Stuffing.EXACT) -> tuple[int, int]:
    """(nominal-phase bits, data-phase bits) of a CAN FD frame sent with BRS; they add up to
    :func:`frame_bits`.  The nominal phase ends with BRS (17 bits from SOF with an 11-bit ID, 36
    with a 29-bit ID; a stuff bit right after BRS is in the data phase) and resumes at the CRC
    delimiter; worst-case stuffing puts a stuff bit every four bits of the arbitration."""
    mode = Stuffing(stuffing)
    total = frame_bits(arbitration_id, data, is_extended=is_extended, is_fd=True,
                       bitrate_switch=True, error_state_indicator=error_state_indicator,
                       stuffing=mode)
    arb_bits = 36 if is_extended else 17  # SOF .. BRS
    if mode is Stuffing.NONE:
        stuff = 0
    elif mode is Stuffing.WORST:
        stuff = arb_bits // 4
    else:  # the stuff bits among the first arb_bits - 1 bits (header only: no data needed)
        # a stuff bit after BRS itself already goes at the data rate (the switch is at BRS)
        stream, nbits = fd_stream(arbitration_id, b"", is_extended, True, error_state_indicator)
        stuff = _fd_dynamic_stuff(stream, nbits, split=arb_bits - 1)
    nominal = arb_bits + stuff + 1 + _FD_FOOTER_IFS  # + CRC delimiter, ACK, EOF, IFS
    return nominal, total - nominal


def message_bits(msg: can.Message, stuffing: Stuffing | str = Stuffing.EXACT) -> int:
    """Bits on the wire of a python-can message (error frames: ValueError, no defined length)."""
    if msg.is_error_frame:
        raise ValueError("an error frame has no defined length on the wire")
    return frame_bits(
        msg.arbitration_id,
        bytes(msg.data or b""),
        is_extended=msg.is_extended_id,
        is_remote=msg.is_remote_frame,
        dlc=msg.dlc,
        is_fd=msg.is_fd,
        bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator,
        stuffing=stuffing,
    )


class BitCounter:
    """Fast, cached bit counter for the accounting hot path (``exact`` is cached by content).

    Call with the frame's fields; the cache key is (id, flags, dlc, data), bounded in size.
    """

    __slots__ = ("_cache", "_max", "hits", "misses", "mode")

    def __init__(self, stuffing: Stuffing | str = Stuffing.EXACT, cache_size: int = 1 << 17):
        self.mode = Stuffing(stuffing)
        self._cache: dict[tuple[int, int, bytes], int] = {}
        self._max = cache_size
        self.hits = 0
        self.misses = 0

    def classical(
        self, arbitration_id: int, is_extended: bool, is_remote: bool, dlc: int, data: bytes
    ) -> int:
        """Bits of a classical frame (the hot path: no keyword arguments, no validation)."""
        mode = self.mode
        if mode is not Stuffing.EXACT:
            n = 0 if is_remote else len(data)
            if mode is Stuffing.NONE:
                return (67 if is_extended else 47) + 8 * n
            return (80 if is_extended else 55) + 10 * n
        key = (arbitration_id | is_extended << 29 | is_remote << 30, dlc, data)
        bits = self._cache.get(key)
        if bits is not None:
            self.hits += 1
            return bits
        self.misses += 1
        stream, nbits = classical_stream(arbitration_id, data, is_extended, is_remote, dlc)
        stream = stream << 15 | crc15(stream, nbits)
        nbits += 15
        bits = nbits + stuff_count(stream, nbits) + _FOOTER_IFS
        if len(self._cache) >= self._max:
            self._cache.clear()
        self._cache[key] = bits
        return bits

    def __call__(self, msg: can.Message) -> int:
        """Bits of a python-can message (not an error frame)."""
        if not msg.is_fd:
            return self.classical(
                msg.arbitration_id,
                msg.is_extended_id,
                msg.is_remote_frame,
                msg.dlc,
                bytes(msg.data or b""),
            )
        return message_bits(msg, self.mode)
