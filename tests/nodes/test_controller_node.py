"""The controller node's watchdogs: degraded mode on a lost thruster, stale measurement."""

import pytest

from dphil.control.triggers import make_policies
from dphil.nodes.controller import ControllerNode
from dphil.protocol.messages import Command, PositionMeasurement, ThrusterFeedback, ThrusterStatus
from dphil.scenario import load_scenario

SC = load_scenario("paper")


def node():
    return ControllerNode(SC, make_policies("self", SC.trigger))


def feed(c, k, silent=(), status=ThrusterStatus.READY, measure=True):
    if measure:
        c.handle(PositionMeasurement(1.0, 2.0, 150.0))
    if k % 100 == 0:
        for n in range(1, 7):
            if n not in silent:
                c.handle(ThrusterFeedback(n, 0.1, 1e4, 0.0, int(status)))
    return c.step(k)


def test_lost_thruster_is_taken_out_and_back():
    c = node()
    for k in range(300):
        feed(c, k)
    assert c.enabled == [True] * 6
    sent_at = {}
    for k in range(300, 900):
        for m in feed(c, k, silent=(1,)):
            if isinstance(m, Command):
                sent_at.setdefault(m.channel, []).append(k)
    assert c.enabled[0] is False and all(c.enabled[1:])
    lost = [k for k, t in c.events if "thruster 1 lost" in t]
    assert lost and (lost[0] - 200) * SC.run.dt_s == pytest.approx(2.51, abs=0.02)
    # every channel re-sent at the re-allocation (within the same step)
    for ch in ("p2", "p3", "p4", "p5", "p6", "beta6"):
        assert lost[0] in sent_at[ch], ch
    assert c.alloc.desired([1e5, 0.0, 0.0])[0] == 0.0  # no force asked of thruster 1
    for k in range(900, 1000):
        feed(c, k)
    assert c.enabled == [True] * 6
    assert any("thruster 1 back" in t for _, t in c.events)


def test_failsafe_status_counts_as_lost():
    c = node()
    for k in range(200):
        feed(c, k, status=ThrusterStatus.READY | ThrusterStatus.FAILSAFE if k >= 100 else
             ThrusterStatus.READY)
    assert not any(c.enabled)
    assert sum('failsafe/fault status' in t for _, t in c.events) == 6


def test_stale_measurement_switches_to_dead_reckoning():
    c = node()
    for k in range(100):
        feed(c, k)
    for k in range(100, 200):
        feed(c, k, measure=False)
    assert c.stale and c.stale_steps == 90  # last fresh at step 99, stale from step 110
    feed(c, 200)
    assert not c.stale
    texts = [t for _, t in c.events]
    assert "position measurement stale: dead reckoning" in texts
    assert texts[-1] == "position measurement fresh again"


def test_ecu_reporting_stopped_is_taken_out_of_the_allocation():
    from dphil.protocol.messages import Heartbeat, NmtState

    c = node()
    for k in range(200):
        feed(c, k)
    assert all(c.enabled)
    for k in range(200, 400):
        if k % 100 == 0:
            c.handle(Heartbeat(0x13, int(NmtState.STOPPED)))  # ECU 3 says it is stopped
        feed(c, k)
    assert c.enabled == [True, True, False, True, True, True]
    assert any("thruster 3 lost (NMT state not OPERATIONAL)" in t for _, t in c.events)
    c.handle(Heartbeat(0x13, int(NmtState.OPERATIONAL)))
    feed(c, 400)
    assert all(c.enabled)


def test_trace_rows_are_every_steps_values():
    """Rows are collected and written in blocks, |W-hat| a step late: the trace still holds at
    row k what the node had after step k and its catch-up (NaN before the first
    measurement)."""
    import numpy as np

    n = 400
    c = node()
    c.start(n)
    seen = {}
    for k in range(n):
        feed(c, k, measure=k >= 5)
        c.catch_up()  # the updates to step k + 1 (the next step would do them first)
        if k >= 5:
            seen[k] = (c.observer.eta_hat, tuple(c.law.lam), c.observer.nn.norms(),
                       tuple(c.held))
    tr = c.trace
    assert np.isnan(tr["eta_hat"][:5]).all() and np.isnan(tr["w_norm"][:5]).all()
    for k, (eta_hat, lam, w_norm, held) in seen.items():
        assert tr["eta_hat"][k].tolist() == list(eta_hat), k
        assert tr["lambda_hat"][k].tolist() == list(lam), k
        assert tr["held"][k].tolist() == list(held), k
        assert np.allclose(tr["w_norm"][k], w_norm, rtol=1e-12, atol=0), k
    for key, arr in tr.items():
        assert np.isfinite(arr[5:]).all(), key


def test_trace_of_a_run_stopped_early_is_written_by_finish():
    import numpy as np

    c = node()
    c.start(1000)
    for k in range(300):
        feed(c, k)
    c.finish(1000)
    tr = c.trace
    assert np.isfinite(tr["omega"][:300]).all() and np.isnan(tr["omega"][300:]).all()
    assert np.isfinite(tr["w_norm"][:299]).all()  # the last one is known a step later


def test_a_stop_inside_the_trigger_leaves_that_steps_row_to_finish(monkeypatch):
    """A Ctrl-C raised while step k records its transmissions: finish() still writes row k,
    so the trace covers every step with a transmission (as a role's trace.npz must)."""
    import numpy as np

    c = node()
    c.start(1000)
    for k in range(50):
        feed(c, k)
    trigger = c._trigger

    def record_then_stop(k, t, sig, out):
        c.tx.append((k, "p1", 0.0))
        raise KeyboardInterrupt

    monkeypatch.setattr(c, "_trigger", record_then_stop)
    monkeypatch.setattr(c, "_wake", 0.0)
    with pytest.raises(KeyboardInterrupt):
        feed(c, 50)
    monkeypatch.setattr(c, "_trigger", trigger)
    c.finish(1000)
    rows = int(np.isfinite(c.trace["lambda_hat"]).all(axis=1).sum())
    assert max(k for k, _, _ in c.tx) == 50 and rows == 51


def test_catch_up_after_the_sends_changes_nothing():
    """A real-time driver calls catch_up() after each step's sends (in the slack); a lockstep
    driver never does (step does it first): the commands and the trace are the same, bit for
    bit, and finish() completes a step that was not caught up."""
    import numpy as np

    n = 300
    a, b = node(), node()
    a.start(n)
    b.start(n)
    sent_a, sent_b = [], []
    for k in range(n):
        sent_a.append(feed(a, k, measure=k >= 3))
        sent_b.append(feed(b, k, measure=k >= 3))
        b.catch_up()
        b.catch_up()  # twice: the second does nothing
    a.finish(n)
    b.finish(n)
    assert sent_a == sent_b and any(sent_a)
    for key in a.trace:
        assert np.array_equal(a.trace[key], b.trace[key], equal_nan=True), key
    assert not np.isnan(a.trace["eta_hat"][n - 1]).any()  # the last step, by finish()
