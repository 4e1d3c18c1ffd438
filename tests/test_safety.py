"""Arming, limits and zero-on-exit of the controller role against a bus that reaches hardware."""


import can
import pytest

import dphil.safety
from dphil.cli.main import build_parser
from dphil.codec import Codec
from dphil.messages import Command, Heartbeat
from dphil.safety import CommandGate, SafetyLimits, reaches_hardware


def test_reaches_hardware():
    assert not reaches_hardware("virtual", "can0")
    assert not reaches_hardware("socketcan", "vcan0")
    assert reaches_hardware("socketcan", "can0")
    assert reaches_hardware("pcan", "PCAN_USBBUS1")


def test_gate_holds_back_until_armed_and_limits():
    gate = CommandGate(SafetyLimits(max_pitch=0.5, max_pitch_rate_per_s=0.1), armed=False)
    hb = Heartbeat(1, 5)
    assert gate.filter(0.0, [Command("p1", 0.9), hb]) == [hb]
    assert gate.held_back == 1
    gate.armed = True
    assert gate.filter(0.0, [Command("p1", 0.9)]) == [Command("p1", 0.5)]  # magnitude
    out = gate.filter(2.0, [Command("p1", -0.5)])
    assert out[0].value == pytest.approx(0.3)  # 0.5 - 0.1/s * 2 s
    assert gate.filter(3.0, [Command("beta6", 170.0)]) == [Command("beta6", 170.0)]
    assert {c.channel for c in gate.zero()} == {"p1", "p2", "p3", "p4", "p5", "p6"}
    assert gate.report()["clipped"] == 1 and gate.report()["rate_limited"] == 1
    with pytest.raises(ValueError):
        SafetyLimits(max_pitch=1.5)


def run_controller(argv, monkeypatch, channel):
    """Run `dphil controller` on a virtual bus that pretends to reach hardware."""
    monkeypatch.setattr(dphil.safety, "reaches_hardware", lambda i, c: True)
    listener = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    args = build_parser().parse_args(["controller", "--interface", "virtual", "--channel",
                                      channel, "--duration", "0.3", *argv])
    rc = args.func(args)
    codec = Codec.from_dbc()
    msgs = []
    while (f := listener.recv(timeout=0.0)) is not None:
        r = codec.decode(f)
        if r.ok:
            msgs.append(r.message)
    listener.shutdown()
    return rc, [m for m in msgs if isinstance(m, Command)]


def test_not_armed_sends_no_command(monkeypatch, capsys):
    rc, cmds = run_controller([], monkeypatch, "t-unarmed")
    assert rc == 0 and cmds == []
    err = capsys.readouterr().err
    assert "opened virtual channel t-unarmed" in err and "NOT ARMED" in err


def test_armed_checks_ecus_alive_first(monkeypatch, capsys):
    rc, cmds = run_controller(["--arm", "--alive-timeout", "0.2"], monkeypatch, "t-alive")
    assert rc == 1 and cmds == []
    assert "not alive" in capsys.readouterr().err


def test_armed_limits_and_zero_on_exit(monkeypatch, capsys):
    rc, cmds = run_controller(["--arm", "--no-alive-check", "--max-pitch", "0.2"], monkeypatch,
                              "t-armed")
    assert rc == 0
    pitch = [c for c in cmds if c.channel.startswith("p")]
    assert pitch and all(abs(c.value) <= 0.2 + 1e-4 for c in pitch)
    assert [c.value for c in pitch[-6:]] == [0.0] * 6  # zero pitch on exit
    assert "ARMED" in capsys.readouterr().err


