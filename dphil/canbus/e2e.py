"""End-to-end protection: CRC-8 and 4-bit alive counter, in the style of AUTOSAR E2E profile 1.

Why: CAN's own CRC-15 only protects a frame between two controllers.  The E2E check protects the
data from the sending software to the receiving software: a frame of another message or protocol
version (data ID), a corrupted or stale buffer (CRC), and a frozen, repeated or lost sender
(alive counter) are all detected before a value reaches a thruster.

Layout used by dphil (one convention for every protected message, see docs/can-protocol.md):

* byte 0: CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, final XOR 0xFF, as AUTOSAR
  ``Crc_CalculateCRC8``) over the 16-bit data ID (low byte, then high byte: profile 1's
  "BOTH" mode) followed by payload bytes 1..n-1;
* low nibble of byte 1: alive counter 0..14 (profile 1: 15 is not a valid counter value);
* the receiver classifies each frame as in AUTOSAR profile 1 / Vector's P11: counter delta 0 =
  REPEATED, 1 = OK, 2..max_delta = OK_SOME_LOST (delta - 1 frames lost), larger =
  WRONG_SEQUENCE; a bad CRC or invalid counter = ERROR.  The first frame is INITIAL.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

#: Alive counter modulus (profile 1: values 0..14).
COUNTER_MODULUS = 15
#: Default largest accepted counter jump (delta 2..3 = one or two frames lost).
DEFAULT_MAX_DELTA = 3
#: Byte carrying the CRC and byte whose low nibble carries the counter.
CRC_BYTE = 0
COUNTER_BYTE = 1


def _make_table(poly: int) -> tuple[int, ...]:
    """Byte-wise lookup table of an MSB-first CRC-8 with polynomial ``poly``."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE_J1850 = _make_table(0x1D)


def crc8_sae_j1850(data: bytes | bytearray, crc: int = 0xFF, final_xor: bool = True) -> int:
    """CRC-8/SAE-J1850 of ``data`` (check value of b"123456789" is 0x4B).

    ``crc`` is the start value (0xFF for a new computation); pass ``final_xor=False`` to chain.
    """
    table = _TABLE_J1850
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ 0xFF if final_xor else crc


def e2e_crc(data_id: int, frame: bytes | bytearray) -> int:
    """The E2E CRC of ``frame`` (all bytes but the CRC byte 0) under 16-bit ``data_id``."""
    table = _TABLE_J1850
    crc = table[0xFF ^ (data_id & 0xFF)]
    crc = table[crc ^ ((data_id >> 8) & 0xFF)]
    for byte in frame[1:]:
        crc = table[crc ^ byte]
    return crc ^ 0xFF


def protect(data_id: int, frame: bytearray, counter: int) -> bytearray:
    """Write ``counter`` and the CRC into ``frame`` in place (sender side) and return it."""
    if not 0 <= counter < COUNTER_MODULUS:
        raise ValueError(f"alive counter {counter} outside 0..{COUNTER_MODULUS - 1}")
    frame[COUNTER_BYTE] = (frame[COUNTER_BYTE] & 0xF0) | counter
    frame[CRC_BYTE] = e2e_crc(data_id, frame)
    return frame


def crc_ok(data_id: int, frame: bytes | bytearray) -> bool:
    """True if the CRC byte of ``frame`` matches its content under ``data_id``."""
    return len(frame) >= 2 and frame[CRC_BYTE] == e2e_crc(data_id, frame)


def counter_of(frame: bytes | bytearray) -> int:
    """The alive counter carried by ``frame``."""
    return frame[COUNTER_BYTE] & 0x0F


class E2EStatus(Enum):
    """Receiver-side classification of one frame (AUTOSAR profile 1 / Vector P11 names)."""

    INITIAL = "INITIAL"  # first valid frame: no reference counter yet; accepted
    OK = "OK"
    OK_SOME_LOST = "OK_SOME_LOST"
    REPEATED = "REPEATED"
    WRONG_SEQUENCE = "WRONG_SEQUENCE"
    ERROR = "ERROR"  # CRC mismatch or invalid counter value

    @property
    def accepted(self) -> bool:
        """True if the frame's value may be applied."""
        return self in (E2EStatus.INITIAL, E2EStatus.OK, E2EStatus.OK_SOME_LOST)


class AliveCounter:
    """Sender side: the counter value to put in the next frame (0, 1, .., 14, 0, ..)."""

    __slots__ = ("_next",)

    def __init__(self, start: int = 0) -> None:
        self._next = start % COUNTER_MODULUS

    def next(self) -> int:
        """Return the counter for the frame about to be sent and advance."""
        value = self._next
        self._next = (value + 1) % COUNTER_MODULUS
        return value


@dataclass(frozen=True, slots=True)
class CheckResult:
    """Result of :meth:`CounterChecker.check`: status and frames lost (for OK_SOME_LOST)."""

    status: E2EStatus
    lost: int = 0


class CounterChecker:
    """Receiver side for one data stream: classifies each frame's alive counter.

    After WRONG_SEQUENCE the checker resynchronises on the received counter, so a restarted
    sender costs one rejected frame.  REPEATED and ERROR frames leave the state unchanged.
    """

    __slots__ = ("_last", "max_delta")

    def __init__(self, max_delta: int = DEFAULT_MAX_DELTA) -> None:
        if not 1 <= max_delta < COUNTER_MODULUS:
            raise ValueError(f"max_delta must be in 1..{COUNTER_MODULUS - 1}, got {max_delta}")
        self.max_delta = max_delta
        self._last: int | None = None

    def check(self, counter: int) -> CheckResult:
        """Classify a frame with a valid CRC carrying ``counter`` and update the state."""
        if not 0 <= counter < COUNTER_MODULUS:
            return CheckResult(E2EStatus.ERROR)
        last = self._last
        if last is None:
            self._last = counter
            return CheckResult(E2EStatus.INITIAL)
        delta = (counter - last) % COUNTER_MODULUS
        if delta == 0:
            return CheckResult(E2EStatus.REPEATED)
        self._last = counter
        if delta == 1:
            return CheckResult(E2EStatus.OK)
        if delta <= self.max_delta:
            return CheckResult(E2EStatus.OK_SOME_LOST, delta - 1)
        return CheckResult(E2EStatus.WRONG_SEQUENCE)

    def check_frame(self, data_id: int, frame: bytes | bytearray) -> CheckResult:
        """CRC then counter check of a whole protected frame."""
        if not crc_ok(data_id, frame):
            return CheckResult(E2EStatus.ERROR)
        return self.check(counter_of(frame))

    def reset(self) -> None:
        """Forget the reference counter (the next frame is INITIAL)."""
        self._last = None
