"""Codec: DBC validity, round trips within half a step, never-raising typed decode."""

from __future__ import annotations

import sys
from fractions import Fraction

import can
import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.canbus import e2e
from dphil.canbus.codec import Codec, DecodeStatus, EncodeError
from dphil.errors import DbcError
from dphil.protocol.messages import (
    CHANNELS,
    Command,
    Heartbeat,
    NmtState,
    NodeId,
    PositionMeasurement,
    SimAck,
    SimSync,
    ThrusterFeedback,
)
from dphil.resources import dbc_path
from tests.support.examples import examples

CODEC = Codec.from_dbc()
PITCH_STEP = 1 / 32767
DEG_STEP = 0.01


def fresh() -> Codec:
    return Codec(CODEC.db)


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _roundtrip(msg):
    tx, rx = fresh(), fresh()
    res = rx.decode(tx.encode(msg))
    assert res.status is DecodeStatus.OK, res
    assert res.message == tx.quantize(msg)
    return res.message


# --- the DBC ---------------------------------------------------------------------------------


def test_dbc_loads_strict_and_dumps(monkeypatch, capsys) -> None:
    path = dbc_path()
    assert path.name == "dphil.dbc"
    db = cantools.database.load_file(str(path), strict=True)
    monkeypatch.setattr(sys, "argv", ["cantools", "dump", str(path)])  # `cantools dump`, here
    cantools._main()  # (an error would be SystemExit)
    out = capsys.readouterr().out
    for msg in db.messages:
        assert msg.name in out
        assert msg.comment, f"{msg.name} has no CM_ comment"
        assert msg.length <= 8 and not msg.is_extended_frame


def test_id_table_and_channels() -> None:
    ids = {CODEC.channel_of(i): i for i in range(0x800) if CODEC.channel_of(i)}
    assert [ids[c] for c in CHANNELS] == list(range(0x101, 0x108))
    assert ids["sync"] < min(ids[c] for c in CHANNELS) < ids["pos"] < ids["fb1"]
    assert max(ids[f"fb{i}"] for i in range(1, 7)) < ids["ack_controller"] < ids["hb_controller"]
    for node in NodeId:
        assert ids[f"hb_{node.name.lower()}"] == 0x700 + node
        assert CODEC.is_sim_only(ids[f"ack_{node.name.lower()}"])
    assert CODEC.is_sim_only(ids["sync"]) and not CODEC.is_sim_only(ids["p1"])
    assert CODEC.channel_of(0x7FF) is None


def test_e2e_fields_in_frame() -> None:
    frame = fresh().encode(Command("p3", 0.25))
    assert frame.arbitration_id == 0x103 and frame.dlc == 4
    assert e2e.crc_ok(0xD103, frame.data)
    assert e2e.counter_of(frame.data) == 0


# --- encode / decode round trips -------------------------------------------------------------

pitch = st.floats(-1.0, 1.0)
angle = st.floats(-1e4, 1e4)


@given(st.sampled_from(CHANNELS[:6]), pitch)
def test_pitch_roundtrip(channel: str, value: float) -> None:
    got = _roundtrip(Command(channel, value))
    assert abs(got.value - value) <= PITCH_STEP / 2 + 1e-12


@given(angle)
def test_bearing_roundtrip(value: float) -> None:
    got = _roundtrip(Command("beta6", value))
    assert -180.0 < got.value <= 180.0
    assert _angle_diff(got.value, value) <= DEG_STEP / 2 + 1e-9


@given(
    st.integers(1, 6),
    pitch,
    st.floats(-1.0e6, 1.0e6),
    angle,
    st.integers(0, 15),
)
def test_feedback_roundtrip(thruster: int, p: float, thrust: float, b: float, status: int) -> None:
    got = _roundtrip(ThrusterFeedback(thruster, p, thrust, b, status))
    assert got.thruster == thruster and got.status == status
    assert abs(got.pitch_ratio - p) <= PITCH_STEP / 2 + 1e-12
    assert abs(got.thrust_n - thrust) <= 16.0 + 1e-6
    assert _angle_diff(got.bearing_deg, b) <= DEG_STEP / 2 + 1e-9


@given(st.floats(-1310.72, 1310.71), st.floats(-1310.72, 1310.71), angle)
def test_position_roundtrip(x: float, y: float, psi: float) -> None:
    got = _roundtrip(PositionMeasurement(x, y, psi))
    assert abs(got.x_m - x) <= 0.005 + 1e-9 and abs(got.y_m - y) <= 0.005 + 1e-9
    assert 0.0 <= got.psi_deg < 360.0
    assert _angle_diff(got.psi_deg, psi) <= DEG_STEP / 2 + 1e-9


@given(st.integers(0, 2**32 - 1), st.sampled_from(list(NodeId)), st.sampled_from(list(NmtState)))
def test_sim_and_heartbeat_roundtrip(step: int, node: NodeId, state: NmtState) -> None:
    assert _roundtrip(SimSync(step)) == SimSync(step)
    assert _roundtrip(SimAck(node, step)) == SimAck(int(node), step)
    assert _roundtrip(Heartbeat(node, state)) == Heartbeat(int(node), int(state))


any_msg = st.one_of(
    st.builds(Command, st.sampled_from(CHANNELS[:6]), pitch),
    st.builds(Command, st.just("beta6"), angle),
    st.builds(
        ThrusterFeedback, st.integers(1, 6), pitch, st.floats(-1e6, 1e6), angle, st.integers(0, 15)
    ),
    st.builds(PositionMeasurement, st.floats(-1000, 1000), st.floats(-1000, 1000), angle),
    st.builds(SimSync, st.integers(0, 2**32 - 1)),
)


@given(any_msg)
def test_quantize_equals_decode_encode_and_is_idempotent(msg) -> None:
    tx, rx = fresh(), fresh()
    q = tx.quantize(msg)
    assert rx.decode(tx.encode(msg)).message == q
    assert tx.quantize(q) == q


@pytest.mark.parametrize(
    "msg",
    [
        Command("p1", 1.0001),
        Command("p2", float("nan")),
        Command("beta6", float("inf")),
        Command("p7", 0.0),
        ThrusterFeedback(1, 0.0, 1.1e6, 0.0, 0),
        ThrusterFeedback(1, 0.0, 0.0, 0.0, 16),
        ThrusterFeedback(7, 0.0, 0.0, 0.0, 0),
        PositionMeasurement(1400.0, 0.0, 0.0),
        SimSync(2**32),
        SimSync(-1),
        SimAck(0x33, 1),
        Heartbeat(NodeId.PLANT, 0x42),
    ],
)
def test_encode_rejects_clearly(msg) -> None:
    codec = fresh()
    with pytest.raises(EncodeError):
        codec.encode(msg)
    with pytest.raises(ValueError):
        codec.quantize(msg)


def test_counter_advances_only_on_success() -> None:
    codec = fresh()
    assert e2e.counter_of(codec.encode(Command("p1", 0.0)).data) == 0
    with pytest.raises(EncodeError):
        codec.encode(Command("p1", 2.0))
    assert e2e.counter_of(codec.encode(Command("p1", 0.0)).data) == 1
    assert e2e.counter_of(codec.encode(Command("p2", 0.0)).data) == 0  # per message


# --- receiver classification -----------------------------------------------------------------


def test_receiver_statuses_and_stats() -> None:
    tx, rx = fresh(), fresh()
    frames = [tx.encode(Command("p1", 0.1 * i)) for i in range(10)]
    assert rx.decode(frames[0]).status is DecodeStatus.OK
    rep = rx.decode(frames[0])
    assert rep.status is DecodeStatus.REPEATED and not rep.ok and rep.message is None
    lost = rx.decode(frames[3])
    assert lost.status is DecodeStatus.OK_SOME_LOST and lost.ok and lost.lost == 2
    assert rx.decode(frames[9]).status is DecodeStatus.WRONG_SEQUENCE
    bad = can.Message(arbitration_id=0x101, data=bytes(frames[4].data), is_extended_id=False)
    bad.data[2] ^= 0x01
    assert rx.decode(bad).status is DecodeStatus.CRC_ERROR
    assert rx.decode(
        can.Message(arbitration_id=0x101, data=b"\x00", is_extended_id=False)
    ).status is (DecodeStatus.BAD_LENGTH)
    assert rx.decode(can.Message(arbitration_id=0x555, data=b"", is_extended_id=False)).status is (
        DecodeStatus.UNKNOWN_ID
    )
    assert rx.decode(can.Message(arbitration_id=0x101, is_extended_id=True, data=b"")).status is (
        DecodeStatus.UNKNOWN_ID
    )
    assert rx.decode(can.Message(is_error_frame=True)).status is DecodeStatus.DECODE_ERROR
    d = rx.stats.to_dict()
    assert d["messages"]["Cmd_p1"] == {
        "BAD_LENGTH": 1,
        "CRC_ERROR": 1,
        "OK": 1,
        "OK_SOME_LOST": 1,
        "REPEATED": 1,
        "WRONG_SEQUENCE": 1,
    }
    assert d["lost"] == {"Cmd_p1": 2}
    assert rx.stats.rejected() == 7


def _protected(arb_id: int, data_id: int, payload: bytes) -> can.Message:
    frame = e2e.protect(data_id, bytearray(payload), 0)
    return can.Message(arbitration_id=arb_id, data=frame, is_extended_id=False)


def test_out_of_range_values_not_applied() -> None:
    rx = fresh()
    # pitch raw -32768 = -1.00003: representable in 16 bits but outside [-1, 1]
    res = rx.decode(_protected(0x101, 0xD101, b"\0\0\x00\x80"))
    assert res.status is DecodeStatus.OUT_OF_RANGE and res.message is None
    # heading raw 0xFFFF = 655.35 deg
    res = rx.decode(_protected(0x120, 0xD120, b"\0\0\0\0\0\0\xff\xff"))
    assert res.status is DecodeStatus.OUT_OF_RANGE
    res = rx.decode(can.Message(arbitration_id=0x701, data=b"\x42", is_extended_id=False))
    assert res.status is DecodeStatus.OUT_OF_RANGE


def test_remote_frame_rejected() -> None:
    res = fresh().decode(
        can.Message(arbitration_id=0x101, is_remote_frame=True, dlc=4, is_extended_id=False)
    )
    assert res.status is DecodeStatus.WRONG_FRAME_TYPE and not res.ok
    assert res.detail == "remote frame"


def test_fd_frame_on_a_classical_command_rejected_and_counted() -> None:
    tx, rx = Codec.from_dbc(), fresh()
    good = tx.encode(Command("p1", 0.5))
    fd = can.Message(arbitration_id=good.arbitration_id, data=good.data, is_fd=True,
                     is_extended_id=False)
    res = rx.decode(fd)
    assert res.status is DecodeStatus.WRONG_FRAME_TYPE and not res.ok
    assert "CAN FD" in (res.detail or "")
    assert rx.stats.rejected() == 1
    assert rx.decode(good).ok  # the same payload as a classical frame is applied


@settings(max_examples=examples(400), deadline=None)
@given(
    st.sampled_from(
        [
            *range(0x100, 0x108),
            0x010,
            0x120,
            *range(0x181, 0x187),
            0x681,
            0x696,
            0x701,
            0x716,
            0x000,
            0x7FF,
        ]
    ),
    st.binary(max_size=64),
    st.booleans(),
    st.booleans(),
    st.booleans(),
)
def test_decoder_never_raises(arb_id: int, data: bytes, ext: bool, rtr: bool, fd: bool) -> None:
    rx = fresh()
    msg = can.Message(
        arbitration_id=arb_id,
        data=data,
        is_extended_id=ext,
        is_remote_frame=rtr,
        is_fd=fd,
        check=False,
    )
    for _ in range(2):
        res = rx.decode(msg)
        assert isinstance(res.status, DecodeStatus)
        assert res.ok == (res.message is not None)


def test_decoder_survives_garbage_objects() -> None:
    rx = fresh()
    msg = can.Message(arbitration_id=0x101, data=b"1234", is_extended_id=False)
    msg.data = None  # type: ignore[assignment]
    assert rx.decode(msg).status in (DecodeStatus.BAD_LENGTH, DecodeStatus.DECODE_ERROR)
    assert rx.decode(object()).status is DecodeStatus.DECODE_ERROR  # type: ignore[arg-type]


def test_bad_dbc_path_named(tmp_path) -> None:
    bad = tmp_path / "bad.dbc"
    bad.write_text("this is not a dbc")
    with pytest.raises(ValueError, match=r"bad\.dbc"):
        Codec.from_dbc(bad)


# --- a DBC cantools loads but dphil cannot use: refused when the codec is built -----------------


def _edited(tmp_path, message: str, old: str, new: str):
    """dphil.dbc with ``old`` replaced by ``new`` in the first signal line of ``message``
    that holds it."""
    lines = dbc_path().read_text().splitlines(keepends=True)
    start = next(i for i, line in enumerate(lines) if line.startswith("BO_ ") and
                 line.split()[2] == f"{message}:")
    i = next(i for i in range(start + 1, len(lines)) if old in lines[i])
    lines[i] = lines[i].replace(old, new)
    path = tmp_path / "edited.dbc"
    path.write_text("".join(lines))
    return path


@pytest.mark.parametrize(("message", "old", "new", "expected"), [
    ("Fb_thruster1", "(3.051850947599719e-05,0)", "(0,0)",
     "Fb_thruster1.PitchRatio: factor 0: a factor must be a finite number other than 0"),
    ("Cmd_p1", "(3.051850947599719e-05,0)", "(0,0)", "Cmd_p1.PitchRatio: factor 0"),
    ("Cmd_p1", "AliveCounter : 8|4@1+ (1,0)", "AliveCounter : 8|4@1+ (0,0)",
     "Cmd_p1.AliveCounter: factor 0"),
    ("Fb_thruster1", "16|16@1-", "16|4@1-", "Fb_thruster1.PitchRatio: range [-1|1] with factor "
     "3.05185e-05 and offset 0 needs raw values -32767..32767, but 4 signed bits hold -8..7"),
    ("Fb_thruster1", "(32,0)", "(0.5,0)", "Fb_thruster1.Thrust: range [-1e+06|1e+06] with "
     "factor 0.5 and offset 0 needs raw values -2000000..2000000, but 16 signed bits"),
    ("Fb_thruster1", "12|4@1+", "12|3@1+", "Fb_thruster1.Status: range [0|15] with factor 1 "
     "and offset 0 needs raw values 0..15, but 3 unsigned bits hold 0..7"),
    ("Fb_thruster1", "Status : 12|4@1+ (1,0)", "Status : 12|4@1+ (2,0)",
     "Fb_thruster1.Status: scaling (2,0): an integer signal must be (1,0)"),
    ("Cmd_p1", "[-1|1]", "[-0.5|0.5]", "Cmd_p1.PitchRatio: range [-0.5|0.5] does not hold "
     "dphil's pitch ratios [-1, 1]"),
    ("Fb_thruster1", "[-1|1]", "[0|0]", "Fb_thruster1.PitchRatio: no range ([0|0] in the DBC)"),
    ("Fb_thruster1", "[-1|1]", "[1|-1]", "the minimum exceeds the maximum"),
    ("Fb_thruster1", "PitchRatio", "Pitch", "Fb_thruster1: no signal PitchRatio (signals: "),
    ("Cmd_beta6", "(0.01,0)", "(0.7,0)", "Cmd_beta6.Bearing: factor 0.7: an angle needs a "
     "positive factor that divides 360 deg into a whole number of steps"),
    ("Cmd_beta6", "(0.01,0)", "(-0.01,0)", "Cmd_beta6.Bearing: factor -0.01: an angle needs"),
    ("Cmd_beta6", "(0.01,0)", "(720,0)", "Cmd_beta6.Bearing: factor 720"),
    ("Cmd_beta6", "[-179.99|180]", "[-90|90]", "Cmd_beta6.Bearing: dphil wraps the angle into "
     "[-179.99, 180] deg (raw -17999..18000), but the signal's range is [-90|90]"),
    ("Pos_measurement", "48|16@1+", "48|15@1+", "Pos_measurement.Psi: range [0|359.99]"),
    ("Nmt_command", "[0|255]", "[0|100]", "Nmt_command.Command: range [0|100] does not hold "
     "dphil's NMT command specifiers [1, 130]"),
    # factors so small that the range is no finite raw value, or coarser than the range
    ("Cmd_p1", "(3.051850947599719e-05,0)", "(1e-320,0)", "Cmd_p1.PitchRatio: range [-1|1] "
     "with factor 1e-320 and offset 0 needs raw values that are not finite (beyond any "
     "integer), but 16 signed bits hold -32768..32767"),
    ("Fb_thruster1", "(32,0)", "(1e-320,0)", "Fb_thruster1.Thrust: range [-1e+06|1e+06] with "
     "factor 1e-320 and offset 0 needs raw values that are not finite"),
    ("Fb_thruster1", "(32,0)", "(1e-300,0)", "Fb_thruster1.Thrust: range [-1e+06|1e+06] with "
     "factor 1e-300 and offset 0 needs raw values -1e+306..1e+306, but 16 signed bits hold"),
    ("Cmd_beta6", "(0.01,0)", "(1e-320,0)", "Cmd_beta6.Bearing: range [-179.99|180] with "
     "factor 1e-320 and offset 0 needs raw values that are not finite"),
    ("Cmd_p1", "(3.051850947599719e-05,0)", "(1e308,0)", "Cmd_p1.PitchRatio: factor 1e+308 "
     "gives fewer than 20 steps across dphil's pitch ratios [-1, 1]"),
    ("Cmd_p1", "(3.051850947599719e-05,0)", "(0.2,0)", "Cmd_p1.PitchRatio: factor 0.2 "
     "gives fewer than 20 steps"),
    ("Fb_thruster1", "(32,0)", "(1e308,0)", "Fb_thruster1.Thrust: factor 1e+308 is coarser "
     "than the range [-1e+06|1e+06]: it holds one raw value only (0)"),
    ("Pos_measurement", "X : 12|18@1- (0.01,0)", "X : 12|18@1- (1e308,0)",
     "Pos_measurement.X: factor 1e+308 is coarser than the range"),
    ("Pos_measurement", "Psi : 48|16@1+ (0.01,0)", "Psi : 48|16@1+ (1e308,0)",
     "Pos_measurement.Psi: factor 1e+308: an angle needs a positive factor that divides"),
    ("Cmd_beta6", "(0.01,0)", "(1.5,0)", "Cmd_beta6.Bearing: factor 1.5: a turn of 360 deg is "
     "240 steps; dphil needs at least 360 (steps of at most 1 deg)"),
])
def test_dbc_a_codec_cannot_use_is_refused_naming_file_message_and_signal(
        tmp_path, message: str, old: str, new: str, expected: str) -> None:
    path = _edited(tmp_path, message, old, new)
    cantools.database.load_file(str(path), strict=True)  # cantools takes it
    for compiled in (True, False):
        with pytest.raises(DbcError) as info:
            Codec.from_dbc(path, compiled=compiled)
        text = str(info.value)
        assert text.startswith(f"{path}: ") and expected in text, text
        assert "\n" not in text


def test_a_huge_angle_is_an_encode_error_not_an_overflow() -> None:
    for compiled in (True, False):
        codec = Codec(CODEC.db, compiled=compiled)
        for msg in (Command("beta6", 1e307), PositionMeasurement(0.0, 0.0, -1e308),
                    ThrusterFeedback(1, 0.0, 0.0, 1.7e308, 1)):
            with pytest.raises(EncodeError, match="is too large to wrap"):
                codec.encode(msg)
            with pytest.raises(EncodeError, match="is too large to wrap"):
                codec.quantize(msg)
        # large but wrappable: wrapped, as any angle
        assert codec.quantize(Command("beta6", 1e300)).value == pytest.approx(
            Codec(CODEC.db, compiled=not compiled).quantize(Command("beta6", 1e300)).value)


# --- what encode takes: any real number (numpy scalars, int, bool) as a float -----------------

REAL = [np.float32(0.5), np.float64(-0.25), np.int64(1), np.int8(-1), np.float16(0.125), True,
        False, 1, 0, Fraction(1, 4), np.float32(-0.75)]
NOT_REAL = ["0.5", None, 1j, [0.5], b"1", np.str_("1"), np.complex64(1), {0.5}]
FLOAT_MESSAGES = [lambda v: Command("p1", v), lambda v: Command("beta6", v),
                  lambda v: ThrusterFeedback(2, v, v, v, 1),
                  lambda v: PositionMeasurement(v, v, v)]


@pytest.mark.parametrize("value", REAL, ids=repr)
def test_encode_takes_any_real_number_as_its_float(value) -> None:
    for compiled in (True, False):
        for build in FLOAT_MESSAGES:
            codec, plain = Codec(CODEC.db, compiled=compiled), Codec(CODEC.db)
            msg, as_float = build(value), build(float(value))
            assert bytes(codec.encode(msg).data) == bytes(plain.encode(as_float).data), msg
            assert codec.quantize(msg) == plain.quantize(as_float), msg


@pytest.mark.parametrize("value", [np.int64(5), np.int16(5), np.float32(5.0), 5.0, 5],
                         ids=repr)
def test_an_integer_field_takes_any_integral_number(value) -> None:
    for compiled in (True, False):
        codec = Codec(CODEC.db, compiled=compiled)
        hb = Heartbeat(int(NodeId.PLANT), value)
        assert codec.quantize(hb) == Heartbeat(int(NodeId.PLANT), 5)
        assert bytes(codec.encode(hb).data) == bytes(Codec(CODEC.db).encode(
            Heartbeat(int(NodeId.PLANT), 5)).data)


@pytest.mark.parametrize("value", NOT_REAL, ids=repr)
def test_encode_refuses_what_is_not_a_real_number_with_an_encode_error(value) -> None:
    for compiled in (True, False):
        codec = Codec(CODEC.db, compiled=compiled)
        for msg, where in ((Command("p1", value), "Cmd_p1.PitchRatio: value="),
                           (Command("beta6", value), "Cmd_beta6.Bearing: value="),
                           (ThrusterFeedback(1, 0.0, value, 0.0, 1), "Fb_thruster1.Thrust: "
                                                                     "thrust_n="),
                           (PositionMeasurement(0.0, 0.0, value), "Pos_measurement.Psi: "
                                                                 "psi_deg="),
                           (Heartbeat(int(NodeId.PLANT), value), "Hb_plant.State: state=")):
            for fn in (codec.encode, codec.quantize):
                with pytest.raises(EncodeError) as info:
                    fn(msg)
                assert str(info.value).startswith(f"{where}{value!r} is not a"), info.value
