"""Arming, limits and zero-on-exit of every role against a bus that reaches hardware."""

import itertools
import json
import os
import signal
import threading
import time

import can
import pytest

import dphil.nodes.safety
from dphil.canbus.codec import Codec
from dphil.cli.main import build_parser
from dphil.nodes.safety import CommandGate, SafetyLimits, reaches_hardware
from dphil.protocol.messages import Command, Heartbeat, PositionMeasurement


def test_reaches_hardware():
    assert not reaches_hardware("virtual", "can0")
    assert not reaches_hardware("socketcan", "vcan0")
    assert reaches_hardware("socketcan", "can0")
    assert reaches_hardware("pcan", "PCAN_USBBUS1")


def test_gate_holds_back_until_armed():
    gate = CommandGate(SafetyLimits(), armed=False)
    hb = Heartbeat(1, 5)
    assert gate.filter(0.0, [Command("p1", 0.9), hb]) == [hb]
    assert gate.held_back == 1


def test_gate_clips_to_the_wire_range_where_it_is_narrower():
    """A mapping's ``range`` narrower than --max-pitch: the command is clipped to it (it
    ended the armed run with an EncodeError at the first command beyond it: review)."""
    gate = CommandGate(SafetyLimits(max_pitch=0.8), armed=True,
                       bounds={"p1": (-0.5, 0.5), "p2": (-1.0, 0.3)})
    out = gate.filter(0.0, [Command("p1", -0.9), Command("p2", 0.9), Command("p2", -0.95),
                            Command("p3", 0.9)])
    assert [c.value for c in out] == [-0.5, 0.3, -0.8, 0.8] and gate.clipped == 4


def test_gate_clips_magnitude_and_replaces_non_finite_by_zero():
    gate = CommandGate(SafetyLimits(max_pitch=0.5), armed=True)
    assert gate.filter(0.0, [Command("p1", 0.9)]) == [Command("p1", 0.5)]
    assert gate.filter(0.1, [Command("p2", float("nan"))]) == [Command("p2", 0.0)]
    assert gate.filter(0.2, [Command("beta6", 170.0)]) == [Command("beta6", 170.0)]
    assert gate.report()["clipped"] == 1 and gate.report()["non_finite"] == 1
    assert {c.channel for c in gate.zero()} == {"p1", "p2", "p3", "p4", "p5", "p6"}
    with pytest.raises(ValueError):
        SafetyLimits(max_pitch=1.5)


def test_rate_limit_starts_from_zero_and_ramps_to_the_target():
    gate = CommandGate(SafetyLimits(max_pitch=0.5, max_pitch_rate_per_s=0.1), armed=True)
    assert gate.filter(0.0, [Command("p1", 0.9)]) == [Command("p1", 0.0)]  # no jump at start
    sent = [(0.0, 0.0)]
    for k in range(1, 700):
        t = k * 0.01
        for c in gate.filter(t, gate.ramp(t)):
            sent.append((t, c.value))
    assert sent[-1][1] == pytest.approx(0.5)  # reached the (clipped) target...
    assert sent[-1][0] == pytest.approx(5.0, abs=0.11)  # ...at 0.1 per second
    for (t0, v0), (t1, v1) in itertools.pairwise(sent):
        assert abs(v1 - v0) <= 0.1 * (t1 - t0) + 1e-9  # no step larger than the limit
    assert gate.ramp(8.0) == []  # nothing left to ramp


def test_hil_refuses_a_bus_that_reaches_thrusters(tmp_path, capsys):
    from dphil.cli.main import main

    (tmp_path / "summary.json").write_text('{"an earlier run": true}')
    assert main(["hil", "--interface", "socketcan", "--channel", "can0", "--out",
                 str(tmp_path)]) == 2
    assert "can reach real thrusters" in capsys.readouterr().err
    assert (tmp_path / "summary.json").exists()  # refused before the earlier outputs go


def run_controller(argv, monkeypatch, channel, duration="0.3"):
    """Run `dphil controller` on a virtual bus that pretends to reach hardware."""
    monkeypatch.setattr(dphil.nodes.safety, "reaches_hardware", lambda i, c: True)
    listener = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    plant = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()

    def measurements() -> None:  # a stand-in plant: the ship at rest at the start point
        enc = Codec.from_dbc()
        while not stop.is_set():
            plant.send(enc.encode(PositionMeasurement(0.0, 0.0, 156.0)))
            time.sleep(0.01)

    th = threading.Thread(target=measurements, daemon=True)
    th.start()
    args = build_parser().parse_args(["controller", "--interface", "virtual", "--channel",
                                      channel, "--duration", duration, *argv])
    try:
        rc = args.func(args)
    finally:
        stop.set()
        th.join(2)
        plant.shutdown()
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
    rc, cmds = run_controller(["--arm", "--no-alive-check", "--max-pitch", "0.2",
                               "--max-pitch-rate", "0.5"], monkeypatch, "t-armed", "0.8")
    assert rc == 0
    pitch = [c for c in cmds if c.channel.startswith("p")]
    assert pitch and all(abs(c.value) <= 0.2 + 1e-4 for c in pitch)
    p1 = [c.value for c in pitch if c.channel == "p1"]
    assert len(p1) > 3  # the rate limit ramps with intermediate commands
    assert [c.value for c in pitch[-18:]] == [0.0] * 18  # zero pitch on exit, three times
    assert "ARMED" in capsys.readouterr().err


def test_a_signal_as_the_stop_begins_still_zeroes_pitch(monkeypatch, capsys):
    """A Ctrl-C handled as the stop begins (the run over, in the first call of the stop):
    its KeyboardInterrupt skipped the zero-pitch sequence (review); now the stop has begun
    before any call, and the signal is only counted."""
    from dphil.run.signals import StopSignals

    real = StopSignals.stopping

    def stopping(self):
        signal.raise_signal(signal.SIGINT)  # the handler runs here, on the first call
        real(self)

    monkeypatch.setattr(StopSignals, "stopping", stopping)
    rc, cmds = run_controller(["--arm", "--no-alive-check"], monkeypatch, "t-race", "0.5")
    assert rc == 0 and "Traceback" not in capsys.readouterr().err
    pitch = [c for c in cmds if c.channel.startswith("p")]
    assert any(c.value != 0.0 for c in pitch)  # it was commanding
    assert [c.value for c in pitch[-18:]] == [0.0] * 18  # zero pitch, three times


def test_a_terminal_gone_does_not_cut_the_stop_short(monkeypatch):
    """After a SIGHUP the terminal gives EIO (a `| tee` that ended, EPIPE): a line the stop
    sequence writes to stderr must not skip the zero pitch or the bus shutdown (review)."""
    import errno
    import sys

    class Gone:
        def write(self, text):
            raise OSError(errno.EIO, "Input/output error")

        def flush(self):
            raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(sys, "stderr", Gone())
    rc, cmds = run_controller(["--arm", "--no-alive-check"], monkeypatch, "t-gone", "0.5")
    assert rc == 0
    pitch = [c for c in cmds if c.channel.startswith("p")]
    assert any(c.value != 0.0 for c in pitch)
    assert [c.value for c in pitch[-18:]] == [0.0] * 18  # zero pitch, three times


def frames_of_role(cmd, monkeypatch, channel, duration="0.3", extra=()):
    """Run role command ``cmd`` (e.g. ["ecu", "--thruster", "1"]) on a virtual bus that
    pretends to reach hardware; every frame that appeared on the bus, of any kind."""
    monkeypatch.setattr(dphil.nodes.safety, "reaches_hardware", lambda i, c: True)
    listener = can.Bus(interface="virtual", channel=channel)
    args = build_parser().parse_args([*cmd, "--interface", "virtual", "--channel", channel,
                                      "--duration", duration, *extra])
    try:
        rc = args.func(args)
    finally:
        frames = []
        while (f := listener.recv(timeout=0.0)) is not None:
            frames.append(f)
        listener.shutdown()
    return rc, frames


@pytest.mark.parametrize("cmd", [["controller"], ["plant"], ["ecu", "--thruster", "3"]])
def test_unarmed_role_sends_no_frame_of_any_kind(cmd, monkeypatch, tmp_path, capsys):
    report = tmp_path / "r.json"
    rc, frames = frames_of_role(cmd, monkeypatch, f"t-silent-{cmd[0]}",
                                extra=["--quiet", "--report-out", str(report)])
    assert rc == 0
    assert frames == []  # no heartbeat, no measurement, no feedback, no command
    held = json.loads(report.read_text())["listen_only"]
    assert held["held_back"] > 0  # the node did try: counted, not sent
    assert "NOT ARMED" in capsys.readouterr().err  # said even with --quiet


@pytest.mark.parametrize("cmd", [["plant"], ["ecu", "--thruster", "1"]])
def test_armed_simulated_role_transmits(cmd, monkeypatch):
    rc, frames = frames_of_role(cmd, monkeypatch, f"t-armed-{cmd[0]}", extra=["--arm"])
    assert rc == 0 and frames


@pytest.mark.parametrize("cmd", [["controller", "--arm"], ["plant", "--arm"],
                                 ["ecu", "--thruster", "2"]])
def test_lockstep_refused_on_hardware_for_every_role(cmd, monkeypatch, capsys):
    rc, frames = frames_of_role(cmd, monkeypatch, f"t-lockstep-{cmd[0]}",
                                extra=["--mode", "lockstep", "--timeout", "0.2"])
    assert rc == 2 and frames == []
    assert "lockstep" in capsys.readouterr().err


@pytest.mark.parametrize("flag,value", [("--max-pitch-rate", "nan"), ("--max-pitch-rate", "-1"),
                                        ("--max-pitch-rate", "inf"), ("--max-pitch", "2"),
                                        ("--max-pitch", "nan")])
def test_bad_limits_refused_before_the_bus_opens(flag, value, monkeypatch, capsys):
    rc, frames = frames_of_role(["controller", "--arm", flag, value], monkeypatch, "t-limits")
    assert rc == 2 and frames == []
    err = capsys.readouterr().err
    assert flag in err and "opened" not in err


def test_later_signals_never_interrupt_the_stop_sequence():
    from dphil.run.signals import StopSignals

    sig = StopSignals()
    assert sig.install()
    try:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)  # the handler runs here
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGINT):  # a second Ctrl-C, a kill
            os.kill(os.getpid(), s)
        time.sleep(0.05)
        assert sig.received == 4
    finally:
        sig.restore()


def test_a_stop_signal_swallowed_by_a_finaliser_still_stops_the_run(capsys):
    """Ctrl-C whose KeyboardInterrupt lands in a __del__ (as in a weakref callback the garbage
    collector runs): Python would print "Exception ignored" and go on; it is delivered again."""
    from dphil.run.signals import StopSignals

    class Finalised:
        def __del__(self) -> None:
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(100_000):  # the handler runs in here, where raising is ignored
                pass

    sig = StopSignals()
    assert sig.install()
    try:
        with pytest.raises(KeyboardInterrupt):
            obj = Finalised()
            del obj
            time.sleep(1.0)  # the signal again: it raises here
        assert sig.received == 1 and sig.first == signal.SIGINT
        os.kill(os.getpid(), signal.SIGTERM)  # later signals are still only counted
        time.sleep(0.05)
        assert sig.received == 2
    finally:
        sig.restore()
    assert "Exception ignored" not in capsys.readouterr().err


def test_a_signal_to_send_again_is_dropped_once_stopping_or_restored():
    import sys

    from dphil.run.signals import REDELIVER_S, StopSignals

    before_hook, before_int = sys.unraisablehook, signal.getsignal(signal.SIGINT)
    for end in ("stopping", "restore"):
        sig = StopSignals()
        assert sig.install() and sig.install()  # a second install changes nothing
        sig.first, sig._raised = signal.SIGINT, True  # as after a KeyboardInterrupt swallowed
        sig._on_unraisable(type("U", (), {"exc_type": KeyboardInterrupt})())
        getattr(sig, end)()
        time.sleep(10 * REDELIVER_S)  # no KeyboardInterrupt here: the timer was cancelled
        sig.restore()
        sig.restore()
    assert sys.unraisablehook is before_hook and signal.getsignal(signal.SIGINT) is before_int


@pytest.mark.parametrize("state,alive", [("STOPPED", False), ("PRE_OPERATIONAL", False),
                                         ("OPERATIONAL", True)])
def test_alive_check_counts_only_operational_ecus(state, alive, monkeypatch, capsys):
    from dphil.protocol.messages import NmtState

    channel = f"t-nmt-{state}"
    peer = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()

    def heartbeats() -> None:  # six ECUs alive on the bus, in the given NMT state
        enc = Codec.from_dbc()
        while not stop.is_set():
            for n in range(1, 7):
                peer.send(enc.encode(Heartbeat(0x10 + n, int(NmtState[state]))))
            time.sleep(0.05)

    th = threading.Thread(target=heartbeats, daemon=True)
    th.start()
    try:
        rc, frames = frames_of_role(["controller", "--arm", "--alive-timeout", "0.4"],
                                    monkeypatch, channel, duration="0.2")
    finally:
        stop.set()
        th.join(2)
        peer.shutdown()
    codec = Codec.from_dbc()
    commands = [f for f in frames if isinstance(codec.decode(f).message, Command)]
    if alive:
        assert rc == 0 and commands
    else:
        assert rc == 1 and commands == []
        assert "not alive" in capsys.readouterr().err


def test_fault_injection_refused_on_hardware(monkeypatch, capsys):
    rc, frames = frames_of_role(["controller", "--arm", "--no-alive-check", "--set",
                                 'faults.specs=["drop:controller:1"]'], monkeypatch, "t-faults")
    assert rc == 2 and frames == []
    assert "fault injection" in capsys.readouterr().err


@pytest.mark.parametrize("flag,value", [("--timeout", "nan"), ("--timeout", "-1"),
                                        ("--start-at", "nan"), ("--start-at", "1e20"),
                                        ("--alive-timeout", "inf"),
                                        # periodic with a NaN period held its first command
                                        # for the whole run (review)
                                        ("--period", "nan"), ("--period", "-1"),
                                        ("--period", "0.001"), ("--report-out", "/tmp")])
def test_bad_timing_flags_refused_before_the_bus_opens(flag, value, monkeypatch, capsys):
    periodic = ["--trigger", "periodic"] if flag == "--period" else []
    rc, frames = frames_of_role(["controller", "--arm", *periodic, flag, value], monkeypatch,
                                "t-timing")
    assert rc == 2 and frames == []
    err = capsys.readouterr().err
    assert flag in err and "opened" not in err


def test_unarmed_done_line_says_held_back(monkeypatch, capsys):
    rc, frames = frames_of_role(["plant"], monkeypatch, "t-held")
    assert rc == 0 and frames == []
    err = capsys.readouterr().err
    assert "done: 0 frames sent" in err and "held back (listen-only)" in err
