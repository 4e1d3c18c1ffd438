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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cantools
from cantools.database.errors import EncodeError as _CantoolsEncodeError

from dphil.canbus import e2e
from dphil.canbus.decoding import (
    CodecStats,
    DecodeResult,
    DecodeStatus,
    FrameCodec,
    Passed,
    ReceiverCounters,
    WireCheck,
    check_frame,
    frame_type_error,
    never_raising,
)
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

__all__ = ["Codec", "CodecStats", "DecodeResult", "DecodeStatus", "EncodeError", "FrameCodec",
           "ReceiverCounters", "frame_type_error"]

_NMT_VALUES = frozenset(int(s) for s in NmtState)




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
        "check",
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
        self.check = _wire_check(self.name, self.length, bool(cmsg.is_fd), self.data_id)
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


def _wire_check(name: str, length: int, fd: bool, data_id: int | None) -> WireCheck:
    """dphil.dbc's E2E layout: CRC-8 in byte 0, alive counter in the low nibble of byte 1."""
    if data_id is None:
        return WireCheck(name, length, fd)
    return WireCheck(name, length, fd,
                     crc_ok=lambda d: d[e2e.CRC_BYTE] == e2e.e2e_crc(data_id, d),
                     counter=lambda d: d[e2e.COUNTER_BYTE] & 0x0F)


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
        return never_raising(self._decode, frame, self.name_of, self.stats)

    def _decode(self, frame: can.Message) -> DecodeResult:
        arb = int(frame.arbitration_id)
        if frame.is_error_frame:
            return DecodeResult(DecodeStatus.DECODE_ERROR, arb, detail="error frame")
        spec = None if frame.is_extended_id else self._by_id.get(arb)
        if spec is None:
            detail = "29-bit ID" if frame.is_extended_id else ""
            return DecodeResult(DecodeStatus.UNKNOWN_ID, arb, detail=detail)
        name = spec.name
        passed = check_frame(frame, spec.check, self._rx)
        if not isinstance(passed, Passed):
            return passed
        data, status, lost = passed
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
