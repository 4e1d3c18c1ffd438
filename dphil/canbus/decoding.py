"""What a receiver makes of a frame, whichever codec decoded it: the statuses (only OK and
OK_SOME_LOST are applied), the result, the counts per message and status, the receiver-side
alive-counter check, and the :class:`FrameCodec` protocol every codec implements."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any, NamedTuple, Protocol

import can

from dphil.canbus import e2e
from dphil.protocol.messages import Message


class DecodeStatus(Enum):
    """Outcome of decoding one frame; only OK and OK_SOME_LOST are applied."""

    OK = "OK"
    OK_SOME_LOST = "OK_SOME_LOST"
    REPEATED = "REPEATED"
    WRONG_SEQUENCE = "WRONG_SEQUENCE"
    CRC_ERROR = "CRC_ERROR"
    UNKNOWN_ID = "UNKNOWN_ID"
    BAD_LENGTH = "BAD_LENGTH"
    OUT_OF_RANGE = "OUT_OF_RANGE"
    WRONG_FRAME_TYPE = "WRONG_FRAME_TYPE"  # remote frame, or CAN FD on a classical message
    DECODE_ERROR = "DECODE_ERROR"


def frame_type_error(frame: can.Message, fd_message: bool) -> str | None:
    """Why ``frame`` cannot carry a message of its ID (None if it can): a remote frame has no
    data; a CAN FD frame on a classical message (or the reverse) is not what its DBC defines."""
    if frame.is_remote_frame:
        return "remote frame"
    if bool(frame.is_fd) != fd_message:
        return "CAN FD frame on a classical CAN message" if frame.is_fd else \
            "classical frame on a CAN FD message"
    return None


_APPLIED = (DecodeStatus.OK, DecodeStatus.OK_SOME_LOST)


@dataclass(frozen=True, slots=True)
class DecodeResult:
    """What a receiver gets for one frame: the message (if it may be applied) and why not."""

    status: DecodeStatus
    arbitration_id: int
    name: str | None = None
    message: Message | None = None
    lost: int = 0
    detail: str = ""

    @property
    def ok(self) -> bool:
        """True if ``message`` is valid and may be applied."""
        return self.status in _APPLIED


class CodecStats:
    """Receiver-side counts per message name and status, plus frames lost by counter gaps."""

    def __init__(self) -> None:
        self.by_key: dict[tuple[str, str], int] = {}  # (name, status value) -> frames
        self.lost: dict[str, int] = defaultdict(int)

    def add(self, name: str, status: DecodeStatus, lost: int = 0) -> None:
        """Count one decoded frame."""
        key = (name, status.value)
        self.by_key[key] = self.by_key.get(key, 0) + 1
        if lost:
            self.lost[name] += lost

    @property
    def counts(self) -> dict[str, dict[str, int]]:
        """{name: {status value: frames}} of the frames counted so far."""
        out: dict[str, dict[str, int]] = {}
        for (name, status), n in self.by_key.items():
            out.setdefault(name, {})[status] = n
        return out

    def total(self, status: DecodeStatus | None = None) -> int:
        """Frames counted with ``status`` (all frames if None)."""
        value = None if status is None else status.value
        return sum(n for (_, st), n in self.by_key.items() if value is None or st == value)

    def rejected(self) -> int:
        """Frames whose value was not applied."""
        return self.total() - self.total(DecodeStatus.OK) - self.total(DecodeStatus.OK_SOME_LOST)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: {"messages": {name: {status: n}}, "lost": {name: n}, "totals": {...}}."""
        totals: dict[str, int] = defaultdict(int)
        for (_, status), n in self.by_key.items():
            totals[status] += n
        return {
            "messages": {k: dict(sorted(v.items())) for k, v in sorted(self.counts.items())},
            "lost": dict(sorted(self.lost.items())),
            "totals": dict(sorted(totals.items())),
        }


class ReceiverCounters:
    """Receiver-side alive-counter state, one checker per CAN ID, and the mapping of its E2E
    verdict to a :class:`DecodeStatus` (shared by every codec, so all classify alike)."""

    def __init__(self, max_delta: int) -> None:
        self.max_delta = max_delta
        self._checkers: dict[int, e2e.CounterChecker] = {}
        #: the compiled decoders' state: last accepted counter per CAN ID (same rules)
        self.last: dict[int, int] = {}

    def classify(self, arb: int, counter: int) -> tuple[DecodeStatus, int]:
        """(status, frames lost) of a frame with a valid CRC carrying ``counter``."""
        checker = self._checkers.get(arb)
        if checker is None:
            checker = self._checkers[arb] = e2e.CounterChecker(self.max_delta)
        check = checker.check(counter)
        st = check.status
        if st is e2e.E2EStatus.REPEATED:
            return DecodeStatus.REPEATED, 0
        if st is e2e.E2EStatus.WRONG_SEQUENCE or st is e2e.E2EStatus.ERROR:
            return DecodeStatus.WRONG_SEQUENCE, 0
        if st is e2e.E2EStatus.OK_SOME_LOST:
            return DecodeStatus.OK_SOME_LOST, check.lost
        return DecodeStatus.OK, 0

    def clear(self) -> None:
        """Forget every reference counter (the next frame of each ID is accepted as initial)."""
        self._checkers.clear()
        self.last.clear()


class FrameCodec(Protocol):
    """What a node's port needs of a codec: messages to frames with the sender's E2E counter,
    frames to messages through the receiver's checks (never raising), and the ID table.  The
    DBC codec (:class:`Codec`) and the vendor-mapping codec
    (:class:`dphil.canbus.mapping.MappedCodec`) implement it; mypy checks both."""

    stats: CodecStats

    def encode(self, msg: Message, timestamp: float = 0.0) -> can.Message: ...
    def decode(self, frame: can.Message) -> DecodeResult: ...
    def quantize(self, msg: Message) -> Message: ...
    def ids_of(self, cls: type, key: Any = None) -> list[int]: ...
    def arbitration_id_of(self, msg: Message) -> int: ...
    def channel_of(self, arbitration_id: int) -> str | None: ...
    def name_of(self, arbitration_id: int) -> str | None: ...
    def is_sim_only(self, arbitration_id: int) -> bool: ...
    def is_extended(self, arbitration_id: int) -> bool: ...
    def reset_receiver(self) -> None: ...
    def command_range(self, channel: str) -> tuple[float, float]: ...


@dataclass(frozen=True, slots=True)
class WireCheck:
    """What the receiver's checks need of one message: its name, length, frame type and, for
    E2E-protected messages, how to check its CRC and read its alive counter."""

    name: str
    length: int
    fd: bool
    crc_ok: Callable[[bytes], bool] | None = None
    counter: Callable[[bytes], int] | None = None


class Passed(NamedTuple):
    """A frame that passed every check: its payload, OK or OK_SOME_LOST, frames lost before."""

    data: bytes
    status: DecodeStatus
    lost: int


def check_frame(frame: can.Message, check: WireCheck, rx: ReceiverCounters,
                result: type[DecodeResult] = DecodeResult) -> DecodeResult | Passed:
    """The one decode ladder of every codec, after the ID is known: frame type, length, CRC,
    alive counter.  The first check that fails gives the (rejected) result, else :class:`Passed`;
    the codec then decodes the signals and checks their ranges."""
    arb = int(frame.arbitration_id)
    wrong = frame_type_error(frame, check.fd)
    if wrong is not None:
        return result(DecodeStatus.WRONG_FRAME_TYPE, arb, check.name, detail=wrong)
    data = bytes(frame.data or b"")
    if len(data) != check.length:
        return result(DecodeStatus.BAD_LENGTH, arb, check.name,
                      detail=f"{len(data)} bytes, expected {check.length}")
    if check.crc_ok is not None and not check.crc_ok(data):
        return result(DecodeStatus.CRC_ERROR, arb, check.name)
    status, lost = DecodeStatus.OK, 0
    if check.counter is not None:
        value = check.counter(data)
        status, lost = rx.classify(arb, value)
        if status is DecodeStatus.REPEATED:
            return result(status, arb, check.name)
        if status is DecodeStatus.WRONG_SEQUENCE:
            return result(status, arb, check.name, detail=f"counter {value}")
    return Passed(data, status, lost)


def decode_error(frame: Any, exc: Exception, name_of: Callable[[int], str | None],
                 result: type[DecodeResult] = DecodeResult) -> DecodeResult:
    """The DECODE_ERROR result of a decoder that raised ``exc`` on ``frame``."""
    try:
        arb = int(frame.arbitration_id)
    except Exception:
        arb = -1
    return result(DecodeStatus.DECODE_ERROR, arb, name_of(arb),
                  detail=f"{type(exc).__name__}: {exc}")


def never_raising(decode: Callable[[can.Message], DecodeResult], frame: can.Message,
                  name_of: Callable[[int], str | None], stats: CodecStats,
                  result: type[DecodeResult] = DecodeResult) -> DecodeResult:
    """``decode(frame)``, or a DECODE_ERROR result if it raised (a receiver must survive any
    frame); either way counted in ``stats``."""
    try:
        res = decode(frame)
    except Exception as exc:
        res = decode_error(frame, exc, name_of, result)
    stats.add(res.name or f"0x{res.arbitration_id:X}", res.status, res.lost)
    return res


# --- what the generated decoders (dphil.canbus.compiled) share -------------------------


def rejecter(stats: CodecStats, result: type[DecodeResult] = DecodeResult
             ) -> Callable[..., DecodeResult]:
    """The generated decoders' way out: a rejected (or range-failed) result, counted."""
    add = stats.add

    def reject(status: DecodeStatus, arb: int, name: str, detail: str = "",
               lost: int = 0) -> DecodeResult:
        res = result(status, arb, name, lost=lost, detail=detail)
        add(name, status, lost)
        return res

    return reject


def decode_dispatch(decoders: Mapping[int, Callable[[Any, int], DecodeResult]], stats: CodecStats,
                    name_of: Callable[[int], str | None], mapped: Mapping[int, bool] | None = None,
                    result: type[DecodeResult] = DecodeResult) -> Callable[[Any], DecodeResult]:
    """``decode(frame)``: error frames, 29-bit IDs (or, for a mapping, the other ID length) and
    unknown IDs, then the message's compiled decoder; never raises (as :func:`never_raising`)."""
    get = decoders.get
    add = stats.add

    def decode(frame: Any) -> DecodeResult:
        try:
            arb = frame.arbitration_id
            if type(arb) is not int:
                arb = int(arb)
            if frame.is_error_frame:
                res = result(DecodeStatus.DECODE_ERROR, arb, detail="error frame")
            elif mapped is None and frame.is_extended_id:
                res = result(DecodeStatus.UNKNOWN_ID, arb, detail="29-bit ID")
            else:
                dec = get(arb)
                if dec is not None and (mapped is None
                                        or mapped[arb] == bool(frame.is_extended_id)):
                    return dec(frame, arb)
                detail = "" if dec is None or mapped is None else (
                    f"{'29' if frame.is_extended_id else '11'}-bit ID; {name_of(arb)} has "
                    "the other")
                res = result(DecodeStatus.UNKNOWN_ID, arb, detail=detail)
        except Exception as exc:
            res = decode_error(frame, exc, name_of, result)
        add(res.name or f"0x{res.arbitration_id:X}", res.status, res.lost)
        return res

    return decode
