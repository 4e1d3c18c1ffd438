"""The ECU's quiet steps (ThrusterEcu._settle): skipping the work of a step in which nothing
can change gives the same frames, states, events and traces as doing it, whatever arrives."""

from __future__ import annotations

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from dphil.model.thrusters import ThrusterParams
from dphil.protocol.messages import Command, Heartbeat, NmtCommand, NmtState, NodeId
from dphil.scenario import ProtocolParams, WatchdogParams
from firmware_sim.ecu import ThrusterEcu, _first_step_beyond
from tests.support.examples import examples

AZIMUTH = ThrusterParams("az", "azimuth", -30.0, 0.0, 150e3, xi=1.0, zeta=0.1, k_p=1.5,
                         pitch_rate_per_s=0.5, bearing_rate_deg_s=20.0)
TUNNEL = ThrusterParams("t", "tunnel", 30.0, 0.0, 150e3, xi=1.0, zeta=0.1, k_p=1.5)

_messages = st.one_of(
    st.builds(Command, st.just("p6"), st.floats(-1.2, 1.2)),
    st.builds(Command, st.just("beta6"), st.floats(-400.0, 400.0)),
    st.builds(Command, st.just("p3"), st.floats(-1.0, 1.0)),
    st.builds(Heartbeat, st.just(int(NodeId.CONTROLLER)),
              st.sampled_from([int(s) for s in NmtState])),
    st.builds(NmtCommand, st.sampled_from([1, 2, 0x80, 0x81, 0x82, 0x55]),
              st.sampled_from([0, int(NodeId.ecu(6)), int(NodeId.ecu(3))])),
)


_HB = Heartbeat(int(NodeId.CONTROLLER), int(NmtState.OPERATIONAL))
_ALIVE = {k: [_HB] for k in range(0, 300, 10)}  # the controller's heartbeat every 0.1 s


class _Busy(ThrusterEcu):
    """The reference: every step does all its work."""

    def _settle(self, k: int) -> None:
        self._idle_until = 0


def _run(cls: type[ThrusterEcu], number: int, params: ThrusterParams,
         script: dict[int, list], n: int, outages: list[tuple[float, float]]):
    ecu = cls(number, params, ProtocolParams(feedback_period_s=0.3, heartbeat_period_s=0.2),
              0.01, WatchdogParams(controller_timeout_s=0.25, failsafe_hold_s=0.1,
                                   failsafe_ramp_per_s=2.0), outages)
    ecu.start(n)
    frames = []
    for k in range(n):
        for msg in script.get(k, []):
            ecu.handle(msg)
        frames.append(ecu.step(k))
    ecu.finish(n)  # the trace is complete after finish (a quiet step's row is written late)
    state = (ecu.p_target, ecu.p_cmd, ecu.v, ecu.u, ecu.bearing, ecu.nmt_state,
             ecu.failsafe_since, ecu.status)
    return frames, state, list(ecu.events), {k: a.tobytes() for k, a in ecu.trace.items()}


@given(st.dictionaries(st.integers(0, 299), st.lists(_messages, max_size=3), max_size=25),
       st.booleans(), st.lists(st.tuples(st.floats(0.0, 3.0), st.floats(0.01, 1.0)),
                               max_size=2))
@settings(max_examples=examples(60))
# an NMT STOP with the pitch away from zero, the controller alive: the ramp must go on
@example({**_ALIVE, 0: [Command("p3", 0.8)], 50: [_HB, NmtCommand(0x02, 0)]}, False, [])
@example({0: [Command("p3", 0.8)], 50: [NmtCommand(0x02, 0)]}, False, [])
@example({0: [Command("p6", -0.9), Command("beta6", 120.0)], 80: [NmtCommand(0x02, 0x16)]},
         True, [])
# the controller falls silent: failsafe, hold, ramp, with no traffic at all
@example({0: [Command("p3", 0.8)]}, False, [])
@example({0: [Command("p6", 0.7), Command("beta6", -170.0)]}, True, [])
# a reset: boot-up heartbeat, PRE-OPERATIONAL, then started again
@example({0: [Command("p3", 0.5)], 40: [NmtCommand(0x81, 0)], 90: [NmtCommand(0x01, 0)],
          95: [Command("p3", -0.5)]}, False, [(2.0, 0.3)])
def test_quiet_steps_change_nothing(script, azimuth, outages):
    number, params = (6, AZIMUTH) if azimuth else (3, TUNNEL)
    windows = [(t0, t0 + d) for t0, d in outages]
    assert _run(ThrusterEcu, number, params, script, 300, windows) == \
        _run(_Busy, number, params, script, 300, windows)


def test_quiet_steps_happen():
    """A held command: most steps are quiet (the point of the fast path)."""
    ecu = ThrusterEcu(3, TUNNEL, ProtocolParams(), 0.01,
                      WatchdogParams(controller_timeout_s=60.0))
    ecu.handle(Command("p3", 0.5))
    quiet = 0
    for k in range(500):
        ecu.step(k)
        quiet += k < ecu._idle_until
    assert quiet > 400


def test_first_step_beyond_is_the_watchdogs_comparison():
    for timeout, dt in ((0.25, 0.01), (1.0, 0.01), (0.3, 0.1), (0.0, 0.01), (2.5, 0.05)):
        m = _first_step_beyond(timeout, dt)
        assert m * dt > timeout and (m == 1 or (m - 1) * dt <= timeout)


@pytest.mark.parametrize("ramp_per_s", [0.2, 2.0])
def test_an_nmt_stop_ramps_to_neutral_with_no_traffic(ramp_per_s):
    """NMT STOP with the pitch at 0.8 and nothing more on the bus (the default protocol and
    watchdog periods): the quiet ECU ramps the pitch to zero as the busy one does."""
    runs = []
    for cls in (ThrusterEcu, _Busy):
        ecu = cls(3, TUNNEL, ProtocolParams(), 0.01,
                  WatchdogParams(failsafe_ramp_per_s=ramp_per_s))
        ecu.start(600)
        ecu.handle(Command("p3", 0.8))
        frames = []
        for k in range(600):
            if k == 50:
                ecu.handle(NmtCommand(0x02, 0))
            frames.append(ecu.step(k))
        runs.append((frames, list(ecu.events), ecu.trace["u_p"].tobytes()))
    assert runs[0] == runs[1]


def test_a_stop_while_the_quiet_rows_are_written_leaves_them_to_finish():
    """Ctrl-C lands inside the slice writes of the quiet rows: finish() writes them all."""
    import numpy as np

    class Interrupting(np.ndarray):
        armed = True

        def __setitem__(self, key, value):
            if Interrupting.armed and isinstance(key, slice):
                Interrupting.armed = False
                raise KeyboardInterrupt
            super().__setitem__(key, value)

    ecu = ThrusterEcu(3, TUNNEL, ProtocolParams(), 0.01, WatchdogParams(controller_timeout_s=60.0))
    ecu.start(300)
    ecu.trace["u_p"] = ecu.trace["u_p"].view(Interrupting)
    ecu.handle(Command("p3", 0.5))
    done = 0
    with pytest.raises(KeyboardInterrupt):
        for k in range(300):
            ecu.step(k)
            done = k + 1
    assert not Interrupting.armed and 0 < done < 300  # stopped in the step after a quiet run
    ecu.finish(300)
    rows = {name: np.asarray(a)[:done] for name, a in ecu.trace.items()}
    assert all(np.isfinite(a).all() for a in rows.values()), done  # every step done has its row
