"""Hysteresis of eq. (5): exact jump vs. numerical ODE, the closed form (7), Figure 1's loop."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import quad, solve_ivp

from dphil.model import hysteresis as h


def ode_path(u0, v0, v1, xi, zeta, k, duration=1.0):
    """Integrate eq. (5) in time along a straight ramp v0 -> v1 (independent check)."""
    vdot = (v1 - v0) / duration

    def f(t, y):
        v = v0 + vdot * t
        return [h.rate(y[0], v, vdot, xi, zeta, k)]

    sol = solve_ivp(f, (0, duration), [u0], rtol=1e-11, atol=1e-12)
    return sol.y[0, -1]


@given(
    u0=st.floats(-2, 2), v0=st.floats(-1, 1), v1=st.floats(-1, 1),
    xi=st.floats(0.5, 15), zeta=st.floats(0.0, 0.5), k=st.floats(0.5, 2.0),
)
def test_jump_equals_ode_solution(u0, v0, v1, xi, zeta, k):
    assert h.jump(u0, v0, v1, xi, zeta, k) == pytest.approx(
        ode_path(u0, v0, v1, xi, zeta, k), abs=1e-7)


def test_l_term_equals_integral_form_of_eq7():
    xi, zeta, k, u0, v0 = 1.0, 0.1, 1.5, 0.3, -0.2
    for v in (-0.9, -0.5, 0.1, 0.7):
        s = math.copysign(1.0, v - v0)
        integral, _ = quad(lambda w, s=s: (zeta - k) * math.exp(xi * w * s), v0, v)
        expected = (u0 - k * v0) * math.exp(-xi * (v - v0) * s) + math.exp(-xi * v * s) * integral
        assert h.l_term(v, u0, v0, xi, zeta, k) == pytest.approx(expected, rel=1e-10, abs=1e-12)


def test_rate_independence():
    """Eq. (5) depends on the path of v, not on its speed: a jump equals any ramp."""
    assert ode_path(0.1, 0.0, 0.8, 1.0, 0.1, 1.5, duration=0.01) == pytest.approx(
        ode_path(0.1, 0.0, 0.8, 1.0, 0.1, 1.5, duration=50.0), abs=1e-8)


def test_held_input_holds_output():
    assert h.jump(0.42, 0.3, 0.3, 1.0, 0.1, 1.5) == 0.42


def test_figure1_loop_shape():
    """v = gamma sin(2.3 t), xi 12, zeta 0.105, k_p 1.5, u(0) = 0: the loop of Figure 1."""
    xi, zeta, k = 12.0, 0.105, 1.5
    t = np.linspace(0.0, 4 * 2 * math.pi / 2.3, 20001)
    gamma = 2.0
    v = gamma * np.sin(2.3 * t)
    u = h.response(v, 0.0, xi, zeta, k)
    # after the first cycle the loop is closed: one period later u repeats
    per = (len(t) - 1) // 4
    assert np.allclose(u[2 * per:3 * per], u[3 * per:4 * per], atol=1e-6)
    # far from the turning points u runs parallel to k_p v, offset by (zeta - k_p)/xi
    offset = (k - zeta) / xi
    rising = (np.gradient(v) > 0) & (np.abs(v) < 0.5) & (t > t[per])
    falling = (np.gradient(v) < 0) & (np.abs(v) < 0.5) & (t > t[per])
    assert np.allclose(u[rising] - k * v[rising], -offset, atol=1e-3)
    assert np.allclose(u[falling] - k * v[falling], offset, atol=1e-3)
    # rising branch below falling branch: the loop is traversed clockwise, enclosing area
    area = np.trapezoid(u[2 * per:3 * per + 1], v[2 * per:3 * per + 1])
    assert area < 0.0  # closed integral of u dv is minus the enclosed area
    assert abs(area) > 0.5 * 2 * offset * 2 * gamma
