"""What a :class:`~dphil.canbus.codec.Codec` precomputes for each message of dphil's DBC: its
binding to a dataclass (from the Channel attribute), its fields and checks (:class:`_Spec`),
and its decoder, encoder and quantiser, generated as Python source and compiled once
(issue 12 item 4; the toolkit is :mod:`dphil.canbus.codegen`).

Why: a frame through cantools' generic ``Message.decode`` plus dphil's checks costs about 7 us;
the same work written out for one message (shifts and masks on one integer, the E2E CRC
unrolled, range bounds as literals) costs a fraction of it.  The code objects are cached by
source text, so a second codec compiles nothing; each codec binds them to its own state
(receiver and sender counters, statistics).

The generated code does what the reference path (``Codec(..., compiled=False)``) does: the same
check ladder, DecodeStatus and detail texts, the same floating-point expressions, the same
bytes.  What is unusual is delegated, not compiled: an encoder hands any value that is not a
plain float (or int for integer fields) inside its range to the reference path, which then
encodes it or raises its EncodeError; a message the generator does not cover (a float signal,
an unknown conversion) uses the reference path entirely.  tests/canbus/test_compiled*.py check
the equality with hypothesis.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import weakref
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass
from typing import Any

import can

from dphil.canbus import e2e
from dphil.canbus.codegen import (
    Source,
    always_within,
    bits_range,
    construct,
    count_accepted,
    counter_check,
    crc_check,
    crc_lines,
    frame_checks,
    is_float_valued,
    linear,
    raw_reads,
    scaled,
    to_raw,
)
from dphil.canbus.dbccheck import overflow_bound
from dphil.canbus.decoding import DecodeResult, DecodeStatus, WireCheck
from dphil.protocol.messages import (
    Command,
    Heartbeat,
    NmtCommand,
    NmtState,
    NodeId,
    PositionMeasurement,
    SimAck,
    SimSync,
    ThrusterFeedback,
)

__all__ = ["Compiled", "channel_name", "codec_message"]

Decoder = Callable[[Any, int], DecodeResult]
NMT_VALUES = frozenset(int(s) for s in NmtState)


# --- each DBC message: its dataclass, fields and checks ---------------------------------------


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


def channel_name(cls: type, key: Any = None) -> str:
    """The Channel attribute of the message of ``cls`` and ``key`` (channel, thruster or node
    ID) in dphil's DBC: "p1", "beta6", "fb2", "pos", "sync", "ack_ecu1", "hb_plant", "nmt"."""
    if cls is Command:
        return str(key)
    if cls is ThrusterFeedback:
        return f"fb{key}"
    node = NodeId(key).name.lower() if cls in (SimAck, Heartbeat) else ""
    names = {PositionMeasurement: "pos", SimSync: "sync", SimAck: f"ack_{node}",
             Heartbeat: f"hb_{node}", NmtCommand: "nmt"}
    return names[cls]


def _attr(attributes: Any, name: str, default: Any) -> Any:
    item = attributes.get(name) if attributes else None
    return default if item is None or item.value in ("", None) else item.value


# --- the dphil DBC's messages (Codec) --------------------------------------------------------


@dataclasses.dataclass(frozen=True, slots=True)
class Compiled:
    """One message's generated functions (None: the reference path) and their source."""

    decode: Decoder | None
    encode: Callable[[Any, float], can.Message] | None
    quantize: Callable[[Any], Any] | None
    source: str


#: generated modules by DBC message and max_delta (a spec follows from its DBC message alone)
_GENERATED: weakref.WeakKeyDictionary[Any, dict[int, Source]] = weakref.WeakKeyDictionary()

#: the same by DBC file content (each codec of a file has its own copy of the database, so
#: its messages are other objects), frame ID, message name and max_delta; the oldest go first
_BY_CONTENT: dict[tuple[Hashable, int, str, int], Source] = {}
_BY_CONTENT_KEEP = 1024
_BY_CONTENT_LOCK = threading.Lock()


def codec_message(spec: Any, ctx: Mapping[str, Any], max_delta: int,
                  content_key: Hashable | None = None) -> Compiled:
    """Decoder, encoder and quantiser of one :class:`_Spec`, generated once per DBC message
    (once per DBC file content with its ``content_key``, see ``Codec``).

    ``ctx`` binds the codec's state: LAST (receiver counters), TX (sender counters), N and
    LOST (statistics), REJECT, SLOW_ENCODE and SLOW_QUANTIZE (the reference path)."""
    src = _source(spec, max_delta, content_key)
    ns = src.run(ctx)
    return Compiled(ns.get("decode"), ns.get("encode"), ns.get("quantize"), src.text())


def _source(spec: Any, max_delta: int, content_key: Hashable | None) -> Source:
    if content_key is not None:  # a DBC may name two messages alike: the ID tells them apart
        key = (content_key, spec.frame_id, spec.name, max_delta)
        with _BY_CONTENT_LOCK:
            src = _BY_CONTENT.get(key)
        if src is None:
            src = _generate(spec, max_delta)
            with _BY_CONTENT_LOCK:
                while len(_BY_CONTENT) >= _BY_CONTENT_KEEP:
                    del _BY_CONTENT[next(iter(_BY_CONTENT))]
                _BY_CONTENT[key] = src
        return src
    per_delta = _GENERATED.setdefault(spec.cmsg, {})
    src = per_delta.get(max_delta)
    if src is None:
        src = per_delta[max_delta] = _generate(spec, max_delta)
    return src


def _generate(spec: Any, max_delta: int) -> Source:
    src = Source(f"<dphil.canbus.compiled {spec.name}>")
    src.const("NAME", spec.name)
    src.const("NAME_OK", (spec.name, DecodeStatus.OK.value))
    src.const("NAME_LOST", (spec.name, DecodeStatus.OK_SOME_LOST.value))
    src.const("NMT", NMT_VALUES)
    for attr, value in spec.fixed.items():
        src.const(f"FIXED_{attr}", value)
    sigs = [spec.cmsg.get_signal_by_name(f.signal) for f in spec.fields]
    if all(scaled(f.conversion, "raw") for f in spec.fields):
        _codec_decoder(src, spec, sigs, max_delta)
    names = {s.name for s in spec.cmsg.signals}
    e2e_names = {"CRC", "AliveCounter"} if spec.data_id is not None else set()
    if names == {f.signal for f in spec.fields} | e2e_names and all(
            s.byte_order == "little_endian" for s in spec.cmsg.signals):
        _codec_encoder(src, spec, sigs, True)
    _codec_encoder(src, spec, sigs, False)
    return src


def _codec_decoder(src: Source, spec: Any, sigs: list[Any], max_delta: int) -> None:
    src.add(0, "def decode(frame, arb):",
            f'    """{spec.name} ({spec.frame_id:#x}) from a frame of its ID."""')
    frame_checks(src, "NAME", spec.length, bool(spec.cmsg.is_fd))
    if spec.data_id is not None:
        crc_check(src, "NAME", spec.length, e2e.CRC_BYTE, spec.data_id)
        counter_check(src, "NAME", f"data[{e2e.COUNTER_BYTE}] & 0x0F", spec.frame_id, max_delta)
    else:
        src.add(1, "status, lost = OK, 0")
    raws = raw_reads(src, sigs, spec.length)
    values = {attr: f"FIXED_{attr}" for attr in spec.fixed}
    for i, f in enumerate(spec.fields):
        v = f"v{i}"
        src.add(1, f"{v} = {scaled(f.conversion, raws[i])}  # {f.signal}")
        if f.nmt:
            src.add(1, f"if {v} not in NMT:",
                    f"    return REJECT(OUT_OF_RANGE, arb, NAME, f'NMT state {{{v}}}', lost)")
        lo, hi = f.minimum - f.half_step, f.maximum + f.half_step
        if not always_within(f.conversion, sigs[i], lo, hi):
            src.add(1, f"if not {lo!r} <= {v} <= {hi!r}:",
                    f"    return REJECT(OUT_OF_RANGE, arb, NAME, f'{f.signal}={{{v}}}', lost)")
        integral = type(linear(f.conversion)).__name__ in ("IdentityConversion",
                                                            "LinearIntegerConversion")
        if f.is_int:
            values[f.attr] = v if integral else f"int({v})"
        else:
            values[f.attr] = v if is_float_valued(f.conversion) else f"float({v})"
    construct(src, 1, "m", spec.cls, values)
    construct(src, 1, "r", DecodeResult, {"status": "status", "arbitration_id": "arb",
                                          "name": "NAME", "message": "m", "lost": "lost",
                                          "detail": "''"})
    count_accepted(src, "NAME", spec.data_id is not None)
    src.add(1, "return r")
    src.add(0, "")


def _codec_encoder(src: Source, spec: Any, sigs: list[Any], enc: bool) -> None:
    """``encode(msg, timestamp)`` (``enc``) or ``quantize(msg)``: the reference's checks and
    rounding inline; anything else goes to the reference path (SLOW_*), which decides."""
    slow = "SLOW_ENCODE(msg, timestamp)" if enc else "SLOW_QUANTIZE(msg)"
    body: list[str] = []
    values = {attr: f"FIXED_{attr}" for attr in spec.fixed}
    for i, (f, sig) in enumerate(zip(spec.fields, sigs)):
        lines = _field_raw(f, sig, i, enc, slow)
        if lines is None:
            return
        body += lines
        if not enc:
            expr = scaled(f.conversion, f"r{i}")
            if expr is None:
                return
            values[f.attr] = f"x{i}" if f.is_int else (
                expr if is_float_valued(f.conversion) else f"float({expr})")
    if enc:
        src.add(0, "def encode(msg, timestamp):",
                f'    """The frame of {spec.name} ({spec.frame_id:#x})."""')
        src.add(1, *body)
        _pack(src, spec, sigs)
        src.add(1, f"return MESSAGE(timestamp=timestamp, arbitration_id={spec.frame_id}, "
                f"is_extended_id=False, dlc={spec.length}, data=data)", "")
    else:
        src.add(0, "def quantize(msg):", f'    """{spec.name} as a receiver sees it."""')
        src.add(1, *body)
        construct(src, 1, "m", spec.cls, values)
        src.add(1, "return m", "")


def _field_raw(f: Any, sig: Any, i: int, enc: bool, slow: str) -> list[str] | None:
    """Lines setting ``r<i>``, the raw value of field ``f`` of ``msg`` (as Codec._raw and, for
    ``enc``, cantools' strict checks and its bit width), or returning ``slow``."""
    x, r = f"x{i}", f"r{i}"
    out = [f"{x} = msg.{f.attr}  # {f.signal}"]
    if f.is_int:
        if type(linear(f.conversion)).__name__ != "IdentityConversion" and enc:
            return None
        lo, hi = math.ceil(f.minimum), math.floor(f.maximum)
        if enc:
            blo, bhi = bits_range(sig)
            lo, hi = max(lo, blo), min(hi, bhi)
        nmt = f" or {x} not in NMT" if f.nmt else ""
        return [*out, f"if type({x}) is not int or not {lo} <= {x} <= {hi}{nmt}:",
                f"    return {slow}", f"{r} = {x}"]
    if f.wrap:
        rounding = to_raw(f.conversion, x, r)
        if rounding is None:
            return None
        big = overflow_bound(f.conversion)  # beyond it the reference decides
        out += [f"if type({x}) is not float or not {-big!r} <= {x} <= {big!r}:",
                f"    return {slow}", *rounding, f"{r} %= {f.modulus}"]
        if f.wrap == 1:
            out += [f"if {r} > {f.modulus // 2}:", f"    {r} -= {f.modulus}"]
        if enc:  # cantools is given the scaled value of the wrapped raw value
            s, back = f"s{i}", to_raw(f.conversion, f"s{i}", r)
            expr = scaled(f.conversion, r)
            if back is None or expr is None:
                return None
            out += [f"{s} = {expr}", *_strict_range(sig, s, slow), *back]
    else:
        rounding = to_raw(f.conversion, x, r)
        if rounding is None:
            return None
        lo, hi = f.minimum - f.tolerance, f.maximum + f.tolerance
        out += [f"if type({x}) is not float or not {lo!r} <= {x} <= {hi!r}:",
                f"    return {slow}", *rounding]
    if enc:
        blo, bhi = bits_range(sig)
        out += [f"if not {blo} <= {r} <= {bhi}:", f"    return {slow}"]
    return out


def _strict_range(sig: Any, s: str, slow: str) -> list[str]:
    """cantools' strict-mode range check of a scaled value (its own tolerance)."""
    tol = abs(sig.conversion.scale) * 1e-6
    out = []
    if sig.minimum is not None:
        out += [f"if {s} < {sig.minimum - tol!r}:", f"    return {slow}"]
    if sig.maximum is not None:
        out += [f"if {s} > {sig.maximum + tol!r}:", f"    return {slow}"]
    return out


def _pack(src: Source, spec: Any, sigs: list[Any]) -> None:
    """Set ``data``: the raw values at their bits, then dphil's E2E counter and CRC
    (as :func:`dphil.canbus.e2e.protect`)."""
    terms = []
    for i, sig in enumerate(sigs):
        r = f"(r{i} & {(1 << sig.length) - 1:#x})" if sig.is_signed else f"r{i}"
        terms.append(f"{r} << {sig.start}" if sig.start else r)
    src.add(1, f"word = {' | '.join(terms) or '0'}")
    if spec.data_id is None:
        src.add(1, f"data = bytearray(word.to_bytes({spec.length}, 'little'))")
        return
    src.const("ALIVE", e2e.AliveCounter)
    crc_bits, counter_bits = 0xFF << (8 * e2e.CRC_BYTE), 0x0F << (8 * e2e.COUNTER_BYTE)
    used = 0
    for sig in sigs:
        used |= ((1 << sig.length) - 1) << sig.start
    if used & (crc_bits | counter_bits):
        keep = ((1 << (8 * spec.length)) - 1) & ~(crc_bits | counter_bits)
        src.add(1, f"word &= {keep:#x}  # the CRC byte and the counter nibble")
    src.add(1, f"counter = TX.get({spec.frame_id})", "if counter is None:",
            f"    counter = TX[{spec.frame_id}] = ALIVE()",
            f"word |= counter.next() << {8 * e2e.COUNTER_BYTE}",
            f"b = word.to_bytes({spec.length}, 'little')")
    crc_lines(src, 1, "b", spec.length, e2e.CRC_BYTE, spec.data_id)
    src.add(1, "data = bytearray(b)", f"data[{e2e.CRC_BYTE}] = crc")
