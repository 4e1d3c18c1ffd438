"""MappedCodec: a vendor DBC plus a TOML mapping as dphil's wire format (round trips, wrapping,
shared messages, E2E, never-raising decode, mapping errors that name the key) and one simulated
ECU against the vendor bus through the CLI."""

from __future__ import annotations

import contextlib
import copy
import json
import math
import threading
import time
import tomllib
from fractions import Fraction
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.canbus import e2e
from dphil.canbus.codec import Codec, DecodeResult, DecodeStatus, EncodeError
from dphil.canbus.mapping import MappedCodec, MappedDecodeResult, NotCarried
from dphil.config import ConfigError
from dphil.protocol.messages import (
    CHANNELS,
    THRUSTERS,
    Command,
    Heartbeat,
    NmtState,
    NodeId,
    PositionMeasurement,
    SimAck,
    SimSync,
    ThrusterFeedback,
    ThrusterStatus,
)
from tests.support.examples import examples

ROOT = Path(__file__).resolve().parents[2]
DBC = ROOT / "examples" / "realbus" / "thrusters.dbc"
MAPPING = ROOT / "examples" / "realbus" / "mapping.toml"
DB = cantools.database.load_file(str(DBC), strict=True)
TABLES = tomllib.loads(MAPPING.read_text())
PITCH_STEP = 1e-4  # 0.01 %
THRUST_STEP = 100.0  # 0.1 kN
DEG_STEP = 0.01
READY = int(ThrusterStatus.READY)


def fresh(tables: dict[str, Any] | None = None) -> MappedCodec:
    return MappedCodec(DB, TABLES if tables is None else tables, "mapping.toml")


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _roundtrip(msg: Any) -> Any:
    tx, rx = fresh(), fresh()
    res = rx.decode(tx.encode(msg))
    assert res.status is DecodeStatus.OK, res
    (out,) = [m for m in res.messages if type(m) is type(msg) and _key(m) == _key(msg)]
    assert out == tx.quantize(msg)
    return out


def _key(msg: Any) -> Any:
    return getattr(msg, "channel", None)


def _vendor(frame: can.Message) -> dict[str, Any]:
    """What the vendor's own tools see in a frame."""
    return DB.get_message_by_frame_id(frame.arbitration_id).decode(frame.data,
                                                                   decode_choices=False)


# --- the example pair ------------------------------------------------------------------------


def test_example_loads_and_maps_every_kind() -> None:
    c = MappedCodec.from_files(DBC, MAPPING)
    assert c.description.startswith("Nordvik")
    assert len(c.ids_of(Command)) == 6  # p6 and beta6 share TCU_Cmd_6
    assert c.ids_of(Command, "p6") == c.ids_of(Command, "beta6") == [0x0CFF1680]
    assert c.ids_of(ThrusterFeedback, 1) == [0x10FF2111]
    assert c.ids_of(PositionMeasurement) == [0x0CFF3030]
    assert c.ids_of(Heartbeat, int(NodeId.ECU3)) == [0x18FF4013]
    assert c.ids_of(SimSync) == c.ids_of(SimAck) == []
    assert c.channel_of(0x0CFF1680) == "p6+beta6"
    assert c.channel_of(0x10FF2111) == "fb1"
    assert c.name_of(0x0CFF3030) == "PRS_Position"
    assert c.name_of(0x123) is None and c.channel_of(0x123) is None
    assert not c.is_sim_only(0x0CFF1180)
    assert c.is_extended(0x0CFF1180) and not c.is_extended(0x123)
    assert c.arbitration_id_of(Command("beta6", 1.0)) == 0x0CFF1680


def test_command_range_of_either_codec(tmp_path) -> None:
    """The values a pitch command can carry: the DBC's [min, max], or a mapping's range."""
    assert Codec.from_dbc().command_range("p1") == (-1.0, 1.0)
    assert MappedCodec.from_files(DBC, MAPPING).command_range("p1") == (-1.0, 1.0)
    narrow = tmp_path / "narrow.toml"
    narrow.write_text(MAPPING.read_text().replace(
        'signal = "PitchSetpoint"', 'signal = "PitchSetpoint"\nrange = [-0.5, 0.5]', 1))
    assert MappedCodec.from_files(DBC, narrow).command_range("p1") == (-0.5, 0.5)


def test_accepted_ids_of_the_roles() -> None:
    from dphil.run.roles import accepted_ids

    c = fresh()
    assert accepted_ids("ecu1", c) == {0x0CFF1180, 0x18FF4080}
    assert accepted_ids("ecu6", c) == {0x0CFF1680, 0x18FF4080}
    assert accepted_ids("plant", c) == set(c.ids_of(ThrusterFeedback))
    ctrl = accepted_ids("controller", c)
    assert 0x0CFF3030 in ctrl and set(c.ids_of(ThrusterFeedback)) <= ctrl
    assert {0x18FF4011 + i for i in range(6)} <= ctrl


# --- round trips -----------------------------------------------------------------------------

pitch = st.floats(-1.0, 1.0)
angle = st.floats(-1e4, 1e4)


@given(st.sampled_from(CHANNELS[:6]), pitch)
def test_command_roundtrip(channel: str, p: float) -> None:
    out = _roundtrip(Command(channel, p))
    assert out.channel == channel and abs(out.value - p) <= PITCH_STEP / 2 + 1e-12


@given(angle)
def test_bearing_command_wraps_into_half_open_interval(b: float) -> None:
    out = _roundtrip(Command("beta6", b))
    assert -180.0 < out.value <= 180.0
    assert _angle_diff(out.value, b) <= DEG_STEP / 2 + 1e-9


@pytest.mark.parametrize(("dphil", "vendor", "back"), [
    (0.0, 0.0, 0.0), (90.0, 90.0, 90.0), (-90.0, 270.0, -90.0), (180.0, 180.0, 180.0),
    (-180.0, 180.0, 180.0), (190.0, 190.0, -170.0), (-0.004, 0.0, 0.0), (-0.006, 359.99, -0.01),
    (539.0, 179.0, 179.0), (-720.0, 0.0, 0.0),
])
def test_bearing_on_the_vendor_wire_is_0_to_360(dphil: float, vendor: float,
                                                back: float) -> None:
    c = fresh()
    frame = c.encode(Command("beta6", dphil))
    assert _vendor(frame)["AzimuthSetpoint"] == pytest.approx(vendor, abs=1e-9)
    assert c.quantize(Command("beta6", dphil)).value == pytest.approx(back, abs=1e-9)


@given(st.sampled_from(THRUSTERS), pitch, st.floats(-3.2e6, 3.2e6), angle,
       st.sampled_from([READY, READY | 4, 0, 8, 2]))
def test_feedback_roundtrip(n: int, p: float, thrust: float, b: float, status: int) -> None:
    out = _roundtrip(ThrusterFeedback(n, p, thrust, b, status))
    assert out.thruster == n and out.status == status
    assert abs(out.pitch_ratio - p) <= PITCH_STEP / 2 + 1e-12
    assert abs(out.thrust_n - thrust) <= THRUST_STEP / 2 + 1e-6
    if n == 6:
        assert -180.0 < out.bearing_deg <= 180.0
        assert _angle_diff(out.bearing_deg, b) <= DEG_STEP / 2 + 1e-9
    else:  # tunnels and mains: no azimuth signal, reported as 0
        assert out.bearing_deg == 0.0


def test_feedback_status_through_the_vendor_state() -> None:
    c = fresh()
    frame = c.encode(ThrusterFeedback(2, 0.5, 1e5, 0.0, int(ThrusterStatus.READY
                                                            | ThrusterStatus.SATURATED)))
    assert _vendor(frame)["State"] == 2  # "Limit"
    assert _vendor(frame)["ShaftRpm"] == 750  # a fixed value
    assert _vendor(frame)["Thrust"] == pytest.approx(100.0)  # kN


@given(st.floats(-8e4, 8e4), st.floats(-8e4, 8e4), angle)
def test_position_roundtrip(x: float, y: float, psi: float) -> None:
    out = _roundtrip(PositionMeasurement(x, y, psi))
    assert abs(out.x_m - x) <= 0.005 + 1e-6 and abs(out.y_m - y) <= 0.005 + 1e-6
    assert 0.0 <= out.psi_deg < 360.0
    assert _angle_diff(out.psi_deg, psi) <= DEG_STEP / 2 + 1e-9


@pytest.mark.parametrize("node", [NodeId.CONTROLLER, NodeId.PLANT,
                                  *(NodeId.ecu(n) for n in THRUSTERS)])
@pytest.mark.parametrize("state", list(NmtState))
def test_heartbeat_roundtrip(node: NodeId, state: NmtState) -> None:
    assert _roundtrip(Heartbeat(int(node), int(state))) == Heartbeat(int(node), int(state))


def test_commands_carry_the_fixed_signals() -> None:
    frame = fresh().encode(Command("p3", -0.5))
    assert frame.is_extended_id and frame.arbitration_id == 0x0CFF1380 and frame.dlc == 8
    v = _vendor(frame)
    assert v["PitchSetpoint"] == pytest.approx(-50.0)
    assert v["Mode"] == 2 and v["Enable"] == 1 and v["RpmSetpoint"] == 750


# --- shared message: p6 and beta6 in one frame -----------------------------------------------


def test_shared_message_keeps_the_other_channels_last_value() -> None:
    tx, rx = fresh(), fresh()
    f1 = tx.encode(Command("p6", 0.4))
    assert _vendor(f1)["AzimuthSetpoint"] == 0.0  # before any bearing: dphil's zero
    f2 = tx.encode(Command("beta6", -45.0))
    assert _vendor(f2)["PitchSetpoint"] == pytest.approx(40.0)
    assert tx.quantize(Command("p6", -1.0)).value == -1.0  # quantize touches no state
    f3 = tx.encode(Command("p6", -0.2))
    assert _vendor(f3)["AzimuthSetpoint"] == pytest.approx(315.0)
    results = [rx.decode(f) for f in (f1, f2, f3)]
    assert all(isinstance(r, MappedDecodeResult) and isinstance(r, DecodeResult)
               for r in results)
    assert [r.messages for r in results] == [
        (Command("p6", 0.4), Command("beta6", 0.0)),
        (Command("p6", 0.4), Command("beta6", -45.0)),
        (Command("p6", -0.2), Command("beta6", -45.0)),
    ]
    assert all(r.message == r.messages[0] for r in results)


def test_failed_encode_leaves_the_shared_state() -> None:
    c = fresh()
    c.encode(Command("p6", 0.3))
    with pytest.raises(EncodeError):
        c.encode(Command("p6", 1.5))
    assert _vendor(c.encode(Command("beta6", 10.0)))["PitchSetpoint"] == pytest.approx(30.0)


# --- E2E -------------------------------------------------------------------------------------


def test_crc_and_counter_are_dphil_e2e_profile1() -> None:
    c = fresh()
    for k in range(20):
        frame = c.encode(Command("p1", 0.1))
        data = bytes(frame.data)
        assert data[0] == e2e.e2e_crc(0x1110, data)  # byte 0: same CRC as dphil.canbus.e2e
        assert e2e.counter_of(data) == k % e2e.COUNTER_MODULUS


def test_e2e_statuses() -> None:
    tx, rx = fresh(), fresh()
    frames = [tx.encode(Command("p2", 0.1 * i)) for i in range(8)]
    assert rx.decode(frames[0]).status is DecodeStatus.OK
    assert rx.decode(frames[0]).status is DecodeStatus.REPEATED
    res = rx.decode(frames[2])
    assert res.status is DecodeStatus.OK_SOME_LOST and res.lost == 1 and res.ok
    assert rx.decode(frames[7]).status is DecodeStatus.WRONG_SEQUENCE
    bad = bytearray(frames[3].data)
    bad[3] ^= 0x10
    corrupted = can.Message(arbitration_id=frames[3].arbitration_id, is_extended_id=True,
                            data=bad)
    assert rx.decode(corrupted).status is DecodeStatus.CRC_ERROR
    rx.reset_receiver()
    assert rx.decode(frames[1]).status is DecodeStatus.OK
    counts = rx.stats.to_dict()
    assert counts["lost"] == {"TCU_Cmd_2": 1}
    assert rx.stats.rejected() == 3 and rx.stats.total() == 6


def test_counter_without_crc_and_crc_at_another_byte() -> None:
    """A second vendor layout: 11-bit IDs, counter in byte 7, CRC in byte 6, no heartbeat."""
    db = cantools.database.load_string(SMALL_DBC, strict=True)
    c = MappedCodec(db, tomllib.loads(SMALL_MAPPING), "small.toml")
    frame = c.encode(Command("p1", 0.5))
    data = bytes(frame.data)
    assert not frame.is_extended_id
    head = bytes((0x34, 0x12))
    assert data[6] == e2e.crc8_sae_j1850(head + data[:6] + data[7:])
    rx = MappedCodec(db, tomllib.loads(SMALL_MAPPING), "small.toml")
    assert rx.decode(frame).message == Command("p1", 0.5)
    fb = c.encode(ThrusterFeedback(1, 0.25, -1234.0, 77.0, 3))
    out = rx.decode(fb)
    # no pitch/bearing/status mapping beyond the signals given: defaults
    assert out.message == ThrusterFeedback(1, 0.25, -1234.0, 0.0, READY)
    assert rx.decode(fb).status is DecodeStatus.REPEATED  # counter-only E2E
    assert c.carries(Command("p1", 0.0)) and not c.carries(Heartbeat(0x11, 5))
    with pytest.raises(NotCarried, match="does not carry"):
        c.encode(Heartbeat(0x11, 5))
    with pytest.raises(EncodeError, match=r"no \[commands.p2\] table"):
        c.encode(Command("p2", 0.0))
    with pytest.raises(EncodeError, match=r"no \[position\] table"):
        c.encode(PositionMeasurement(0.0, 0.0, 0.0))


def test_signed_bearing_with_negative_scale_and_a_range() -> None:
    db = cantools.database.load_string(SMALL_DBC, strict=True)
    c = MappedCodec(db, tomllib.loads(SMALL_MAPPING), "small.toml")
    # vendor angle is clockwise-negative in [-180, 180]: scale -1
    frame = c.encode(Command("beta6", 100.0))
    assert db.decode_message(frame.arbitration_id, frame.data)["Angle"] == pytest.approx(-100.0)
    assert c.quantize(Command("beta6", -180.0)).value == 180.0
    # p1 has range [-0.8, 0.8] in the mapping
    with pytest.raises(EncodeError, match=r"outside \[-0.8, 0.8\]"):
        c.encode(Command("p1", 0.9))
    raw = db.get_message_by_name("Cmd1").encode({"Pitch": 90.0, "Angle": 0.0, "Cnt": 1,
                                                 "Crc": 0}, strict=False)
    data = bytearray(raw)
    data[6] = e2e.crc8_sae_j1850(bytes((0x34, 0x12)) + bytes(data[:6]) + bytes(data[7:]))
    res = c.decode(can.Message(arbitration_id=0x101, is_extended_id=False, data=data))
    assert res.status is DecodeStatus.OUT_OF_RANGE and "0.9" in res.detail


# --- decode never raises and sorts bad frames ------------------------------------------------

MAPPED_IDS = sorted({i for cls in (Command, ThrusterFeedback, PositionMeasurement, Heartbeat)
                     for i in fresh().ids_of(cls)})


@settings(max_examples=examples(400), deadline=None)
@given(st.sampled_from([*MAPPED_IDS, 0x123, 0x0CFF1181, 0x1FFFFFFF]), st.binary(max_size=8),
       st.booleans(), st.booleans(), st.booleans())
def test_decode_never_raises(arb: int, data: bytes, extended: bool, remote: bool,
                             error: bool) -> None:
    c = fresh()
    frame = can.Message(arbitration_id=arb, is_extended_id=extended or arb > 0x7FF, data=data,
                        is_remote_frame=remote, is_error_frame=error)
    res = c.decode(frame)
    assert isinstance(res.status, DecodeStatus)
    if res.ok:
        assert res.messages and res.message is res.messages[0]
    assert c.stats.total() == 1


@settings(max_examples=examples(200), deadline=None)
@given(st.sampled_from(MAPPED_IDS), st.binary(min_size=8, max_size=8))
def test_any_payload_with_a_valid_crc_decodes_or_is_out_of_range(arb: int, data: bytes) -> None:
    c = fresh()
    length = DB.get_message_by_frame_id(arb).length
    buf = bytearray(data[:length])
    spec = c._specs[arb]
    if spec.crc_byte is not None:
        buf[spec.crc_byte] = e2e.crc8_sae_j1850(
            bytes((spec.data_id & 0xFF, spec.data_id >> 8)) + bytes(buf[:spec.crc_byte])
            + bytes(buf[spec.crc_byte + 1:]))
    res = c.decode(can.Message(arbitration_id=arb, is_extended_id=True, data=buf))
    assert res.status in (DecodeStatus.OK, DecodeStatus.OUT_OF_RANGE,
                          DecodeStatus.WRONG_SEQUENCE), res
    for msg in res.messages:
        if isinstance(msg, Command) and msg.channel == "beta6":
            assert -180.0 < msg.value <= 180.0
        elif isinstance(msg, Command):
            assert -1.0 <= msg.value <= 1.0


@pytest.mark.parametrize(("frame", "status"), [
    (can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\0" * 8),
     DecodeStatus.UNKNOWN_ID),
    (can.Message(arbitration_id=0x18FEF100, is_extended_id=True, data=b"\0" * 8),
     DecodeStatus.UNKNOWN_ID),
    (can.Message(arbitration_id=0x0CFF1180, is_extended_id=False, data=b"\0" * 8),
     DecodeStatus.UNKNOWN_ID),  # right number, 11-bit
    (can.Message(arbitration_id=0x0CFF1180, is_extended_id=True, data=b"\0" * 7),
     DecodeStatus.BAD_LENGTH),
    (can.Message(arbitration_id=0x0CFF1180, is_extended_id=True, data=b"\0" * 8),
     DecodeStatus.CRC_ERROR),
    (can.Message(arbitration_id=0x0CFF1180, is_extended_id=True, is_remote_frame=True, dlc=8),
     DecodeStatus.WRONG_FRAME_TYPE),
    (can.Message(arbitration_id=0x0CFF1180, is_extended_id=True, is_fd=True, data=b"\0" * 8),
     DecodeStatus.WRONG_FRAME_TYPE),  # CAN FD on a classical message
    (can.Message(arbitration_id=0x18FF4011, is_extended_id=True, data=b"\x04"),
     DecodeStatus.OUT_OF_RANGE),  # NodeState 4: outside the DBC's [0, 3]
    (can.Message(arbitration_id=0x18FF4011, is_extended_id=True, data=b"\x01"),
     DecodeStatus.OK),
])
def test_bad_frames(frame: can.Message, status: DecodeStatus) -> None:
    c = fresh()
    assert c.decode(frame).status is status


def _protected(name: str, data_id: int, **signals: Any) -> can.Message:
    cmsg = DB.get_message_by_name(name)
    data = bytearray(cmsg.encode({"Checksum": 0, "AliveCnt": 0, **signals}, strict=False))
    data[0] = e2e.e2e_crc(data_id, data)
    return can.Message(arbitration_id=cmsg.frame_id, is_extended_id=True, data=data)


def test_out_of_range_values_from_the_vendor() -> None:
    c = fresh()
    # pitch 120 %: within the 16-bit signal, outside its DBC range [-100, 100]
    bad = _protected("TCU_Cmd_1", 0x1110, Mode=2, Enable=1, PitchSetpoint=120.0, RpmSetpoint=0)
    res = c.decode(bad)
    assert res.status is DecodeStatus.OUT_OF_RANGE and "PitchSetpoint" in res.detail
    assert res.message is None and res.messages == ()
    # vendor states through the status map; 5 is outside the DBC range
    fb = _protected("TCU_Fb_1", 0x2110, State=4, PitchActual=0, Thrust=0, ShaftRpm=0)
    assert c.decode(fb).message.status == int(ThrusterStatus.FAILSAFE)
    c.reset_receiver()
    fb = _protected("TCU_Fb_1", 0x2110, State=5, PitchActual=0, Thrust=0, ShaftRpm=0)
    res = c.decode(fb)
    assert res.status is DecodeStatus.OUT_OF_RANGE and "State" in res.detail


def test_encode_errors_name_message_and_signal() -> None:
    c = fresh()
    with pytest.raises(EncodeError, match=r"TCU_Cmd_1.PitchSetpoint \(commands.p1\)"):
        c.encode(Command("p1", 1.01))
    with pytest.raises(EncodeError, match="not finite"):
        c.encode(Command("beta6", math.nan))
    with pytest.raises(EncodeError, match="not a number"):
        c.encode(Command("p1", "x"))  # type: ignore[arg-type]
    with pytest.raises(EncodeError, match="outside the DBC range"):
        c.encode(ThrusterFeedback(1, 0.0, 4e6, 0.0, READY))
    with pytest.raises(EncodeError, match=r"has no entry in feedback.1.status.map"):
        c.encode(ThrusterFeedback(1, 0.0, 0.0, 0.0, int(ThrusterStatus.FAILSAFE
                                                        | ThrusterStatus.FAULT) | 16))
    with pytest.raises(NotCarried):
        c.encode(SimSync(3))
    # status bits with no exact entry: the entry with the most bits and no extra ones
    fb = c.encode(ThrusterFeedback(1, 0.0, 0.0, 0.0, int(ThrusterStatus.READY
                                                         | ThrusterStatus.FAILSAFE)))
    assert _vendor(fb)["State"] == 1  # Ready (first of the one-bit entries)


# --- mapping errors name the file, the table and the key -------------------------------------


def _edit(path: str, value: Any) -> dict[str, Any]:
    """The example mapping with ``path`` (dotted) set to ``value`` (None: deleted)."""
    tables = copy.deepcopy(TABLES)
    *parents, last = path.split(".")
    node = tables
    for p in parents:
        node = node[p]
    if value is None:
        del node[last]
    else:
        node[last] = value
    return tables


@pytest.mark.parametrize(("path", "value", "expected"), [
    ("commandz", {}, "mapping.toml: unknown key 'commandz'"),
    ("commands.p7", {"message": "TCU_Cmd_1", "signal": "PitchSetpoint"},
     "mapping.toml: commands.p7: unknown key 'p7'"),
    ("commands.p1.message", "TCU_Cmd_9", "mapping.toml: commands.p1.message: no message "
     "'TCU_Cmd_9' in the DBC"),
    ("commands.p1.signal", "PitchSetpiont", "mapping.toml: commands.p1.signal: message "
     "TCU_Cmd_1 has no signal 'PitchSetpiont'"),
    ("commands.p1.scale", "100", "mapping.toml: commands.p1.scale: expected a number"),
    ("commands.p1.scal", 1.0, "mapping.toml: commands.p1: unknown key 'scal'"),
    ("commands.p1.scale", 0.0, "mapping.toml: commands.p1: scale must not be 0"),
    ("commands.p1.scale", 0.01, "mapping.toml: commands.p1: scale 0.01"),
    ("commands.p1.scale", 0.01, "fewer than 20 steps across [-1, 1]"),
    ("commands.p1.offset", 250.0, "no pitch ratio in [-1, 1] reaches it"),
    ("commands.p1.offset", 150.0, "mapping.toml: commands.p1: dphil's zero"),
    ("commands.p1.frame_id", 0x0CFF1180, "give exactly one of message and frame_id"),
    ("commands.p1.fixed.RpmSetpoint", None, "signal TCU_Cmd_1.RpmSetpoint has no value: map "
     "it or give it in [commands.p1.fixed]"),
    ("commands.p1.fixed.Mode", "Auto", "mapping.toml: commands.p1.fixed.Mode: 'Auto' is not a "
     "value name"),
    ("commands.p1.fixed.RpmSetpoint", 3000, "commands.p1.fixed.RpmSetpoint: 3000 is outside"),
    ("commands.p1.fixed.PitchSetpoint", 1, "commands.p1.fixed.PitchSetpoint: signal "
     "TCU_Cmd_1.PitchSetpoint is mapped"),
    ("commands.beta6.range", [0.0, 90.0], "mapping.toml: commands.beta6.range: an angle wraps"),
    ("commands.beta6.signal", "PitchSetpoint", "commands.beta6.signal: "
     "TCU_Cmd_6.PitchSetpoint is already used by commands.p6"),
    ("commands.beta6.scale", 2.0, "commands.beta6: scale 2 and offset 0 give "
     "TCU_Cmd_6.AzimuthSetpoint"),
    ("commands.beta6.scale", 0.123456, "not a whole number"),
    ("feedback.7", {}, "mapping.toml: feedback.7: unknown key '7'"),
    ("feedback.1.thrust", None, "mapping.toml: feedback.1: "),
    ("feedback.1.thrust", None, "'thrust'"),
    ("feedback.1.thrust", "Thrust", "mapping.toml: feedback.1.thrust: expected a table"),
    ("feedback.1.thrust.offset", 5000.0, "feedback.1: dphil's zero"),
    ("feedback.1.status.map", {"0": [], "1": ["READDY"]},
     "mapping.toml: feedback.1.status.map.1: unknown status flag 'READDY'"),
    ("feedback.1.status.map", {"3": ["FAULT"]}, "feedback.1: dphil's zero"),
    ("feedback.1.status.map", {"x": ["READY"]}, "feedback.1.status.map: key 'x' is not an "
     "integer"),
    ("feedback.1.status.map", {"9": ["READY"]}, "feedback.1.status.map.9: 9 is outside"),
    ("feedback.1.status.scale", 2.0, "mapping.toml: feedback.1.status: unknown key 'scale'"),
    ("heartbeat.ecu9", {"message": "TCU_Alive_1"}, "heartbeat.ecu9: unknown key 'ecu9'"),
    ("heartbeat.ecu1.state.map", {"1": "RUNNING"}, "heartbeat.ecu1.state.map.1: expected an "
     "NMT state"),
    ("heartbeat.ecu1.state.map", {"0": "BOOTUP"}, "heartbeat.ecu1: dphil's zero"),
    ("position.psi.signal", "North", "position.psi.signal: PRS_Position.North is already used "
     "by position.x"),
    ("e2e.TCU_Cmd_1.data_id", None, "mapping.toml: e2e.TCU_Cmd_1: crc needs data_id"),
    ("e2e.TCU_Cmd_1.crc_kind", "crc32", "mapping.toml: e2e.TCU_Cmd_1.crc_kind: must be one of"),
    ("e2e.TCU_Cmd_1.crc", "PitchSetpoint", "e2e.TCU_Cmd_1.crc: signal "
     "TCU_Cmd_1.PitchSetpoint is already mapped"),
    ("e2e.DPC_Alive", {"counter": "NodeState"}, "e2e.DPC_Alive.counter: signal "
     "DPC_Alive.NodeState is already mapped"),
    ("e2e.TCU_Alive_9", {"counter": "X"}, "e2e.TCU_Alive_9: 'TCU_Alive_9' is not a message "
     "mapped"),
    ("e2e.TCU_Cmd_1.counter", "Enable", "mapping.toml: e2e.TCU_Cmd_1.counter: signal "
     "TCU_Cmd_1.Enable is already mapped or fixed"),
    ("description", 3, "mapping.toml: description: expected a string"),
    # issue 11 item 2: a mapping must encode its own range, and no scale may overflow
    ("commands.p1.scale", 1e308, "mapping.toml: commands.p1: its pitch ratios [-1, 1] cannot "
     "all be encoded: TCU_Cmd_1.PitchSetpoint (commands.p1): value=-1.0 outside the DBC range"),
    ("commands.p1.offset", 50.0, "commands.p1: its pitch ratios [-1, 1] cannot all be encoded: "
     "TCU_Cmd_1.PitchSetpoint (commands.p1): value=1.0 outside the DBC range, [-1.5, 0.5]"),
    ("commands.p1.scale", 1e-308, "commands.p1: scale 1e-308 and offset 0 give "
     "TCU_Cmd_1.PitchSetpoint (DBC [-100, 100], step 0.01) the dphil range [-inf, inf] in steps "
     "of 1e+306: dphil needs a finite range and step"),
    ("commands.beta6.scale", 1e308, "an angle needs a full turn of 360 deg"),
    ("commands.beta6.scale", 1e-308, "commands.beta6: scale 1e-308"),
    ("feedback.1.thrust.range", [-1e9, 1e9], "mapping.toml: feedback.1.thrust: its range "
     "[-1e+09, 1e+09] cannot all be encoded: TCU_Fb_1.Thrust (feedback.1.thrust): "
     "thrust_n=-1000000000.0 outside the DBC range"),
    ("feedback.1.pitch.scale", 1e308, "feedback.1.pitch: its pitch ratios [-1, 1]"),
    ("position.x.range", [-1e9, 1e9], "mapping.toml: position.x: its range"),
    ("commands.p1.fixed.RpmSetpoint", 1e308, "commands.p1.fixed.RpmSetpoint: 1e+308 is outside "
     "the DBC range [0, 2000]"),
])
def test_mapping_errors_name_the_key(path: str, value: Any, expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        fresh(_edit(path, value))
    assert expected in str(info.value), str(info.value)


def test_a_pitch_the_dbc_holds_in_part_needs_a_range() -> None:
    # offset 50 (%): the DBC's [-100, 100] % is [-1.5, 0.5] in pitch ratio
    c = fresh(_partial())
    assert c.quantize(Command("p1", 0.5)).value == pytest.approx(0.5)
    with pytest.raises(EncodeError, match=r"outside \[-1, 0.5\]"):
        c.encode(Command("p1", 0.6))


def _partial() -> dict[str, Any]:
    tables = _edit("commands.p1.offset", 50.0)
    tables["commands"]["p1"]["range"] = [-1.0, 0.5]
    return tables


def _refusal(old: str, new: str) -> str:
    """The ConfigError text of the vendor DBC with ``old`` replaced by ``new``."""
    text = DBC.read_text()
    assert old in text
    db = cantools.database.load_string(text.replace(old, new, 1), strict=True)
    with pytest.raises(ConfigError) as info:
        MappedCodec(db, TABLES, "mapping.toml")
    return str(info.value)


@pytest.mark.parametrize(("old", "new", "expected"), [
    ("PitchSetpoint : 16|16@1- (0.01,0)", "PitchSetpoint : 16|16@1- (0,0)",
     "mapping.toml: commands.p1.signal: signal TCU_Cmd_1.PitchSetpoint has DBC factor 0: a "
     "factor must be a finite number other than 0"),
    ("RpmSetpoint : 32|12@1+ (1,0)", "RpmSetpoint : 32|12@1+ (0,0)",
     "mapping.toml: commands.p1.fixed.RpmSetpoint: signal TCU_Cmd_1.RpmSetpoint has DBC "
     "factor 0"),
])
def test_a_vendor_dbc_signal_with_factor_0_is_refused(old: str, new: str, expected: str) -> None:
    msg = _refusal(old, new)
    assert expected in msg, msg


@pytest.mark.parametrize(("old", "new", "expected"), [
    ("PitchSetpoint : 16|16@1- (0.01,0)", "PitchSetpoint : 16|16@1- (1e-320,0)",
     "mapping.toml: commands.p1: signal TCU_Cmd_1.PitchSetpoint: its DBC range [-100, 100] "
     "with factor 1e-320 and offset 0 needs raw values that are not finite (beyond any "
     "integer; 16 signed bits hold -32768..32767)"),
    ("RpmSetpoint : 32|12@1+ (1,0)", "RpmSetpoint : 32|12@1+ (1e-320,0)",
     "mapping.toml: commands.p1.fixed.RpmSetpoint: signal TCU_Cmd_1.RpmSetpoint: its DBC range "
     "[0, 2000] with factor 1e-320"),
    ("Thrust : 32|16@1- (0.1,0)", "Thrust : 32|16@1- (1e-320,0)",
     "mapping.toml: feedback.1.thrust: signal TCU_Fb_1.Thrust: its DBC range [-3276.8, 3276.7] "
     "with factor 1e-320"),
    ("Thrust : 32|16@1- (0.1,0)", "Thrust : 32|16@1- (1e308,0)",
     "mapping.toml: feedback.1.thrust: signal TCU_Fb_1.Thrust: factor 1e+308 is coarser than "
     "its DBC range [-3276.8, 3276.7]: it holds one raw value only (0)"),
    ("PitchSetpoint : 16|16@1- (0.01,0)", "PitchSetpoint : 16|16@1- (1e308,0)",
     "mapping.toml: commands.p1: scale 100 and offset 0 give TCU_Cmd_1.PitchSetpoint (DBC "
     "[-100, 100], step 1e+308) the dphil range [0, 0]"),
])
def test_a_vendor_dbc_factor_too_small_or_too_large_is_refused(old: str, new: str,
                                                               expected: str) -> None:
    msg = _refusal(old, new)
    assert expected in msg, msg
    assert "\n" not in msg


REAL = [np.float32(0.5), np.float64(-0.25), np.int64(1), np.int8(-1), True, 0, Fraction(1, 4)]
NOT_REAL = ["0.5", None, 1j, [0.5], b"1", np.str_("1"), np.complex64(1)]


@pytest.mark.parametrize("value", REAL, ids=repr)
def test_encode_takes_any_real_number_as_its_float(value: Any) -> None:
    for compiled in (True, False):
        for build in (lambda v: Command("p1", v), lambda v: Command("beta6", v),
                      lambda v: ThrusterFeedback(6, v, v, v, READY),
                      lambda v: PositionMeasurement(v, v, v)):
            codec = MappedCodec(DB, TABLES, compiled=compiled)
            msg, as_float = build(value), build(float(value))
            assert bytes(codec.encode(msg).data) == bytes(fresh().encode(as_float).data), msg
            assert codec.quantize(msg) == fresh().quantize(as_float), msg


@pytest.mark.parametrize("value", NOT_REAL, ids=repr)
def test_encode_refuses_what_is_not_a_real_number(value: Any) -> None:
    for compiled in (True, False):
        codec = MappedCodec(DB, TABLES, compiled=compiled)
        for msg, where in ((Command("p1", value), "TCU_Cmd_1.PitchSetpoint (commands.p1): "
                                                  "value="),
                           (ThrusterFeedback(1, 0.0, value, 0.0, READY),
                            "TCU_Fb_1.Thrust (feedback.1.thrust): thrust_n="),
                           (ThrusterFeedback(1, 0.0, 0.0, 0.0, value),
                            "TCU_Fb_1.State (feedback.1.status): status=")):
            for fn in (codec.encode, codec.quantize):
                with pytest.raises(EncodeError) as info:
                    fn(msg)
                assert str(info.value).startswith(f"{where}{value!r} is not a"), info.value


@settings(max_examples=examples(200))
@given(st.sampled_from(CHANNELS), st.floats(), st.floats(), st.floats())
def test_encode_raises_only_encode_errors(channel: str, a: float, b: float, c: float) -> None:
    codec = fresh()
    for msg in (Command(channel, a), ThrusterFeedback(6, a, b, c, READY),
                PositionMeasurement(a, b, c)):
        for fn in (codec.encode, codec.quantize):
            with contextlib.suppress(EncodeError):  # any other exception fails the test
                fn(msg)


def test_e2e_signal_shape_errors() -> None:
    tables = _edit("commands.p1.fixed.Enable", None)
    tables["e2e"]["TCU_Cmd_1"]["counter"] = "Enable"
    with pytest.raises(ConfigError, match=r"e2e.TCU_Cmd_1.counter: TCU_Cmd_1.Enable has 1 bits"):
        fresh(tables)
    tables = _edit("commands.p1.fixed.RpmSetpoint", None)
    tables["e2e"]["TCU_Cmd_1"]["crc"] = "RpmSetpoint"
    tables["e2e"]["TCU_Cmd_1"]["counter"] = "AliveCnt"
    tables["commands"]["p1"]["fixed"]["Checksum"] = 0
    with pytest.raises(ConfigError, match=r"e2e.TCU_Cmd_1.crc: .* one whole byte"):
        fresh(tables)


def test_frame_id_instead_of_a_name() -> None:
    tables = _edit("commands.p1.message", None)
    tables["commands"]["p1"]["frame_id"] = 0x0CFF1180
    assert fresh(tables).ids_of(Command, "p1") == [0x0CFF1180]
    tables["commands"]["p1"]["frame_id"] = 0x0CFF1181
    with pytest.raises(ConfigError, match=r"commands.p1.frame_id: no frame ID 0xcff1181"):
        fresh(tables)


def test_from_files_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        MappedCodec.from_files(tmp_path / "no.dbc", MAPPING)
    with pytest.raises(ConfigError, match=r"mapping file .* does not exist"):
        MappedCodec.from_files(DBC, tmp_path / "no.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[commands.p1\n")
    with pytest.raises(ConfigError, match=r"bad\.toml"):
        MappedCodec.from_files(DBC, bad)
    bad_dbc = tmp_path / "bad.dbc"
    bad_dbc.write_text("BO_ nonsense\n")
    with pytest.raises(ConfigError, match=r"bad\.dbc: not a valid DBC"):
        MappedCodec.from_files(bad_dbc, MAPPING)
    ok = tmp_path / "m.toml"
    ok.write_text('[commands.p1]\nmessage = "TCU_Cmd_1"\nsignal = "PitchSetpoint"\n'
                  'scale = "100"\n')
    with pytest.raises(ConfigError, match=r"m.toml: commands.p1.scale: expected a number"):
        MappedCodec.from_files(DBC, ok)


def test_the_complete_example_in_the_docs_loads() -> None:
    text = (ROOT / "docs" / "mapping.md").read_text()
    block = text.split("## Complete example", 1)[1].split("```toml\n", 1)[1].split("```", 1)[0]
    c = MappedCodec(DB, tomllib.loads(block), "docs/mapping.md")
    assert c.channel_of(0x0CFF1680) == "p6+beta6"
    with pytest.raises(EncodeError, match=r"outside \[-0.8, 0.8\]"):
        c.encode(Command("p6", 0.9))
    fb = c.encode(ThrusterFeedback(6, 0.1, 1e4, -90.0, int(ThrusterStatus.FAULT)))
    assert _vendor(fb)["State"] == 1 and _vendor(fb)["AzimuthActual"] == pytest.approx(270.0)
    assert c.decode(fb).message == ThrusterFeedback(6, 0.1, 1e4, -90.0, READY)
    assert c.decode(c.encode(Heartbeat(int(NodeId.ECU1), int(NmtState.OPERATIONAL)))).ok
    assert not c.carries(Heartbeat(int(NodeId.PLANT), int(NmtState.OPERATIONAL)))


# --- one simulated ECU against the vendor bus, through the CLI -------------------------------


def test_ecu_role_on_the_vendor_bus(tmp_path: Path) -> None:
    """`dphil ecu --mapping` takes vendor command frames and answers with vendor feedback whose
    thrust follows the commanded pitch through the hysteresis."""
    from dphil.cli.main import main

    channel = f"mapping-e2e-{time.monotonic_ns()}"
    peer = fresh()  # the user's DP controller, as seen on the wire
    feedback: list[tuple[float, ThrusterFeedback]] = []
    heartbeats: list[Heartbeat] = []
    other: list[DecodeStatus] = []
    errors: list[BaseException] = []
    stop = threading.Event()

    def controller() -> None:
        bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        try:
            # wait for the ECU's first frame (it is on the bus), then command ahead, then astern
            t_seen = None
            deadline = time.monotonic() + 20.0
            while not stop.is_set() and time.monotonic() < deadline:
                frame = bus.recv(0.005)
                now = time.monotonic()
                if frame is not None:
                    res = peer.decode(frame)
                    if not res.ok:
                        other.append(res.status)
                    elif isinstance(res.message, ThrusterFeedback):
                        feedback.append((now, res.message))
                    elif isinstance(res.message, Heartbeat):
                        heartbeats.append(res.message)
                    if t_seen is None:
                        t_seen = now
                if t_seen is not None:
                    value = 0.7 if now - t_seen < 0.15 else -0.7
                    bus.send(peer.encode(Command("p1", value)))
        except BaseException as exc:  # surfaced in the test thread
            errors.append(exc)
        finally:
            bus.shutdown()

    thread = threading.Thread(target=controller, daemon=True)
    thread.start()
    report = tmp_path / "ecu1.json"
    try:
        rc = main(["ecu", "--thruster", "1", "--interface", "virtual", "--channel", channel,
                   "--duration", "0.5", "--dbc", str(DBC), "--mapping", str(MAPPING), "--quiet",
                   "--report-out", str(report)])
    finally:
        stop.set()
        thread.join(5.0)
    assert rc == 0 and not errors
    assert heartbeats and heartbeats[0] == Heartbeat(int(NodeId.ECU1), int(NmtState.OPERATIONAL))
    assert not other
    thrusts = [fb.thrust_n for _, fb in feedback]
    assert all(fb.thruster == 1 and fb.status & READY for _, fb in feedback)
    peak = max(thrusts)
    assert peak > 50e3  # ahead: thrust grew in the commanded direction
    assert thrusts[-1] < peak and thrusts[-1] < 0.0  # astern: it came down and reversed
    stats = json.loads(report.read_text())["decode"]
    assert stats["totals"].get("OK", 0) > 10
    assert set(stats["totals"]) <= {"OK"}  # every vendor frame passed CRC and counter checks


SMALL_DBC = """VERSION ""

NS_ :

BS_:

BU_: DPC TCU

BO_ 257 Cmd1: 8 DPC
 SG_ Pitch : 0|16@1- (0.1,0) [-100|100] "%" TCU
 SG_ Angle : 16|16@1- (0.01,0) [-180|180] "deg" TCU
 SG_ Crc : 48|8@1+ (1,0) [0|255] "" TCU
 SG_ Cnt : 56|4@1+ (1,0) [0|15] "" TCU

BO_ 385 Fb1: 4 TCU
 SG_ Cnt : 0|4@1+ (1,0) [0|15] "" DPC
 SG_ PitchPct : 8|8@1- (1,0) [-100|100] "%" DPC
 SG_ ThrustN : 16|16@1- (2,0) [-65536|65534] "N" DPC
"""

SMALL_MAPPING = """
[commands.p1]
message = "Cmd1"
signal = "Pitch"
scale = 100.0
range = [-0.8, 0.8]

[commands.beta6]
message = "Cmd1"
signal = "Angle"
scale = -1.0

[feedback.1]
frame_id = 0x181
pitch = { signal = "PitchPct", scale = 100.0 }
thrust = { signal = "ThrustN" }

[e2e.Cmd1]
counter = "Cnt"
crc = "Crc"
data_id = 0x1234

[e2e.Fb1]
counter = "Cnt"
crc_kind = "none"
"""


def test_bus_port_delivers_shared_frames_and_skips_what_the_bus_does_not_carry() -> None:
    from dphil.canbus.port import BusPort
    from dphil.protocol.node import Node

    class Sink(Node):
        def __init__(self) -> None:
            super().__init__()
            self.got: list[Any] = []

        def handle(self, msg: Any) -> None:
            self.got.append(msg)

        def step(self, k: int) -> list[Any]:
            return []

    db = cantools.database.load_string(SMALL_DBC, strict=True)
    tables = tomllib.loads(SMALL_MAPPING)
    channel = f"mapping-port-{time.monotonic_ns()}"
    tx_bus = can.Bus(interface="virtual", channel=channel)
    rx_bus = can.Bus(interface="virtual", channel=channel)
    try:
        sink = Sink()
        tx = BusPort(Sink(), tx_bus, MappedCodec(db, tables, "small.toml"))
        rx = BusPort(sink, rx_bus, MappedCodec(db, tables, "small.toml"))
        tx.send([Heartbeat(int(NodeId.CONTROLLER), int(NmtState.OPERATIONAL)),
                 Command("beta6", 30.0)], 0.0)
        assert tx.stats.sent == 1
        frame = rx_bus.recv(1.0)
        assert frame is not None
        rx.dispatch(frame)
        assert sink.got == [Command("p1", 0.0), Command("beta6", 30.0)]
    finally:
        tx_bus.shutdown()
        rx_bus.shutdown()
