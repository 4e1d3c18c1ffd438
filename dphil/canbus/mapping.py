"""A user's own DBC as dphil's wire format: a TOML mapping file says which message and signal
carries each channel, with scaling (docs/mapping.md).  :class:`MappedCodec` is a drop-in for
:class:`dphil.canbus.codec.Codec`, so any role can run against a real bus in the bus's own protocol.

Why a mapping and not a converted DBC: the vendor's DBC stays the single source of the wire
layout; the mapping only adds what a DBC cannot say (which signal means what in dphil's units)
and is checked against the DBC when loaded, with errors naming the mapping file, table and key.

Several channels may share one message (an azimuth command frame with pitch and angle): the
encoder keeps each message's last sent signal values, so sending one channel repeats the
others' last values; the decoder returns one message per channel the frame carries, in
:attr:`MappedDecodeResult.messages` (``message`` is the first of them).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import can
import cantools

from dphil.canbus import e2e
from dphil.canbus.codec import (
    CodecStats,
    DecodeResult,
    DecodeStatus,
    EncodeError,
    FrameCodec,
    ReceiverCounters,
    _safe_id,
    frame_type_error,
)
from dphil.canbus.codec import _key_of_msg as _key_of
from dphil.config import ConfigError, from_mapping
from dphil.protocol.messages import (
    CHANNELS,
    THRUSTERS,
    Command,
    Heartbeat,
    Message,
    NmtState,
    NodeId,
    PositionMeasurement,
    SimAck,
    SimSync,
    ThrusterFeedback,
    ThrusterStatus,
)

#: The nodes a ``[heartbeat.<node>]`` table may name.
HEARTBEAT_NODES: tuple[str, ...] = ("controller", "plant", *(f"ecu{n}" for n in THRUSTERS))
#: Pitch-ratio signals need at least this many raw steps across [-1, 1].
MIN_PITCH_STEPS = 20
#: Angle signals need at least this many raw steps per turn (1 deg resolution).
MIN_TURN_STEPS = 360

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

    __slots__ = ("bindings", "cmsg", "counter", "crc_byte", "data_id", "extended", "fixed",
                 "frame_id", "length", "name", "state")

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


class MappedCodec:
    """Codec (same interface and semantics as :class:`dphil.canbus.codec.Codec`) for a user's DBC
    through a mapping; one instance keeps its sender counters, sender state and receivers."""

    def __init__(self, db: Any, mapping: Mapping[str, Any], where: str = "mapping",
                 max_delta: int = e2e.DEFAULT_MAX_DELTA) -> None:
        self.db = db
        self.where = where
        self.max_delta = max_delta
        self.stats = CodecStats()
        self.description = ""
        self._specs: dict[int, _Spec] = {}  # by frame ID (unique across 11/29 bit, checked)
        self._by_key: dict[tuple[type, Any], tuple[_Spec, _Binding]] = {}
        self._tx_counters: dict[int, e2e.AliveCounter] = {}
        self._rx = ReceiverCounters(max_delta)
        self._build(mapping)

    @classmethod
    def from_files(cls, dbc_path: str | Path, mapping_path: str | Path,
                   **kwargs: Any) -> MappedCodec:
        """Load the user's DBC (cantools, strict) and the TOML mapping; errors name the file."""
        dbc_path, mapping_path = Path(dbc_path), Path(mapping_path)
        if not dbc_path.is_file():
            raise ConfigError(f"DBC file {dbc_path} does not exist")
        if not mapping_path.is_file():
            raise ConfigError(f"mapping file {mapping_path} does not exist")
        try:
            db = cantools.database.load_file(str(dbc_path), strict=True)
        except Exception as exc:
            raise ConfigError(f"{dbc_path}: not a valid DBC: {exc}") from exc
        try:
            data = tomllib.loads(mapping_path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{mapping_path}: {exc}") from None
        return cls(db, data, str(mapping_path), **kwargs)

    # --- building from the mapping ------------------------------------------------------

    def _build(self, mapping: Mapping[str, Any]) -> None:
        w = self.where
        known = {"description", "commands", "feedback", "position", "heartbeat", "e2e"}
        unknown = sorted(set(mapping) - known)
        if unknown:
            raise ConfigError(f"{w}: unknown key {unknown[0]!r} "
                              f"(known: {', '.join(sorted(known))})")
        desc = mapping.get("description", "")
        if not isinstance(desc, str):
            raise ConfigError(f"{w}: description: expected a string, got {desc!r}")
        self.description = desc
        for ch, table in self._tables(mapping, "commands", CHANNELS):
            t = from_mapping(CommandTable, table, f"{w}: commands.{ch}")
            kind = _BEARING if ch.startswith("beta") else _PITCH
            self._bind(t, Command, ch, ch, f"commands.{ch}", {"channel": ch},
                       [("value", t, kind, f"commands.{ch}")])
        for n, table in self._tables(mapping, "feedback", tuple(str(n) for n in THRUSTERS)):
            key = f"feedback.{n}"
            fb = from_mapping(FeedbackTable, table, f"{w}: {key}")
            parts: list[tuple[str, Any, int, str]] = [
                ("pitch_ratio", fb.pitch, _PITCH, f"{key}.pitch"),
                ("thrust_n", fb.thrust, _SCALAR, f"{key}.thrust")]
            const: dict[str, Any] = {"thruster": int(n)}
            if fb.bearing is not None:
                parts.append(("bearing_deg", fb.bearing, _BEARING, f"{key}.bearing"))
            else:
                const["bearing_deg"] = 0.0
            if fb.status is not None:
                parts.append(("status", fb.status, _STATUS, f"{key}.status"))
            else:
                const["status"] = _READY
            self._bind(fb, ThrusterFeedback, int(n), f"fb{n}", key, const, parts)
        if "position" in mapping:
            table = mapping["position"]
            if not isinstance(table, Mapping):
                raise ConfigError(f"{w}: position: expected a table, got {table!r}")
            pos = from_mapping(PositionTable, table, f"{w}: position")
            self._bind(pos, PositionMeasurement, None, "pos", "position", {},
                       [("x_m", pos.x, _SCALAR, "position.x"),
                        ("y_m", pos.y, _SCALAR, "position.y"),
                        ("psi_deg", pos.psi, _HEADING, "position.psi")])
        for node, table in self._tables(mapping, "heartbeat", HEARTBEAT_NODES):
            key = f"heartbeat.{node}"
            hb = from_mapping(HeartbeatTable, table, f"{w}: {key}")
            nid = int(NodeId[node.upper()])
            parts = [] if hb.state is None else [("state", hb.state, _STATE, f"{key}.state")]
            const = {"node": nid} if parts else {"node": nid, "state": _OPERATIONAL}
            self._bind(hb, Heartbeat, nid, f"hb_{node}", key, const, parts)
        e2e_tables = mapping.get("e2e", {})
        if not isinstance(e2e_tables, Mapping):
            raise ConfigError(f"{w}: e2e: expected a table of messages, got {e2e_tables!r}")
        for name, table in e2e_tables.items():
            self._e2e(name, table)
        for spec in self._specs.values():
            self._complete(spec)

    def _tables(self, mapping: Mapping[str, Any], section: str,
                allowed: tuple[str, ...]) -> list[tuple[str, Mapping[str, Any]]]:
        """The sub-tables of ``[section]``, keys checked against ``allowed``."""
        tables = mapping.get(section, {})
        if not isinstance(tables, Mapping):
            raise ConfigError(f"{self.where}: {section}: expected a table, got {tables!r}")
        out = []
        for key, table in tables.items():
            if key not in allowed:
                raise ConfigError(f"{self.where}: {section}.{key}: unknown key {key!r} "
                                  f"(known: {', '.join(allowed)})")
            if not isinstance(table, Mapping):
                raise ConfigError(f"{self.where}: {section}.{key}: expected a table, "
                                  f"got {table!r}")
            out.append((key, table))
        return out

    def _message(self, loc: _Located, key: str) -> Any:
        """The DBC message a table names."""
        w = f"{self.where}: {key}"
        try:
            if loc.message is not None:
                cmsg = self.db.get_message_by_name(loc.message)
            else:
                cmsg = self.db.get_message_by_frame_id(loc.frame_id)
        except KeyError:
            what = (f"message {loc.message!r}" if loc.message is not None
                    else f"frame ID {loc.frame_id:#x}")
            field = "message" if loc.message is not None else "frame_id"
            raise ConfigError(f"{w}.{field}: no {what} in the DBC (messages: "
                              f"{_names(m.name for m in self.db.messages)})") from None
        if cmsg.is_multiplexed() or cmsg.is_container:
            raise ConfigError(f"{w}: message {cmsg.name} is multiplexed; not supported")
        return cmsg

    def _signal(self, cmsg: Any, name: str, where: str) -> Any:
        try:
            sig = cmsg.get_signal_by_name(name)
        except KeyError:
            raise ConfigError(f"{where}: message {cmsg.name} has no signal {name!r} (signals: "
                              f"{_names(s.name for s in cmsg.signals)})") from None
        if sig.conversion.is_float or sig.is_float:
            raise ConfigError(f"{where}: signal {cmsg.name}.{name} is an IEEE float; "
                              "only integer signals are supported")
        return sig

    def _raw_range(self, cmsg: Any, sig: Any, where: str) -> tuple[int, int]:
        """The DBC's [min, max] of ``sig`` in raw values (the bit range if not given)."""
        lo, hi = _bits_range(sig)
        conv = sig.conversion
        if sig.minimum is not None and sig.maximum is not None:
            bounds = [(v - conv.offset) / conv.scale for v in (sig.minimum, sig.maximum)]
            lo = max(lo, math.ceil(min(bounds) - 1e-6))
            hi = min(hi, math.floor(max(bounds) + 1e-6))
        if lo > hi:
            raise ConfigError(f"{where}: signal {cmsg.name}.{sig.name}: its DBC range holds no "
                              "raw value")
        return lo, hi

    def _spec(self, cmsg: Any, key: str) -> _Spec:
        spec = self._specs.get(cmsg.frame_id)
        if spec is None:
            spec = self._specs[cmsg.frame_id] = _Spec(cmsg)
        elif spec.cmsg is not cmsg:
            raise ConfigError(f"{self.where}: {key}: frame ID {cmsg.frame_id:#x} of {cmsg.name} "
                              f"is also used by {spec.name} (11-bit and 29-bit)")
        return spec

    def _bind(self, t: _Located, cls: type, key: Any, channel: str, table: str,
              const: dict[str, Any], parts: list[tuple[str, Any, int, str]]) -> None:
        """Compile one table into a binding on its message and check it."""
        cmsg = self._message(t, table)
        spec = self._spec(cmsg, table)
        taken = {f.signal: f.key for b in spec.bindings for f in b.fields}
        fields = []
        for attr, cfg, kind, fkey in parts:
            other = taken.get(cfg.signal) or (f"{spec.bindings[0].table}.fixed"
                                              if cfg.signal in spec.fixed else None)
            if other:
                raise ConfigError(f"{self.where}: {fkey}.signal: {cmsg.name}.{cfg.signal} is "
                                  f"already used by {other}")
            taken[cfg.signal] = fkey
            fields.append(self._field(cmsg, attr, cfg, kind, fkey))
        binding = _Binding(cls, key, channel, table, const, tuple(fields))
        self._fixed(spec, t.fixed, table, set(taken))
        try:
            spec.state.update(self._pack(spec, binding, _zero(binding)))
        except EncodeError as exc:
            raise ConfigError(f"{self.where}: {table}: dphil's zero (initial) value cannot be "
                              f"encoded: {exc}") from None
        spec.bindings.append(binding)
        self._by_key[(cls, key)] = (spec, binding)

    def _field(self, cmsg: Any, attr: str, cfg: Any, kind: int, key: str) -> _Field:
        """Compile one signal mapping; checks the scale against the DBC range."""
        w = f"{self.where}: {key}"
        sig = self._signal(cmsg, cfg.signal, f"{w}.signal")
        conv = sig.conversion
        raw_lo, raw_hi = self._raw_range(cmsg, sig, w)
        to_raw = from_raw = None
        scale, offset, half_step = 1.0, 0.0, 0.0
        lo, hi, modulus = -math.inf, math.inf, 0
        if kind in (_STATUS, _STATE):
            if conv.scale != 1 or conv.offset != 0:
                raise ConfigError(f"{w}.signal: {cmsg.name}.{sig.name} has DBC scaling "
                                  f"({conv.scale:g}, {conv.offset:g}); a status or state "
                                  "signal must be (1, 0)")
            if cfg.map is not None:
                to_raw, from_raw = self._enum_map(cfg.map, kind, raw_lo, raw_hi, f"{w}.map")
        else:
            scale, offset = cfg.scale, cfg.offset
            # the DBC's range and resolution in dphil units
            a, b = sorted(((conv.raw_to_scaled(r) - offset) / scale) for r in (raw_lo, raw_hi))
            step = abs(conv.scale / scale)
            half_step = step / 2
            desc = (f"scale {scale:g} and offset {offset:g} give {cmsg.name}.{sig.name} "
                    f"(DBC [{sig.minimum}, {sig.maximum}], step {conv.scale:g}) the dphil range "
                    f"[{a:g}, {b:g}] in steps of {step:g}")
            if kind in (_BEARING, _HEADING):
                if cfg.range is not None:
                    raise ConfigError(f"{w}.range: an angle wraps; range is not allowed")
                turn = 360.0 / step
                modulus = round(turn)
                if abs(turn - modulus) > 1e-6 * turn:
                    raise ConfigError(f"{w}: {desc}: a turn is {turn:g} raw steps, not a whole "
                                      "number, so the angle cannot wrap exactly")
                if modulus < MIN_TURN_STEPS or raw_hi - raw_lo + 1 < modulus:
                    raise ConfigError(f"{w}: {desc}: an angle needs a full turn of 360 deg in "
                                      f"steps of at most {360 / MIN_TURN_STEPS:g} deg")
            else:
                if cfg.range is not None:
                    lo, hi = cfg.range
                if kind == _PITCH:
                    lo, hi = max(lo, -1.0), min(hi, 1.0)
                    if min(b, hi) <= max(a, lo):
                        raise ConfigError(f"{w}: {desc}: no pitch ratio in [{lo:g}, {hi:g}] "
                                          "reaches it (for a pitch in %, scale = 100)")
                    if step > 2.0 / MIN_PITCH_STEPS:
                        raise ConfigError(f"{w}: {desc}: fewer than {MIN_PITCH_STEPS} steps "
                                          "across [-1, 1] (for a pitch in %, scale = 100)")
        return _Field(attr, sig.name, key, kind, scale, offset, lo, hi, half_step, conv,
                      raw_lo, raw_hi, modulus, to_raw, from_raw)

    def _enum_map(self, table: Any, kind: int, raw_lo: int, raw_hi: int,
                  where: str) -> tuple[dict[int, int], dict[int, int]]:
        """``map = {signal value: dphil value}`` of a status (flag names) or state (NMT name)."""
        if not isinstance(table, Mapping) or not table:
            raise ConfigError(f"{where}: expected a table of signal value = dphil value")
        from_raw: dict[int, int] = {}
        for text, value in table.items():
            raw = _int_key(text, where)
            if not raw_lo <= raw <= raw_hi:
                raise ConfigError(f"{where}.{text}: {raw} is outside the signal's DBC range "
                                  f"[{raw_lo}, {raw_hi}]")
            from_raw[raw] = (self._status_value(value, f"{where}.{text}") if kind == _STATUS
                             else self._state_value(value, f"{where}.{text}"))
        to_raw: dict[int, int] = {}
        if kind == _STATE:
            for raw, state in from_raw.items():
                to_raw.setdefault(state, raw)
            return to_raw, from_raw
        for status in range(16):  # best entry: same bits, else most bits without extra ones
            best = None
            for raw, bits in from_raw.items():
                if bits & ~status:
                    continue
                if best is None or bin(bits).count("1") > bin(from_raw[best]).count("1"):
                    best = raw
            if best is not None:
                to_raw[status] = best
        return to_raw, from_raw

    @staticmethod
    def _status_value(value: Any, where: str) -> int:
        names = list(ThrusterStatus.__members__)
        if isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= 15:
            return value
        if isinstance(value, list) and all(isinstance(v, str) for v in value):
            bits = 0
            for v in value:
                if v.upper() not in ThrusterStatus.__members__:
                    raise ConfigError(f"{where}: unknown status flag {v!r} (known: "
                                      f"{', '.join(names)})")
                bits |= int(ThrusterStatus[v.upper()])
            return bits
        raise ConfigError(f"{where}: expected a list of status flags ({', '.join(names)}) or "
                          f"an integer 0..15, got {value!r}")

    @staticmethod
    def _state_value(value: Any, where: str) -> int:
        names = list(NmtState.__members__)
        if isinstance(value, str) and value.upper() in NmtState.__members__:
            return int(NmtState[value.upper()])
        if isinstance(value, int) and not isinstance(value, bool) and value in _NMT_VALUES:
            return value
        raise ConfigError(f"{where}: expected an NMT state ({', '.join(names)}), got {value!r}")

    def _fixed(self, spec: _Spec, table: Any, key: str, mapped: set[str]) -> None:
        """``[<table>.fixed]``: constant values of other signals of the message."""
        if table is None:
            return
        w = f"{self.where}: {key}.fixed"
        if not isinstance(table, Mapping):
            raise ConfigError(f"{w}: expected a table of signal = value, got {table!r}")
        for name, value in table.items():
            where = f"{w}.{name}"
            sig = self._signal(spec.cmsg, name, where)
            if name in mapped:
                raise ConfigError(f"{where}: signal {spec.name}.{name} is mapped, not fixed")
            if isinstance(value, str):
                try:
                    value = sig.choice_to_number(value)
                except (KeyError, AttributeError, TypeError):
                    choices = sorted(str(c) for c in (sig.choices or {}).values())
                    raise ConfigError(f"{where}: {value!r} is not a value name of "
                                      f"{spec.name}.{name} (names: {', '.join(choices) or '-'})"
                                      ) from None
            if isinstance(value, bool):
                value = int(value)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise ConfigError(f"{where}: expected a number or a value name, got {value!r}")
            raw = sig.conversion.numeric_scaled_to_raw(value)
            lo, hi = self._raw_range(spec.cmsg, sig, where)
            if not lo <= raw <= hi:
                raise ConfigError(f"{where}: {value!r} is outside the DBC range "
                                  f"[{sig.minimum}, {sig.maximum}] of {spec.name}.{name}")
            if spec.fixed.get(name, raw) != raw:
                raise ConfigError(f"{where}: conflicts with another table's fixed value of "
                                  f"{spec.name}.{name}")
            spec.fixed[name] = raw

    def _e2e(self, name: str, table: Any) -> None:
        """``[e2e.<message>]``: the message's alive counter and profile-1 CRC signals."""
        w = f"{self.where}: e2e.{name}"
        if not isinstance(table, Mapping):
            raise ConfigError(f"{w}: expected a table, got {table!r}")
        t = from_mapping(E2ETable, table, w)
        spec = next((s for s in self._specs.values() if s.name == name), None)
        if spec is None:
            raise ConfigError(f"{w}: {name!r} is not a message mapped by this file (mapped: "
                              f"{_names(s.name for s in self._specs.values())})")
        used = {f.signal for b in spec.bindings for f in b.fields} | set(spec.fixed)
        for role, sig_name in (("counter", t.counter), ("crc", t.crc)):
            if sig_name is None:
                continue
            sig = self._signal(spec.cmsg, sig_name, f"{w}.{role}")
            if sig_name in used:
                raise ConfigError(f"{w}.{role}: signal {name}.{sig_name} is already mapped or "
                                  "fixed")
            used.add(sig_name)
            if sig.is_signed or sig.conversion.scale != 1 or sig.conversion.offset != 0:
                raise ConfigError(f"{w}.{role}: {name}.{sig_name} must be unsigned with "
                                  "scaling (1, 0)")
            if role == "counter":
                if _bits_range(sig)[1] < e2e.COUNTER_MODULUS - 1:
                    raise ConfigError(f"{w}.counter: {name}.{sig_name} has {sig.length} bits; "
                                      f"the alive counter runs 0..{e2e.COUNTER_MODULUS - 1}")
                spec.counter = sig_name
            else:
                aligned = (sig.start % 8 == 0 if sig.byte_order == "little_endian"
                           else sig.start % 8 == 7)
                if sig.length != 8 or not aligned:
                    raise ConfigError(f"{w}.crc: {name}.{sig_name} must be one whole byte for "
                                      "the CRC-8")
                spec.crc_byte = sig.start // 8
                spec.data_id = int(t.data_id or 0)
                spec.fixed[sig_name] = 0  # the CRC byte is written after packing

    def _complete(self, spec: _Spec) -> None:
        """Every signal of a mapped message needs a value: mapped, E2E, fixed or DBC initial."""
        for sig in spec.cmsg.signals:
            if sig.name in spec.state or sig.name in spec.fixed or sig.name == spec.counter:
                continue
            if sig.raw_initial is not None:
                spec.fixed[sig.name] = int(sig.raw_initial)
                continue
            tables = ", ".join(b.table for b in spec.bindings)
            raise ConfigError(f"{self.where}: {tables}: signal {spec.name}.{sig.name} has no "
                              f"value: map it or give it in [{spec.bindings[0].table}.fixed]")

    # --- lookup -------------------------------------------------------------------------

    def channel_of(self, arbitration_id: int) -> str | None:
        """dphil channel(s) of a CAN ID ("p1", "fb1", "pos", "hb_ecu1", "p6+beta6"), or None."""
        spec = self._specs.get(arbitration_id)
        return "+".join(b.channel for b in spec.bindings) if spec else None

    def name_of(self, arbitration_id: int) -> str | None:
        """DBC message name of a mapped CAN ID, None if not mapped."""
        spec = self._specs.get(arbitration_id)
        return spec.name if spec else None

    def is_sim_only(self, arbitration_id: int) -> bool:
        """Always False: a real bus carries no lockstep traffic."""
        return False

    def is_extended(self, arbitration_id: int) -> bool:
        """True if the mapped message with this ID has a 29-bit ID (for acceptance filters)."""
        spec = self._specs.get(arbitration_id)
        return bool(spec and spec.extended)

    def ids_of(self, cls: type, key: Any = None) -> list[int]:
        """CAN IDs carrying messages of class ``cls`` (and of that channel, thruster or node)."""
        return sorted({spec.frame_id for (c, k), (spec, _) in self._by_key.items()
                       if c is cls and (key is None or k == key)})

    def carries(self, msg: Message) -> bool:
        """True if the mapping puts ``msg`` on the bus."""
        return (type(msg), _key_of(msg)) in self._by_key

    def arbitration_id_of(self, msg: Message) -> int:
        """The CAN ID that carries ``msg``."""
        return self._lookup(msg)[0].frame_id

    def _lookup(self, msg: Message) -> tuple[_Spec, _Binding]:
        found = self._by_key.get((type(msg), _key_of(msg)))
        if found is not None:
            return found
        if isinstance(msg, Heartbeat | SimSync | SimAck):
            raise NotCarried(f"{self.where} does not carry {msg!r} (no table for it)")
        table = {Command: "commands.{}", ThrusterFeedback: "feedback.{}",
                 PositionMeasurement: "position"}.get(type(msg), "{}")
        raise EncodeError(f"{self.where}: no [{table.format(_key_of(msg))}] table for {msg!r}")

    # --- values <-> raw -----------------------------------------------------------------

    def _pack(self, spec: _Spec, binding: _Binding, msg: Any) -> dict[str, int]:
        """Raw signal values of ``msg``; raises EncodeError naming message, signal and range."""
        return {f.signal: self._to_raw(spec, f, getattr(msg, f.attr)) for f in binding.fields}

    @staticmethod
    def _to_raw(spec: _Spec, f: _Field, value: Any) -> int:
        what = f"{spec.name}.{f.signal} ({f.key})"
        if f.kind in (_STATUS, _STATE):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            if isinstance(value, bool) or not isinstance(value, int):
                raise EncodeError(f"{what}: {f.attr}={value!r} is not an integer")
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
        try:
            x = float(value)
        except (TypeError, ValueError):
            raise EncodeError(f"{what}: {f.attr}={value!r} is not a number") from None
        if not math.isfinite(x):
            raise EncodeError(f"{what}: {f.attr}={value!r} is not finite")
        raw = f.conversion.numeric_scaled_to_raw(f.scale * x + f.offset)
        if f.modulus:
            return f.raw_lo + (raw - f.raw_lo) % f.modulus
        slack = f.half_step * 2e-6  # as cantools' strict mode: float noise is not an error
        if not f.lo - slack <= x <= f.hi + slack:
            raise EncodeError(f"{what}: {f.attr}={value!r} outside [{f.lo:g}, {f.hi:g}]")
        if not f.raw_lo <= raw <= f.raw_hi:
            a, b = sorted((f.conversion.raw_to_scaled(r) - f.offset) / f.scale
                          for r in (f.raw_lo, f.raw_hi))
            raise EncodeError(f"{what}: {f.attr}={value!r} outside the DBC range, "
                              f"[{a:g}, {b:g}] in dphil units")
        return raw

    @staticmethod
    def _from_raw(f: _Field, raw: int) -> tuple[Any, str]:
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

    def _unpack(self, binding: _Binding, raw: Mapping[str, int]) -> tuple[Message | None, str]:
        kwargs = dict(binding.const)
        for f in binding.fields:
            value, why = self._from_raw(f, raw[f.signal])
            if value is None:
                return None, why
            kwargs[f.attr] = value
        return binding.cls(**kwargs), ""

    def quantize(self, msg: Message) -> Message:
        """``msg`` as a receiver sees it after encode and decode, touching no state.

        Equal to ``decode(encode(msg)).message`` for that channel; raises where encode would.
        """
        spec, binding = self._lookup(msg)
        out, why = self._unpack(binding, self._pack(spec, binding, msg))
        if out is None:
            raise EncodeError(f"{spec.name}: {why}")
        return out

    # --- encode -------------------------------------------------------------------------

    def encode(self, msg: Message, timestamp: float = 0.0) -> can.Message:
        """The frame for ``msg``: its signals, the message's other channels at their last sent
        values, constants, the next alive counter and the CRC.

        Raises EncodeError (NotCarried if the mapping has no table for the message).
        """
        spec, binding = self._lookup(msg)
        raw = self._pack(spec, binding, msg)
        values = {**spec.fixed, **spec.state, **raw}
        if spec.counter is not None:
            counter = self._tx_counters.get(spec.frame_id)
            if counter is None:
                counter = self._tx_counters[spec.frame_id] = e2e.AliveCounter()
            values[spec.counter] = counter.next()
        try:
            data = bytearray(spec.cmsg.encode(values, scaling=False, strict=False))
        except (ValueError, TypeError, KeyError, OverflowError) as exc:
            raise EncodeError(f"{spec.name}: {exc}") from exc
        if spec.crc_byte is not None:
            data[spec.crc_byte] = _crc(spec.data_id, data, spec.crc_byte)
        spec.state.update(raw)
        return can.Message(timestamp=timestamp, arbitration_id=spec.frame_id,
                           is_extended_id=spec.extended, is_fd=bool(spec.cmsg.is_fd),
                           dlc=spec.length, data=data)

    # --- decode -------------------------------------------------------------------------

    def decode(self, frame: can.Message) -> MappedDecodeResult:
        """Classify and decode one frame; never raises, whatever the frame holds."""
        try:
            result = self._decode(frame)
        except Exception as exc:  # a receiver must survive any frame
            arb = _safe_id(frame)
            spec = self._specs.get(arb)
            result = MappedDecodeResult(DecodeStatus.DECODE_ERROR, arb,
                                        spec.name if spec else None,
                                        detail=f"{type(exc).__name__}: {exc}")
        self.stats.add(result.name or f"0x{result.arbitration_id:X}", result.status, result.lost)
        return result

    def _decode(self, frame: can.Message) -> MappedDecodeResult:
        arb = int(frame.arbitration_id)
        if frame.is_error_frame:
            return MappedDecodeResult(DecodeStatus.DECODE_ERROR, arb, detail="error frame")
        spec = self._specs.get(arb)
        if spec is None or spec.extended != bool(frame.is_extended_id):
            detail = "" if spec is None else (
                f"{'29' if frame.is_extended_id else '11'}-bit ID; {spec.name} has the other")
            return MappedDecodeResult(DecodeStatus.UNKNOWN_ID, arb, detail=detail)
        name = spec.name
        wrong = frame_type_error(frame, bool(spec.cmsg.is_fd))
        if wrong is not None:
            return MappedDecodeResult(DecodeStatus.WRONG_FRAME_TYPE, arb, name, detail=wrong)
        data = bytes(frame.data or b"")
        if len(data) != spec.length:
            return MappedDecodeResult(DecodeStatus.BAD_LENGTH, arb, name,
                                      detail=f"{len(data)} bytes, expected {spec.length}")
        if spec.crc_byte is not None and data[spec.crc_byte] != _crc(spec.data_id, data,
                                                                     spec.crc_byte):
            return MappedDecodeResult(DecodeStatus.CRC_ERROR, arb, name)
        raw = spec.cmsg.decode(data, decode_choices=False, scaling=False)
        status, lost = DecodeStatus.OK, 0
        if spec.counter is not None:
            value = int(raw[spec.counter])
            status, lost = self._rx.classify(arb, value)
            if status is DecodeStatus.REPEATED:
                return MappedDecodeResult(status, arb, name)
            if status is DecodeStatus.WRONG_SEQUENCE:
                return MappedDecodeResult(status, arb, name, detail=f"counter {value}")
        messages = []
        for binding in spec.bindings:
            msg, why = self._unpack(binding, raw)
            if msg is None:
                return MappedDecodeResult(DecodeStatus.OUT_OF_RANGE, arb, name, lost=lost,
                                          detail=why)
            messages.append(msg)
        return MappedDecodeResult(status, arb, name, messages[0], lost, messages=tuple(messages))

    def reset_receiver(self) -> None:
        """Forget all receiver counters (the next frame of each ID is accepted as initial)."""
        self._rx.clear()


def _is_a_frame_codec(codec: MappedCodec) -> FrameCodec:  # mypy: MappedCodec is a FrameCodec
    return codec
