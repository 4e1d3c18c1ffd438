"""Thrusters: configuration matrix, Remark 1's extension, eq. (9), allocation (32)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dphil.model.thrusters import (
    Allocation,
    ThrusterParams,
    azimuth_polar,
    column,
    config_matrix,
    extended_matrix,
    signed_sqrt,
)
from dphil.scenario import load_scenario

THRUSTERS = load_scenario("paper").thrusters


def test_columns_follow_the_lever_arms():
    main = ThrusterParams("m", "main", -33.0, 5.0, 1e5)
    tunnel = ThrusterParams("t", "tunnel", 30.0, 0.0, 1e5)
    assert column(main) == (1.0, 0.0, -5.0)  # starboard propeller ahead turns the bow to port
    assert column(tunnel) == (0.0, 1.0, 30.0)  # bow tunnel to starboard turns the bow to starboard
    az = ThrusterParams("a", "azimuth", 22.0, 1.0, 1e5)
    assert np.allclose(column(az, math.pi / 2), (0.0, 1.0, 22.0))


@given(st.floats(0.0, 1.0), st.floats(-math.pi, math.pi))
def test_extended_azimuth_reproduces_actual_force(u, beta):
    """Remark 1: u6 col(beta) = u6 cos(beta) col_x + u6 sin(beta) col_y."""
    ext = extended_matrix(THRUSTERS)
    actual = config_matrix(THRUSTERS, (0, 0, 0, 0, 0, beta))
    assert np.allclose(actual[:, 5] * u, ext[:, 5] * u * math.cos(beta)
                       + ext[:, 6] * u * math.sin(beta), atol=1e-9)


@given(st.floats(-5, 5), st.floats(-5, 5))
def test_azimuth_polar_is_eq9(ux, uy):
    mag, beta = azimuth_polar(ux, uy)
    assert -math.pi < beta <= math.pi
    assert mag >= 0.0
    assert mag * math.cos(beta) == pytest.approx(ux, abs=1e-9)
    assert mag * math.sin(beta) == pytest.approx(uy, abs=1e-9)


def test_azimuth_polar_bearing_180_not_minus_180():
    assert azimuth_polar(-1.0, -0.0)[1] == math.pi


@given(st.floats(-1, 1))
def test_signed_sqrt_inverts_v_p(p):
    assert signed_sqrt(abs(p) * p) == pytest.approx(p, abs=1e-12)


@given(st.floats(-3e5, 3e5), st.floats(-3e5, 3e5), st.floats(-5e6, 5e6))
def test_allocation_reproduces_tau(x, y, n):
    alloc = Allocation(THRUSTERS)
    tau = np.array([x, y, n])
    assert np.allclose(alloc.b @ alloc.desired(tau), tau, rtol=1e-9, atol=1e-3)


def test_allocation_without_a_thruster_still_reproduces_tau():
    alloc = Allocation(THRUSTERS, enabled=(False, True, True, True, True, True))
    tau = np.array([1e5, -5e4, 2e6])
    w = alloc.desired(tau)
    assert w[0] == 0.0
    assert np.allclose(alloc.b @ w, tau, rtol=1e-9)


def test_allocation_is_least_norm_in_pitch_units():
    alloc = Allocation(THRUSTERS)
    tau = np.array([1e5, 2e5, 1e6])
    w = alloc.desired(tau)
    # any other solution w + null-space vector is longer
    null = np.linalg.svd(alloc.b)[2][3:]
    for z in null:
        assert np.linalg.norm(w + 0.1 * z) > np.linalg.norm(w)


def test_bad_thruster_kind_is_rejected():
    with pytest.raises(ValueError, match="kind"):
        ThrusterParams("x", "sail", 0, 0, 1.0)  # type: ignore[arg-type]
