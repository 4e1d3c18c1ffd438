"""Wire format: dphil.protocol.messages dataclasses <-> CAN frames, as defined in ``dbc/dphil.dbc``.

Why: the nodes talk in engineering units; this module is the one place that maps them to frames.
Encoding uses cantools' strict mode and adds the E2E alive counter and CRC
(:mod:`dphil.canbus.e2e`).
Decoding never raises: every frame gives a :class:`DecodeResult` whose status says whether its
value may be applied, and every status is counted in :attr:`Codec.stats`.

Angles wrap instead of being rejected: bearings are sent in (-180, 180] deg, the heading in
[0, 360) deg; the wrap is done on the quantised raw value, so a decoded angle is what was encoded
up to half a resolution step (modulo 360).
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any, Protocol

import can
import cantools
from cantools.database.errors import EncodeError as _CantoolsEncodeError

from dphil.canbus import e2e
from dphil.errors import DbcError, EncodeError
from dphil.protocol.messages import (
    CHANNELS,
    Command,
    Heartbeat,
    Message,
    NmtCommand,
    NmtState,
    NodeId,
    PositionMeasurement,
    SimAck,
    SimSync,
    ThrusterFeedback,
)
from dphil.resources import dbc_path

_NMT_VALUES = frozenset(int(s) for s in NmtState)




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
        self.counts: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
        self.lost: dict[str, int] = defaultdict(int)

    def add(self, name: str, status: DecodeStatus, lost: int = 0) -> None:
        """Count one decoded frame."""
        self.counts[name][status.value] += 1
        if lost:
            self.lost[name] += lost

    def total(self, status: DecodeStatus | None = None) -> int:
        """Frames counted with ``status`` (all frames if None)."""
        if status is None:
            return sum(sum(c.values()) for c in self.counts.values())
        return sum(c.get(status.value, 0) for c in self.counts.values())

    def rejected(self) -> int:
        """Frames whose value was not applied."""
        return self.total() - self.total(DecodeStatus.OK) - self.total(DecodeStatus.OK_SOME_LOST)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: {"messages": {name: {status: n}}, "lost": {name: n}, "totals": {...}}."""
        totals: dict[str, int] = defaultdict(int)
        for per in self.counts.values():
            for status, n in per.items():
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


@dataclass(frozen=True, slots=True)
class _Field:
    """One value signal: dataclass attribute, DBC signal and how it is checked and quantised."""

    attr: str
    signal: str
    conversion: Any
    minimum: float
    maximum: float
    tolerance: float  # cantools' strict-mode slack: |scale| * 1e-6
    half_step: float
    wrap: int  # 0: none; 1: (-180, 180] deg; 2: [0, 360) deg
    modulus: int  # raw steps per 360 deg for wrapped signals
    is_int: bool
    nmt: bool  # heartbeat state: must be a CANopen NMT state


class _Spec:
    """Everything the codec precomputes for one DBC message."""

    __slots__ = (
        "channel",
        "cls",
        "cmsg",
        "data_id",
        "fields",
        "fixed",
        "frame_id",
        "length",
        "name",
        "sim_only",
    )

    def __init__(self, cmsg: Any, cls: type, fixed: dict[str, Any], attrs: dict[str, str]):
        self.cmsg = cmsg
        self.name: str = cmsg.name
        self.frame_id: int = cmsg.frame_id
        self.length: int = cmsg.length
        self.cls = cls
        self.fixed = fixed
        dbc = cmsg.dbc.attributes if cmsg.dbc else {}
        self.channel: str = _attr(dbc, "Channel", cmsg.name)
        self.sim_only = bool(_attr(dbc, "SimOnly", 0))
        names = {s.name for s in cmsg.signals}
        self.data_id: int | None = None
        if {"CRC", "AliveCounter"} <= names:
            self.data_id = int(_attr(dbc, "E2E_DataID", cmsg.frame_id))
        fields = []
        for attr, sig_name in attrs.items():
            sig = cmsg.get_signal_by_name(sig_name)
            scale = float(sig.conversion.scale)
            wrap = 1 if sig_name == "Bearing" else 2 if sig_name == "Psi" else 0
            fields.append(
                _Field(
                    attr=attr,
                    signal=sig_name,
                    conversion=sig.conversion,
                    minimum=float(sig.minimum),
                    maximum=float(sig.maximum),
                    tolerance=abs(scale) * 1e-6,
                    half_step=abs(scale) / 2,
                    wrap=wrap,
                    modulus=round(360.0 / scale) if wrap else 0,
                    is_int=sig_name in ("Step", "Status", "State", "Command", "Node"),
                    nmt=sig_name == "State",
                )
            )
        self.fields: tuple[_Field, ...] = tuple(fields)


def _attr(attributes: Any, name: str, default: Any) -> Any:
    item = attributes.get(name) if attributes else None
    return default if item is None or item.value in ("", None) else item.value


def _node_from_name(name: str) -> NodeId:
    try:
        return NodeId[name.upper()]
    except KeyError:
        raise DbcError(f"DBC channel names unknown node {name!r}") from None


def _bind(cmsg: Any) -> tuple[type, dict[str, Any], dict[str, str]] | None:
    """Which dataclass a DBC message carries, from its Channel attribute (None: not ours)."""
    dbc = cmsg.dbc.attributes if cmsg.dbc else {}
    channel = str(_attr(dbc, "Channel", ""))
    if channel in CHANNELS:
        signal = "Bearing" if channel == "beta6" else "PitchRatio"
        return Command, {"channel": channel}, {"value": signal}
    if channel.startswith("fb") and channel[2:].isdigit():
        return (
            ThrusterFeedback,
            {"thruster": int(channel[2:])},
            {
                "pitch_ratio": "PitchRatio",
                "thrust_n": "Thrust",
                "bearing_deg": "Bearing",
                "status": "Status",
            },
        )
    if channel == "pos":
        return PositionMeasurement, {}, {"x_m": "X", "y_m": "Y", "psi_deg": "Psi"}
    if channel == "sync":
        return SimSync, {}, {"step": "Step"}
    if channel.startswith("ack_"):
        return SimAck, {"node": int(_node_from_name(channel[4:]))}, {"step": "Step"}
    if channel.startswith("hb_"):
        return Heartbeat, {"node": int(_node_from_name(channel[3:]))}, {"state": "State"}
    if channel == "nmt":
        return NmtCommand, {}, {"command": "Command", "node": "Node"}
    return None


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


class Codec:
    """Encoder (with sender-side alive counters) and never-raising decoder for the dphil DBC.

    One instance keeps the sender counters of the messages it encodes and, as a receiver, one
    counter checker per arbitration ID.
    """

    def __init__(self, db: Any, max_delta: int = e2e.DEFAULT_MAX_DELTA) -> None:
        self.db = db
        self.max_delta = max_delta
        self.stats = CodecStats()
        self._by_id: dict[int, _Spec] = {}
        self._by_key: dict[tuple[type, Any], _Spec] = {}
        self._channels: dict[int, str] = {}
        for cmsg in db.messages:
            if cmsg.is_extended_frame:
                continue
            bound = _bind(cmsg)
            if bound is None:
                continue
            spec = _Spec(cmsg, *bound)
            self._by_id[spec.frame_id] = spec
            self._by_key[(spec.cls, _key_of_fixed(spec.cls, spec.fixed))] = spec
            self._channels[spec.frame_id] = spec.channel
        self._tx_counters: dict[int, e2e.AliveCounter] = {}
        self._rx = ReceiverCounters(max_delta)

    @classmethod
    def from_dbc(cls, path: str | Path | None = None, **kwargs: Any) -> Codec:
        """Load a DBC (None: the packaged ``dphil.dbc``); bad files raise with the path named."""
        path = Path(path) if path is not None else dbc_path()
        try:
            db = cantools.database.load_file(str(path), strict=True)
        except FileNotFoundError:
            raise
        except Exception as exc:
            raise DbcError(f"{path}: not a valid DBC: {exc}") from exc
        return cls(db, **kwargs)

    # --- lookup ---------------------------------------------------------------------------

    def channel_of(self, arbitration_id: int) -> str | None:
        """Logical channel name of a CAN ID ("p1", "beta6", "fb1", "pos", ...), None if unknown."""
        return self._channels.get(arbitration_id)

    def name_of(self, arbitration_id: int) -> str | None:
        """DBC message name of a CAN ID, None if unknown."""
        spec = self._by_id.get(arbitration_id)
        return spec.name if spec else None

    def is_sim_only(self, arbitration_id: int) -> bool:
        """True for simulation-only traffic (lockstep sync and acks)."""
        spec = self._by_id.get(arbitration_id)
        return bool(spec and spec.sim_only)

    def is_extended(self, arbitration_id: int) -> bool:
        """False: dphil.dbc has 11-bit IDs only (a MappedCodec may have 29-bit ones)."""
        return False

    def ids_of(self, cls: type, key: Any = None) -> list[int]:
        """CAN IDs carrying messages of class ``cls`` (and, if given, of that channel,
        thruster or node): what a receiver accepts."""
        return sorted(
            spec.frame_id
            for (c, k), spec in self._by_key.items()
            if c is cls and (key is None or k == key)
        )

    def arbitration_id_of(self, msg: Message) -> int:
        """The CAN ID that carries ``msg``."""
        return self._spec_for(msg).frame_id

    def _spec_for(self, msg: Message) -> _Spec:
        cls = type(msg)
        spec = self._by_key.get((cls, _key_of_msg(msg)))
        if spec is None:
            raise EncodeError(f"no CAN message in the DBC for {msg!r}")
        return spec

    # --- quantisation (shared by encode and quantize) -------------------------------------

    @staticmethod
    def _raw(spec: _Spec, f: _Field, value: Any) -> int:
        """Raw integer of ``value`` for field ``f``, with the same rounding as cantools."""
        if f.is_int:
            if isinstance(value, bool) or not isinstance(value, int):
                if not (isinstance(value, float) and value.is_integer()):
                    raise EncodeError(
                        f"{spec.name}.{f.signal}: {f.attr}={value!r} is not an integer"
                    )
                value = int(value)
            if f.nmt and value not in _NMT_VALUES:
                raise EncodeError(f"{spec.name}.{f.signal}: {value!r} is not a CANopen NMT state")
            if not f.minimum <= value <= f.maximum:
                raise EncodeError(
                    f"{spec.name}.{f.signal}: {f.attr}={value!r} outside "
                    f"[{f.minimum:g}, {f.maximum:g}]"
                )
            return value
        try:
            x = float(value)
        except (TypeError, ValueError):
            raise EncodeError(
                f"{spec.name}.{f.signal}: {f.attr}={value!r} is not a number"
            ) from None
        if not math.isfinite(x):
            raise EncodeError(f"{spec.name}.{f.signal}: {f.attr}={value!r} is not finite")
        if f.wrap:
            raw = f.conversion.numeric_scaled_to_raw(x) % f.modulus
            if f.wrap == 1 and raw > f.modulus // 2:
                raw -= f.modulus
            return raw
        if not f.minimum - f.tolerance <= x <= f.maximum + f.tolerance:
            raise EncodeError(
                f"{spec.name}.{f.signal}: {f.attr}={value!r} outside [{f.minimum:g}, {f.maximum:g}]"
            )
        return f.conversion.numeric_scaled_to_raw(x)

    def quantize(self, msg: Message) -> Message:
        """``msg`` as a receiver sees it after encode and decode, without touching counters.

        Equal to ``decode(encode(msg)).message``; raises EncodeError where encode would.
        """
        spec = self._spec_for(msg)
        kwargs = dict(spec.fixed)
        for f in spec.fields:
            raw = self._raw(spec, f, getattr(msg, f.attr))
            kwargs[f.attr] = raw if f.is_int else float(f.conversion.raw_to_scaled(raw))
        return spec.cls(**kwargs)

    # --- encode ---------------------------------------------------------------------------

    def encode(self, msg: Message, timestamp: float = 0.0) -> can.Message:
        """The CAN frame for ``msg``, with the next alive counter and the CRC filled in.

        Raises EncodeError (a ValueError) naming the message, signal and allowed range.
        """
        spec = self._spec_for(msg)
        values: dict[str, Any] = {}
        for f in spec.fields:
            raw = self._raw(spec, f, getattr(msg, f.attr))
            if f.is_int:
                values[f.signal] = raw
            elif f.wrap:
                values[f.signal] = f.conversion.raw_to_scaled(raw)
            else:
                values[f.signal] = getattr(msg, f.attr)
        data_id = spec.data_id
        if data_id is not None:
            counter = self._tx_counters.get(spec.frame_id)
            if counter is None:
                counter = self._tx_counters[spec.frame_id] = e2e.AliveCounter()
            values["CRC"] = 0
            values["AliveCounter"] = 0
        try:
            data = bytearray(spec.cmsg.encode(values, strict=True))
        except (_CantoolsEncodeError, OverflowError, ValueError, TypeError) as exc:
            raise EncodeError(f"{spec.name}: {exc}") from exc
        if data_id is not None and counter is not None:
            e2e.protect(data_id, data, counter.next())
        return can.Message(
            timestamp=timestamp,
            arbitration_id=spec.frame_id,
            is_extended_id=False,
            dlc=spec.length,
            data=data,
        )

    # --- decode ---------------------------------------------------------------------------

    def decode(self, frame: can.Message) -> DecodeResult:
        """Classify and decode one frame; never raises, whatever the frame holds."""
        try:
            result = self._decode(frame)
        except Exception as exc:  # a receiver must survive any frame
            arb = _safe_id(frame)
            spec = self._by_id.get(arb)
            result = DecodeResult(
                DecodeStatus.DECODE_ERROR,
                arb,
                spec.name if spec else None,
                detail=f"{type(exc).__name__}: {exc}",
            )
        self.stats.add(result.name or f"0x{result.arbitration_id:X}", result.status, result.lost)
        return result

    def _decode(self, frame: can.Message) -> DecodeResult:
        arb = int(frame.arbitration_id)
        if frame.is_error_frame:
            return DecodeResult(DecodeStatus.DECODE_ERROR, arb, detail="error frame")
        spec = None if frame.is_extended_id else self._by_id.get(arb)
        if spec is None:
            detail = "29-bit ID" if frame.is_extended_id else ""
            return DecodeResult(DecodeStatus.UNKNOWN_ID, arb, detail=detail)
        name = spec.name
        wrong = frame_type_error(frame, bool(spec.cmsg.is_fd))
        if wrong is not None:
            return DecodeResult(DecodeStatus.WRONG_FRAME_TYPE, arb, name, detail=wrong)
        data = bytes(frame.data or b"")
        if len(data) != spec.length:
            return DecodeResult(
                DecodeStatus.BAD_LENGTH,
                arb,
                name,
                detail=f"{len(data)} bytes, expected {spec.length}",
            )
        lost = 0
        status = DecodeStatus.OK
        data_id = spec.data_id
        if data_id is not None:
            if data[e2e.CRC_BYTE] != e2e.e2e_crc(data_id, data):
                return DecodeResult(DecodeStatus.CRC_ERROR, arb, name)
            counter = data[e2e.COUNTER_BYTE] & 0x0F
            status, lost = self._rx.classify(arb, counter)
            if status is DecodeStatus.REPEATED:
                return DecodeResult(status, arb, name)
            if status is DecodeStatus.WRONG_SEQUENCE:
                return DecodeResult(status, arb, name, detail=f"counter {counter}")
        decoded = spec.cmsg.decode(data, decode_choices=False)
        kwargs = dict(spec.fixed)
        for f in spec.fields:
            v = decoded[f.signal]
            if f.nmt and v not in _NMT_VALUES:
                return DecodeResult(
                    DecodeStatus.OUT_OF_RANGE, arb, name, lost=lost, detail=f"NMT state {v}"
                )
            if not f.minimum - f.half_step <= v <= f.maximum + f.half_step:
                return DecodeResult(
                    DecodeStatus.OUT_OF_RANGE, arb, name, lost=lost, detail=f"{f.signal}={v}"
                )
            kwargs[f.attr] = int(v) if f.is_int else float(v)
        return DecodeResult(status, arb, name, spec.cls(**kwargs), lost)

    def reset_receiver(self) -> None:
        """Forget all receiver counters (the next frame of each ID is accepted as initial)."""
        self._rx.clear()


def _key_of_fixed(cls: type, fixed: dict[str, Any]) -> Any:
    if cls is Command:
        return fixed["channel"]
    if cls is ThrusterFeedback:
        return fixed["thruster"]
    if cls in (SimAck, Heartbeat):
        return fixed["node"]
    return None


def _key_of_msg(msg: Any) -> Any:
    cls = type(msg)
    if cls is Command:
        return msg.channel
    if cls is ThrusterFeedback:
        return msg.thruster
    if cls is SimAck or cls is Heartbeat:
        return msg.node
    return None


def _safe_id(frame: Any) -> int:
    try:
        return int(frame.arbitration_id)
    except Exception:
        return -1


def _is_a_frame_codec(codec: Codec) -> FrameCodec:  # mypy: Codec is a FrameCodec
    return codec
