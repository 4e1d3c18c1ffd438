"""Wire format: dphil.protocol.messages dataclasses <-> CAN frames, as defined in ``dbc/dphil.dbc``.

Why: the nodes talk in engineering units; this module is the one place that maps them to frames.
Encoding uses cantools' strict mode and adds the E2E alive counter and CRC
(:mod:`dphil.canbus.e2e`).
Decoding never raises: every frame gives a :class:`DecodeResult` whose status says whether its
value may be applied, and every status is counted in :attr:`Codec.stats`.

Each message's decoder, encoder and quantiser is compiled once, at construction, from the DBC
(:mod:`dphil.canbus.compiled`: 4-5x faster than this module's generic path through cantools, with
the same results); ``Codec(db, compiled=False)`` keeps the generic path, the reference.

Angles wrap instead of being rejected: bearings are sent in (-180, 180] deg, the heading in
[0, 360) deg; the wrap is done on the quantised raw value, so a decoded angle is what was encoded
up to half a resolution step (modulo 360).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
from cantools.database.errors import EncodeError as _CantoolsEncodeError

from dphil.canbus import compiled as _compiled
from dphil.canbus import e2e
from dphil.canbus.compiled import NMT_VALUES as _NMT_VALUES
from dphil.canbus.compiled import _attr, _Field, _Spec
from dphil.canbus.dbccheck import check_message
from dphil.canbus.dbcfile import ContentKey, load_dbc_keyed
from dphil.canbus.decoding import (
    CodecStats,
    DecodeResult,
    DecodeStatus,
    FrameCodec,
    Passed,
    ReceiverCounters,
    check_frame,
    decode_dispatch,
    frame_type_error,
    never_raising,
    rejecter,
)
from dphil.canbus.values import integral_value, real_value
from dphil.errors import DbcError, EncodeError
from dphil.protocol.messages import (
    CHANNELS,
    Command,
    Heartbeat,
    Message,
    NmtCommand,
    NodeId,
    PositionMeasurement,
    SimAck,
    SimSync,
    ThrusterFeedback,
)
from dphil.resources import dbc_path

__all__ = ["Codec", "CodecStats", "DecodeResult", "DecodeStatus", "EncodeError", "FrameCodec",
           "ReceiverCounters", "frame_type_error", "integral_value", "real_value"]

#: The attribute that tells a class's messages apart (which channel, thruster or node).
_KEY_ATTR = {Command: "channel", ThrusterFeedback: "thruster", SimAck: "node", Heartbeat: "node"}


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
    counter checker per arbitration ID.  ``compiled=False``: the generic (reference) path only.
    ``frame``: what the compiled encoders build instead of a ``can.Message``, called with the
    same keywords (timestamp, arbitration_id, is_extended_id, dlc, data): a writer that needs
    only the ID and the bytes saves the cost of a ``can.Message`` (the reference path still
    gives one).  ``content_key``: the key of the DBC content ``db`` was parsed from
    (:func:`~dphil.canbus.dbcfile.load_dbc_keyed`), for a ``db`` exactly as parsed (unchanged:
    :meth:`from_dbc` passes it): the code generated for it is then shared by every codec of
    that content, not only by those of one database object.
    """

    def __init__(self, db: Any, max_delta: int = e2e.DEFAULT_MAX_DELTA,
                 compiled: bool = True, content_key: ContentKey | None = None,
                 frame: Callable[..., Any] | None = None) -> None:
        self.db = db
        self._content_key = content_key
        self._frame = frame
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
            check_message(cmsg, bound[2].values())  # DbcError before anything is built
            spec = _Spec(cmsg, *bound)
            self._by_id[spec.frame_id] = spec
            self._by_key[(spec.cls, _key_of_fixed(spec.cls, spec.fixed))] = spec
            self._channels[spec.frame_id] = spec.channel
        self._tx_counters: dict[int, e2e.AliveCounter] = {}
        self._rx = ReceiverCounters(max_delta)
        self._encoders: dict[tuple[type, Any], Callable[[Any, float], can.Message]] = {}
        self._quantizers: dict[tuple[type, Any], Callable[[Any], Message]] = {}
        self._decode_frame: Callable[[Any], DecodeResult] = self._decode_reference
        #: the generated source of each compiled message, by DBC name (for reading and tests)
        self.sources: dict[str, str] = {}
        if compiled and 1 <= max_delta < e2e.COUNTER_MODULUS:  # else the reference raises
            self._compile()

    def _compile(self) -> None:
        """Each message's decoder, encoder and quantiser, generated once for this DBC."""
        ctx = {"LAST": self._rx.last, "TX": self._tx_counters, "N": self.stats.by_key,
               "LOST": self.stats.lost, "REJECT": rejecter(self.stats),
               "SLOW_ENCODE": self._encode_reference, "SLOW_QUANTIZE": self._quantize_reference}
        if self._frame is not None:
            ctx["MESSAGE"] = self._frame
        decoders: dict[int, Callable[[Any, int], DecodeResult]] = {}
        for spec in self._by_id.values():
            out = _compiled.codec_message(spec, ctx, self.max_delta, self._content_key)
            self.sources[spec.name] = out.source
            decoders[spec.frame_id] = out.decode or (lambda f, _: self._decode_reference(f))
            key = (spec.cls, _key_of_fixed(spec.cls, spec.fixed))
            if self._by_key.get(key) is spec:
                if out.encode is not None:
                    self._encoders[key] = out.encode
                if out.quantize is not None:
                    self._quantizers[key] = out.quantize
        self._decode_frame = decode_dispatch(decoders, self.stats, self.name_of)

    @classmethod
    def from_dbc(cls, path: str | Path | None = None, **kwargs: Any) -> Codec:
        """Load a DBC (None: the packaged ``dphil.dbc``); bad files raise with the path named."""
        path = Path(path) if path is not None else dbc_path()
        try:
            db, key = load_dbc_keyed(path)
        except FileNotFoundError:
            raise
        except Exception as exc:
            raise DbcError(f"{path}: not a valid DBC: {' '.join(str(exc).split())}") from exc
        try:
            kwargs.setdefault("content_key", key)
            return cls(db, **kwargs)
        except DbcError as exc:  # a signal dphil cannot use: name the file too
            raise DbcError(f"{path}: {exc}") from None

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

    def command_range(self, channel: str) -> tuple[float, float]:
        """The values a Command of ``channel`` can carry (its DBC signal's [min, max])."""
        spec = self._spec_for(Command(channel, 0.0))
        (f,) = [f for f in spec.fields if f.attr == "value"]
        return f.minimum, f.maximum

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
            n = integral_value(value)
            if n is None:
                raise EncodeError(f"{spec.name}.{f.signal}: {f.attr}={value!r} is not an integer")
            value = n
            if f.nmt and value not in _NMT_VALUES:
                raise EncodeError(f"{spec.name}.{f.signal}: {value!r} is not a CANopen NMT state")
            if not f.minimum <= value <= f.maximum:
                raise EncodeError(
                    f"{spec.name}.{f.signal}: {f.attr}={value!r} outside "
                    f"[{f.minimum:g}, {f.maximum:g}]"
                )
            return value
        x = real_value(value)
        if x is None:
            raise EncodeError(f"{spec.name}.{f.signal}: {f.attr}={value!r} is not a number")
        if not math.isfinite(x):
            raise EncodeError(f"{spec.name}.{f.signal}: {f.attr}={value!r} is not finite")
        if f.wrap:
            try:
                raw = f.conversion.numeric_scaled_to_raw(x) % f.modulus
            except OverflowError:  # finite, but beyond any raw value
                raise EncodeError(f"{spec.name}.{f.signal}: {f.attr}={value!r} is too large "
                                  "to wrap") from None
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
        fn = self._quantizers.get((type(msg), _key_of_msg(msg)))
        return fn(msg) if fn is not None else self._quantize_reference(msg)

    def _quantize_reference(self, msg: Message) -> Message:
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
        fn = self._encoders.get((type(msg), _key_of_msg(msg)))
        return fn(msg, timestamp) if fn is not None else self._encode_reference(msg, timestamp)

    def _encode_reference(self, msg: Message, timestamp: float = 0.0) -> can.Message:
        spec = self._spec_for(msg)
        values: dict[str, Any] = {}
        for f in spec.fields:
            raw = self._raw(spec, f, getattr(msg, f.attr))
            if f.is_int:
                values[f.signal] = raw
            elif f.wrap:
                values[f.signal] = f.conversion.raw_to_scaled(raw)
            else:  # a real number (checked by _raw), as a float: cantools takes no numpy
                values[f.signal] = float(getattr(msg, f.attr))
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
        return self._decode_frame(frame)

    def _decode_reference(self, frame: can.Message) -> DecodeResult:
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
    attr = _KEY_ATTR.get(cls)
    return fixed[attr] if attr else None


def _key_of_msg(msg: Any) -> Any:
    attr = _KEY_ATTR.get(type(msg))
    return getattr(msg, attr) if attr else None



def _is_a_frame_codec(codec: Codec) -> FrameCodec:  # mypy: Codec is a FrameCodec
    return codec
