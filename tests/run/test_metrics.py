"""Table 2 and Table 3 metrics on signals with known values."""

import numpy as np
import pytest

from dphil.run import metrics


def test_errors_wrap_heading():
    eta = np.array([[9.0, 12.0, np.radians(350.0)]])
    e = metrics.errors(eta, (10.0, 10.0, 10.0))
    assert e[0].tolist() == pytest.approx([1.0, -2.0, 20.0])


def test_mae_mai_mtv_closed_form():
    t = np.linspace(0, 1, 1000, endpoint=False)
    e = np.stack([np.sin(2 * np.pi * t), np.full_like(t, -2.0), t], axis=1)
    m = metrics.mae(e)
    assert m["x_m"] == pytest.approx(2 / np.pi, rel=1e-3)
    assert m["y_m"] == 2.0 and m["psi_deg"] == pytest.approx(0.4995)
    tau = np.zeros((100, 3))
    tau[50:, 0] = 1000.0  # one step of 1000 N
    assert metrics.mai(tau)["tau_u_N"] == pytest.approx(500.0)
    assert metrics.mtv(tau)["tau_u_N"] == pytest.approx(1000.0 / 99)


def test_channel_stats():
    s = metrics.channel_stats("p3", [0.0, 1.0, 3.5, 4.0])
    assert s == {"name": "p3", "tc": 4, "tti_min_s": 0.5, "tti_max_s": 2.5,
                 "tti_mean_s": pytest.approx(4 / 3)}
    assert metrics.channel_stats("p1", [0.0])["tti_min_s"] is None


def test_station_keeping_window():
    e = np.zeros((1000, 3))
    e[:500, 0] = 100.0  # large error only in the first half
    e[500:, 0] = 3.0
    e[500:, 1] = 4.0
    sk = metrics.station_keeping(e, 0.01, 5.0)
    assert sk["rms_position_m"] == pytest.approx(5.0)
    assert sk["window_s"] == pytest.approx(5.0)
