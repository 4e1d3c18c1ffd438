"""Thruster ECU (firmware_sim): holds p_s, hysteresis per jump, limits, feedback policy."""

import math

import pytest

from dphil.model import hysteresis
from dphil.model.thrusters import ThrusterParams
from dphil.protocol.messages import (
    Command,
    Heartbeat,
    NmtState,
    ThrusterFeedback,
    ThrusterStatus,
)
from dphil.scenario import ProtocolParams, WatchdogParams
from firmware_sim.ecu import ThrusterEcu

PARAMS = ThrusterParams("t", "tunnel", 30.0, 0.0, 150e3, xi=1.0, zeta=0.1, k_p=1.5)


def feedback(out):
    return [m for m in out if isinstance(m, ThrusterFeedback)]


def test_jump_applies_closed_form_and_holds():
    ecu = ThrusterEcu(3, PARAMS, ProtocolParams(), 0.01)
    ecu.step(0)
    ecu.handle(Command("p3", 0.5))
    ecu.handle(Command("p2", -1.0))  # another thruster's channel: ignored
    out = ecu.step(1)
    u = hysteresis.jump(0.0, 0.0, 0.25, 1.0, 0.1, 1.5)
    assert ecu.u == pytest.approx(u)
    assert feedback(out)[0].thrust_n == pytest.approx(150e3 * u)
    assert feedback(out)[0].pitch_ratio == pytest.approx(math.sqrt(u))
    for k in range(2, 50):  # held command: output does not move, no new feedback
        assert not feedback(ecu.step(k))
    assert ecu.u == pytest.approx(u)


def test_periodic_feedback_and_heartbeat():
    ecu = ThrusterEcu(3, PARAMS, ProtocolParams(feedback_period_s=0.5), 0.01)
    fb_steps = [k for k in range(200) if feedback(ecu.step(k))]
    assert fb_steps == [0, 50, 100, 150]
    hb = [m for m in ThrusterEcu(3, PARAMS, ProtocolParams(), 0.01).step(0)
          if isinstance(m, Heartbeat)]
    assert hb and hb[0].node == 0x13


def test_pitch_rate_limit_reaches_same_state_as_a_jump():
    """Rate-independence of eq. (5): a rate-limited ramp ends where the jump ends."""
    slow = ThrusterParams("t", "tunnel", 30.0, 0.0, 150e3, pitch_rate_per_s=0.1)
    ecu = ThrusterEcu(3, slow, ProtocolParams(), 0.01, WatchdogParams(controller_timeout_s=60))
    ecu.handle(Command("p3", 0.6))
    ecu.step(0)
    assert ecu.p_cmd == pytest.approx(0.001)
    for k in range(1, 700):
        ecu.step(k)
    assert ecu.p_cmd == pytest.approx(0.6)
    assert ecu.u == pytest.approx(hysteresis.jump(0.0, 0.0, 0.36, 1.0, 0.1, 1.5), abs=1e-9)


def test_saturation_and_bearing():
    az = ThrusterParams("a", "azimuth", 22.0, 0.0, 150e3, bearing_rate_deg_s=10.0)
    ecu = ThrusterEcu(6, az, ProtocolParams(), 0.01, WatchdogParams(controller_timeout_s=60))
    ecu.handle(Command("p6", 1.0))
    ecu.handle(Command("beta6", 90.0))
    out = ecu.step(0)
    fb = feedback(out)[0]
    assert abs(fb.thrust_n) <= 150e3
    assert math.degrees(ecu.bearing) == pytest.approx(0.1)  # 10 deg/s slew
    for k in range(1, 1000):
        ecu.step(k)
    assert math.degrees(ecu.bearing) == pytest.approx(90.0)


def test_failsafe_hold_then_ramp_to_zero_then_recover():
    wd = WatchdogParams(controller_timeout_s=0.5, failsafe_hold_s=1.0, failsafe_ramp_per_s=0.5)
    ecu = ThrusterEcu(3, PARAMS, ProtocolParams(), 0.01, wd)
    ecu.handle(Command("p3", 0.6))
    ecu.step(0)
    assert ecu.thrust_n > 10e3  # the thruster pushes
    statuses = {}
    for k in range(1, 500):
        if k < 20:
            ecu.handle(Heartbeat(0x01, 5))  # controller alive for the first 0.2 s
        fb = feedback(ecu.step(k))
        if fb:
            statuses[k] = fb[0].status
    # silent from step 20: failsafe once 0.5 s have passed
    assert ecu.failsafe_since is not None and 70 <= ecu.failsafe_since <= 72
    assert statuses[ecu.failsafe_since] & ThrusterStatus.FAILSAFE
    # hold for 1 s, then 0.6 at 0.5/s takes 1.2 s: zero by ~3 s after the silence began
    assert ecu.p_target == 0.0
    assert ecu.p_cmd == 0.0
    assert ecu.thrust_n == 0.0  # the thruster itself, not only the command
    texts = [t for _, t in ecu.events]
    assert texts[0].startswith("controller lost") and "ramped to zero" in texts[1]
    ecu.handle(Heartbeat(0x01, 5))
    fb = feedback(ecu.step(500))
    assert ecu.failsafe_since is None and not fb[0].status & ThrusterStatus.FAILSAFE
    assert "failsafe left" in ecu.events[-1][1]


def test_commands_keep_the_watchdog_quiet():
    wd = WatchdogParams(controller_timeout_s=0.5)
    ecu = ThrusterEcu(1, PARAMS, ProtocolParams(), 0.01, wd)
    for k in range(500):
        if k % 40 == 0:
            ecu.handle(Command("p1", 0.1))
        ecu.step(k)
    assert ecu.failsafe_since is None and ecu.events == []


@pytest.mark.parametrize("state", [NmtState.STOPPED, NmtState.PRE_OPERATIONAL])
def test_controller_not_operational_drives_the_ecu_to_failsafe(state):
    wd = WatchdogParams()
    ecu = ThrusterEcu(1, PARAMS, ProtocolParams(), 0.01, wd)
    ecu.handle(Command("p1", 0.5))
    ecu.step(0)
    p_before = ecu.p_target
    k_fail = None
    for k in range(1, round((wd.controller_timeout_s + 1.0) / 0.01)):
        if k % 100 == 0:  # heartbeats keep coming, but say the controller is not operational
            ecu.handle(Heartbeat(0x01, int(state)))
            ecu.handle(Command("p1", -0.9))  # and a command it must not apply
        ecu.step(k)
        if ecu.failsafe_since is not None and k_fail is None:
            k_fail = k
    assert k_fail is not None and k_fail * 0.01 <= wd.controller_timeout_s + 0.02
    assert ecu.p_target == p_before  # the command of a stopped controller was not applied
    assert any("controller NMT state" in text for _, text in ecu.events)


def test_controller_operational_again_leaves_failsafe():
    ecu = ThrusterEcu(1, PARAMS, ProtocolParams(), 0.01)
    for k in range(400):
        if k % 100 == 0:
            ecu.handle(Heartbeat(0x01, int(NmtState.STOPPED)))
        ecu.step(k)
    assert ecu.failsafe_since is not None
    ecu.handle(Heartbeat(0x01, int(NmtState.OPERATIONAL)))
    ecu.step(400)
    assert ecu.failsafe_since is None
