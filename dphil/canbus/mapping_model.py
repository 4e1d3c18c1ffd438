"""The mapping file's tables (checked by dphil.config.from_mapping) and their compiled form:
fields, bindings and message specs, with the conversion of dphil values to raw signal
values and back.  Built by :mod:`dphil.canbus.mapping_build`, used by
:class:`dphil.canbus.mapping.MappedCodec`."""


from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from dphil.canbus import e2e
from dphil.canbus.codec import DecodeResult, EncodeError
from dphil.canbus.decoding import WireCheck
from dphil.canbus.values import integral_value, real_value
from dphil.config import ConfigError
from dphil.protocol.messages import (
    THRUSTERS,
    Command,
    Heartbeat,
    Message,
    NmtState,
    PositionMeasurement,
    ThrusterFeedback,
    ThrusterStatus,
)

#: The nodes a ``[heartbeat.<node>]`` table may name.
HEARTBEAT_NODES: tuple[str, ...] = ("controller", "plant", *(f"ecu{n}" for n in THRUSTERS))

_NMT_VALUES = frozenset(int(s) for s in NmtState)
_READY = int(ThrusterStatus.READY)
_OPERATIONAL = int(NmtState.OPERATIONAL)


class NotCarried(EncodeError):
    """The mapping does not put this message on the bus (e.g. no heartbeat table for a node)."""


# --- the mapping file's tables (checked by dphil.config.from_mapping) ---------------------


@dataclass(frozen=True, kw_only=True)
class ScaledSignal:
    """A number carried by one signal: signal value = scale * dphil value + offset."""

    signal: str
    scale: float = 1.0
    offset: float = 0.0
    range: tuple[float, float] | None = None  # allowed dphil values (not for angles)

    def __post_init__(self) -> None:
        if self.scale == 0.0:
            raise ValueError("scale must not be 0")
        if self.range is not None and not self.range[0] < self.range[1]:
            raise ValueError(f"range must be [low, high] with low < high, got {list(self.range)}")


@dataclass(frozen=True, kw_only=True)
class EnumSignal:
    """A status or NMT state in an integer signal, optionally through a value map."""

    signal: str
    map: Any = None  # {signal value: dphil value}; checked by the builder


@dataclass(frozen=True, kw_only=True)
class _Located:
    """Where a table's values go: one DBC message, by name or frame ID, and its constants."""

    message: str | None = None
    frame_id: int | None = None
    fixed: Any = None  # {signal: constant value}; checked by the builder

    def __post_init__(self) -> None:
        if (self.message is None) == (self.frame_id is None):
            raise ValueError("give exactly one of message and frame_id")


@dataclass(frozen=True, kw_only=True)
class CommandTable(ScaledSignal, _Located):
    """``[commands.<channel>]``: the signal carrying one command channel."""

    def __post_init__(self) -> None:
        ScaledSignal.__post_init__(self)
        _Located.__post_init__(self)


@dataclass(frozen=True, kw_only=True)
class FeedbackTable(_Located):
    """``[feedback.<thruster>]``: the signals carrying one thruster's feedback."""

    pitch: ScaledSignal
    thrust: ScaledSignal
    bearing: ScaledSignal | None = None  # decoded as 0 deg if absent
    status: EnumSignal | None = None  # decoded as READY if absent


@dataclass(frozen=True, kw_only=True)
class PositionTable(_Located):
    """``[position]``: the signals carrying the position measurement."""

    x: ScaledSignal
    y: ScaledSignal
    psi: ScaledSignal


@dataclass(frozen=True, kw_only=True)
class HeartbeatTable(_Located):
    """``[heartbeat.<node>]``: the message whose arrival says the node is alive."""

    state: EnumSignal | None = None  # decoded as OPERATIONAL if absent


@dataclass(frozen=True, kw_only=True)
class E2ETable:
    """``[e2e.<message>]``: alive counter and CRC signals of one message."""

    counter: str | None = None
    crc: str | None = None
    crc_kind: Literal["profile1", "none"] = "profile1"
    data_id: int | None = None

    def __post_init__(self) -> None:
        if self.counter is None and self.crc is None:
            raise ValueError("give counter, crc or both")
        if self.crc is not None and self.crc_kind == "none":
            raise ValueError("crc given but crc_kind is 'none'")
        if self.crc is not None and self.data_id is None:
            raise ValueError("crc needs data_id (the 16-bit E2E data ID)")
        if self.data_id is not None and not 0 <= self.data_id <= 0xFFFF:
            raise ValueError(f"data_id must be 0..0xFFFF, got {self.data_id:#x}")


# --- compiled form ------------------------------------------------------------------------

_SCALAR, _PITCH, _BEARING, _HEADING, _STATUS, _STATE = range(6)


@dataclass(frozen=True, slots=True)
class _Field:
    """One dphil attribute in one signal, with everything encode and decode need."""

    attr: str
    signal: str
    key: str  # the mapping key, for messages: "feedback.1.pitch"
    kind: int
    scale: float
    offset: float
    lo: float  # allowed dphil values
    hi: float
    half_step: float  # half a raw step in dphil units
    conversion: Any
    raw_lo: int  # the DBC's [min, max] in raw values
    raw_hi: int
    modulus: int  # raw steps per turn (angles)
    to_raw: dict[int, int] | None  # status/state: dphil value -> signal value
    from_raw: dict[int, int] | None


@dataclass(frozen=True, slots=True)
class _Binding:
    """One dphil message kind (and channel, thruster or node) carried by a DBC message."""

    cls: type
    key: Any
    channel: str  # dphil's logical channel name: p1, fb1, pos, hb_ecu1
    table: str
    const: dict[str, Any]  # dataclass values not on the wire
    fields: tuple[_Field, ...]


class _Spec:
    """One mapped DBC message: its bindings, constants, E2E signals and sender-side state."""

    __slots__ = ("_check", "bindings", "cmsg", "counter", "crc_byte", "data_id", "extended",
                 "fixed", "frame_id", "length", "name", "state")

    def __init__(self, cmsg: Any) -> None:
        self.cmsg = cmsg
        self.name: str = cmsg.name
        self.frame_id: int = cmsg.frame_id
        self.extended: bool = bool(cmsg.is_extended_frame)
        self.length: int = cmsg.length
        self.bindings: list[_Binding] = []
        self.fixed: dict[str, int] = {}  # raw values of constant signals
        self.state: dict[str, int] = {}  # last sent raw value of every mapped signal
        self.counter: str | None = None
        self.crc_byte: int | None = None
        self.data_id = 0
        self._check: WireCheck | None = None

    def wire_check(self) -> WireCheck:
        """The receiver's checks of this message (built once its E2E signals are known)."""
        if self._check is None:
            crc_byte, counter, data_id = self.crc_byte, self.counter, self.data_id
            cmsg = self.cmsg
            self._check = WireCheck(
                self.name, self.length, bool(cmsg.is_fd),
                crc_ok=None if crc_byte is None else (
                    lambda d: d[crc_byte] == _crc(data_id, d, crc_byte)),
                counter=None if counter is None else (
                    lambda d: int(cmsg.decode(d, decode_choices=False, scaling=False)[counter])))
        return self._check


@dataclass(frozen=True, slots=True)
class MappedDecodeResult(DecodeResult):
    """A :class:`DecodeResult` that carries every message of a frame (shared messages)."""

    messages: tuple[Message, ...] = ()


def _crc(data_id: int, data: bytes | bytearray, byte: int) -> int:
    """Profile-1 CRC-8/SAE-J1850 over the data ID (low, high) and every byte but ``byte``."""
    head = bytes((data_id & 0xFF, (data_id >> 8) & 0xFF))
    return e2e.crc8_sae_j1850(head + bytes(data[:byte]) + bytes(data[byte + 1:]))


def _bits_range(sig: Any) -> tuple[int, int]:
    n = int(sig.length)
    return (-(1 << (n - 1)), (1 << (n - 1)) - 1) if sig.is_signed else (0, (1 << n) - 1)


def _names(items: Any, limit: int = 20) -> str:
    names = sorted(items)
    more = f", ... ({len(names) - limit} more)" if len(names) > limit else ""
    return ", ".join(names[:limit]) + more


def _int_key(text: str, where: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        try:
            return int(text)
        except ValueError:
            raise ConfigError(f"{where}: key {text!r} is not an integer") from None


def _zero(binding: _Binding) -> Message:
    """dphil's neutral message of a binding: the initial sender state of shared messages."""
    defaults: dict[type, dict[str, Any]] = {Command: {"value": 0.0},
                ThrusterFeedback: {"pitch_ratio": 0.0, "thrust_n": 0.0, "bearing_deg": 0.0,
                                   "status": _READY},
                PositionMeasurement: {"x_m": 0.0, "y_m": 0.0, "psi_deg": 0.0},
                Heartbeat: {"state": _OPERATIONAL}}
    return binding.cls(**{**defaults[binding.cls], **binding.const})


# --- values <-> raw -------------------------------------------------------------------------


def pack(spec: _Spec, binding: _Binding, msg: Any) -> dict[str, int]:
    """Raw signal values of ``msg``; raises EncodeError naming message, signal and range."""
    return {f.signal: to_raw(spec, f, getattr(msg, f.attr)) for f in binding.fields}

def to_raw(spec: _Spec, f: _Field, value: Any) -> int:
    what = f"{spec.name}.{f.signal} ({f.key})"
    if f.kind in (_STATUS, _STATE):
        n = integral_value(value)
        if n is None:
            raise EncodeError(f"{what}: {f.attr}={value!r} is not an integer")
        value = n
        if f.to_raw is not None:
            raw = f.to_raw.get(value)
            if raw is None:
                raise EncodeError(f"{what}: {f.attr}={value!r} has no entry in {f.key}.map")
            return raw
        if f.kind == _STATE and value not in _NMT_VALUES:
            raise EncodeError(f"{what}: {value!r} is not a CANopen NMT state")
        if not (0 <= value <= 15 and f.raw_lo <= value <= f.raw_hi):
            raise EncodeError(f"{what}: {f.attr}={value!r} outside "
                              f"[{max(0, f.raw_lo)}, {min(15, f.raw_hi)}]")
        return value
    x = real_value(value)
    if x is None:
        raise EncodeError(f"{what}: {f.attr}={value!r} is not a number")
    if not math.isfinite(x):
        raise EncodeError(f"{what}: {f.attr}={value!r} is not finite")
    slack = f.half_step * 2e-6  # as cantools' strict mode: float noise is not an error
    if not f.modulus and not f.lo - slack <= x <= f.hi + slack:
        raise EncodeError(f"{what}: {f.attr}={value!r} outside [{f.lo:g}, {f.hi:g}]")
    try:
        raw = f.conversion.numeric_scaled_to_raw(f.scale * x + f.offset)
    except (OverflowError, ValueError):  # finite, but scaled beyond any raw value
        if f.modulus:
            raise EncodeError(f"{what}: {f.attr}={value!r} is too large to wrap (scale "
                              f"{f.scale:g}, offset {f.offset:g})") from None
        raw = None
    if f.modulus and raw is not None:
        return f.raw_lo + (raw - f.raw_lo) % f.modulus
    if raw is None or not f.raw_lo <= raw <= f.raw_hi:
        a, b = sorted((f.conversion.raw_to_scaled(r) - f.offset) / f.scale
                      for r in (f.raw_lo, f.raw_hi))
        raise EncodeError(f"{what}: {f.attr}={value!r} outside the DBC range, "
                          f"[{a:g}, {b:g}] in dphil units")
    return raw

def from_raw(f: _Field, raw: int) -> tuple[Any, str]:
    """dphil value of a raw signal value, or (None, why it is out of range)."""
    if not f.raw_lo <= raw <= f.raw_hi:
        return None, f"{f.signal}={f.conversion.raw_to_scaled(raw)} outside its DBC range"
    if f.kind in (_STATUS, _STATE):
        if f.from_raw is not None:
            value = f.from_raw.get(raw)
            return (value, "") if value is not None else (
                None, f"{f.signal}={raw} not in {f.key}.map")
        if f.kind == _STATE and raw not in _NMT_VALUES:
            return None, f"NMT state {raw}"
        return (raw, "") if 0 <= raw <= 15 else (None, f"{f.signal}={raw} status bits")
    x = (float(f.conversion.raw_to_scaled(raw)) - f.offset) / f.scale
    if f.kind == _BEARING:
        x %= 360.0
        return (x - 360.0 if x > 180.0 else x), ""
    if f.kind == _HEADING:
        x %= 360.0
        return (0.0 if x >= 360.0 else x), ""
    if not f.lo - f.half_step <= x <= f.hi + f.half_step:
        return None, f"{f.signal}: {f.attr}={x:g} outside [{f.lo:g}, {f.hi:g}]"
    return x, ""

def unpack(binding: _Binding, raw: Mapping[str, int]) -> tuple[Message | None, str]:
    kwargs = dict(binding.const)
    for f in binding.fields:
        value, why = from_raw(f, raw[f.signal])
        if value is None:
            return None, why
        kwargs[f.attr] = value
    return binding.cls(**kwargs), ""

