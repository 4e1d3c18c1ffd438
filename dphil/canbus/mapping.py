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

Each message's decoder and encoders are generated once (:mod:`dphil.canbus.mapping_compiled`);
``MappedCodec(..., compiled=False)`` keeps the generic path through cantools, the reference.
"""


from __future__ import annotations

import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import can

from dphil.canbus import e2e
from dphil.canbus.codec import (
    CodecStats,
    DecodeStatus,
    EncodeError,
    FrameCodec,
    ReceiverCounters,
)
from dphil.canbus.codec import _key_of_msg as _key_of
from dphil.canbus.dbcfile import load_dbc
from dphil.canbus.decoding import (
    DecodeResult,
    Passed,
    check_frame,
    decode_dispatch,
    never_raising,
    rejecter,
)
from dphil.canbus.mapping_build import MappingBuilder
from dphil.canbus.mapping_compiled import compile_spec
from dphil.canbus.mapping_model import (
    MappedDecodeResult,
    NotCarried,
    _Binding,
    _crc,
    _Spec,
    pack,
    unpack,
)
from dphil.config import ConfigError
from dphil.protocol.messages import (
    Command,
    Heartbeat,
    Message,
    PositionMeasurement,
    SimAck,
    SimSync,
    ThrusterFeedback,
)

__all__ = ["MappedCodec", "MappedDecodeResult", "NotCarried"]


class MappedCodec(MappingBuilder):
    """Codec (same interface and semantics as :class:`dphil.canbus.codec.Codec`) for a user's DBC
    through a mapping; one instance keeps its sender counters, sender state and receivers."""

    def __init__(self, db: Any, mapping: Mapping[str, Any], where: str = "mapping",
                 max_delta: int = e2e.DEFAULT_MAX_DELTA, compiled: bool = True) -> None:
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
        self._encoders: dict[tuple[type, Any], Callable[[Any, float], can.Message]] = {}
        self._decode_frame: Callable[[Any], DecodeResult] = self._decode_reference
        self.sources: dict[str, str] = {}  # generated source by DBC message name
        if compiled and 1 <= max_delta < e2e.COUNTER_MODULUS:  # else the reference raises
            self._compile()

    def _compile(self) -> None:
        """Each mapped message's decoder and encoders (mapping_compiled), generated once."""
        ctx = {"LAST": self._rx.last, "TX": self._tx_counters, "N": self.stats.by_key,
               "LOST": self.stats.lost, "REJECT": rejecter(self.stats, MappedDecodeResult),
               "SLOW_ENCODE": self._encode_reference}
        decoders = {}
        for spec in self._specs.values():
            decode, encoders, self.sources[spec.name] = compile_spec(spec, ctx, self.max_delta)
            decoders[spec.frame_id] = decode
            for i, fn in encoders.items():
                b = spec.bindings[i]
                self._encoders[(b.cls, b.key)] = fn
        extended = {s.frame_id: s.extended for s in self._specs.values()}
        self._decode_frame = decode_dispatch(decoders, self.stats, self.name_of, extended,
                                             MappedDecodeResult)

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
            db = load_dbc(dbc_path)
        except Exception as exc:
            raise ConfigError(f"{dbc_path}: not a valid DBC: {' '.join(str(exc).split())}"
                              ) from exc
        try:
            data = tomllib.loads(mapping_path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{mapping_path}: {exc}") from None
        except RecursionError:
            raise ConfigError(f"{mapping_path}: nested too deeply for a mapping") from None
        return cls(db, data, str(mapping_path), **kwargs)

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

    @property
    def tables(self) -> frozenset[str]:
        """The mapping's tables that carry a message: "commands.p1", "feedback.1", ..."""
        return frozenset(binding.table for _, binding in self._by_key.values())

    def carries(self, msg: Message) -> bool:
        """True if the mapping puts ``msg`` on the bus."""
        return (type(msg), _key_of(msg)) in self._by_key

    def arbitration_id_of(self, msg: Message) -> int:
        """The CAN ID that carries ``msg``."""
        return self._lookup(msg)[0].frame_id

    def command_range(self, channel: str) -> tuple[float, float]:
        """The values a Command of ``channel`` can carry (its mapping's ``range``)."""
        (f,) = [f for f in self._lookup(Command(channel, 0.0))[1].fields if f.attr == "value"]
        return f.lo, f.hi

    def _lookup(self, msg: Message) -> tuple[_Spec, _Binding]:
        found = self._by_key.get((type(msg), _key_of(msg)))
        if found is not None:
            return found
        if isinstance(msg, Heartbeat | SimSync | SimAck):
            raise NotCarried(f"{self.where} does not carry {msg!r} (no table for it)")
        table = {Command: "commands.{}", ThrusterFeedback: "feedback.{}",
                 PositionMeasurement: "position"}.get(type(msg), "{}")
        raise EncodeError(f"{self.where}: no [{table.format(_key_of(msg))}] table for {msg!r}")

    def quantize(self, msg: Message) -> Message:
        """``msg`` as a receiver sees it after encode and decode, touching no state.

        Equal to ``decode(encode(msg)).message`` for that channel; raises where encode would.
        """
        spec, binding = self._lookup(msg)
        out, why = unpack(binding, pack(spec, binding, msg))
        if out is None:
            raise EncodeError(f"{spec.name}: {why}")
        return out

    # --- encode -------------------------------------------------------------------------

    def encode(self, msg: Message, timestamp: float = 0.0) -> can.Message:
        """The frame for ``msg``: its signals, the message's other channels at their last sent
        values, constants, the next alive counter and the CRC.

        Raises EncodeError (NotCarried if the mapping has no table for the message).
        """
        fn = self._encoders.get((type(msg), _key_of(msg)))
        return fn(msg, timestamp) if fn is not None else self._encode_reference(msg, timestamp)

    def _encode_reference(self, msg: Message, timestamp: float = 0.0) -> can.Message:
        spec, binding = self._lookup(msg)
        raw = pack(spec, binding, msg)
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
        result = self._decode_frame(frame)
        assert isinstance(result, MappedDecodeResult)
        return result

    def _decode_reference(self, frame: can.Message) -> MappedDecodeResult:
        result = never_raising(self._decode, frame, self.name_of, self.stats, MappedDecodeResult)
        assert isinstance(result, MappedDecodeResult)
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
        passed = check_frame(frame, spec.wire_check(), self._rx, MappedDecodeResult)
        if not isinstance(passed, Passed):
            assert isinstance(passed, MappedDecodeResult)
            return passed
        data, status, lost = passed
        raw = spec.cmsg.decode(data, decode_choices=False, scaling=False)
        messages = []
        for binding in spec.bindings:
            msg, why = unpack(binding, raw)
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
