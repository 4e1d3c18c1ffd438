"""The closed loop in one process: a shortened run, determinism, and the paper scenario's
acceptance figures (issue 2) against the periodic baseline."""

import json

import numpy as np
import pytest

from dphil.run.sim import matched_period, simulate


def strip(summary):
    s = dict(summary)
    s.pop("wall_s")
    s.pop("realtime_factor")
    return s


def test_short_run_approaches_the_set_point(paper):
    res = simulate(paper, "self", duration_s=60.0)
    eta = res.traces["plant.eta"]
    d0 = np.hypot(10.0 - eta[0, 0], 10.0 - eta[0, 1])
    d1 = np.hypot(10.0 - eta[-1, 0], 10.0 - eta[-1, 1])
    assert d1 < 0.5 * d0
    s = res.summary()
    assert s["bounded"]["finite"]
    assert {c["name"] for c in s["channels"]} == {"p1", "p2", "p3", "p4", "p5", "p6", "beta6"}


def test_same_seed_same_summary_different_seed_differs(paper):
    a = simulate(paper, "self", duration_s=20.0, seed=3)
    b = simulate(paper, "self", duration_s=20.0, seed=3)
    c = simulate(paper, "self", duration_s=20.0, seed=4)
    assert json.dumps(strip(a.summary())) == json.dumps(strip(b.summary()))
    assert a.tx == b.tx
    for key in a.traces:
        assert np.array_equal(a.traces[key], b.traces[key], equal_nan=True), key
    assert not np.array_equal(a.traces["plant.eta"], c.traces["plant.eta"])


def test_matched_period():
    assert matched_period(1400, 7, 300.0, 0.01) == pytest.approx(1.5)
    assert matched_period(10**9, 7, 300.0, 0.01) == pytest.approx(0.01)


@pytest.fixture(scope="module")
def full_runs(paper):
    return simulate(paper, "self"), simulate(paper, "periodic")


def test_paper_scenario_settles(full_runs):
    s = full_runs[0].summary()
    sk = s["metrics"]["station_keeping"]
    assert sk["window_s"] == pytest.approx(100.0)
    assert sk["rms_position_m"] < 1.0
    assert sk["rms_heading_deg"] < 2.0
    assert s["bounded"]["finite"]
    assert s["bounded"]["lambda_hat_min"] > 0.5 and s["bounded"]["lambda_hat_max"] < 5.0
    assert s["bounded"]["w_hat_norm_max"] < 1.0


def test_self_triggered_channels_and_budget(full_runs):
    st, per = (r.summary() for r in full_runs)
    for c in st["channels"]:
        assert 100 <= c["tc"] <= 400, c
        assert c["tti_min_s"] >= 0.5, c  # no Zeno behaviour
    assert all(c["tc"] == 30000 for c in per["channels"])
    assert per["total_transmissions"] >= 50 * st["total_transmissions"]
    for key in ("x_m", "y_m", "psi_deg"):
        assert st["metrics"]["mae"][key] <= 1.5 * per["metrics"]["mae"][key], key
