"""Backlash-like hysteresis of eq. (5) and its solution (6)-(7), as pure functions.

Eq. (5), du/dt = xi |dv/dt| (k_p v - u) + zeta dv/dt, is rate-independent: written in v it is
du = xi |dv| (k_p v - u) + zeta dv, a linear ODE in v along any monotone path.  So a held
command that *jumps* from v0 to v1 (as a self-triggered command does) moves u exactly by the
closed form below, whatever the jump's duration; and a rate-limited ramp is the same formula over
each sub-step.
"""

from __future__ import annotations

import math

import numpy as np


def rate(u: float, v: float, v_dot: float, xi: float, zeta: float, k_p: float) -> float:
    """du/dt of eq. (5)."""
    return xi * abs(v_dot) * (k_p * v - u) + zeta * v_dot


def l_term(v: float, u0: float, v0: float, xi: float, zeta: float, k_p: float) -> float:
    """l(v_p) of eq. (7) for a monotone path from (v0, u0) to v, in closed form."""
    dv = v - v0
    if dv == 0.0:
        return u0 - k_p * v0
    s = 1.0 if dv > 0.0 else -1.0
    decay = math.exp(-xi * abs(dv))  # e^{-xi (v - v0) sgn(vdot)}
    return (u0 - k_p * v0) * decay + (zeta - k_p) / (xi * s) * (1.0 - decay)  # eq. (7)


def jump(u0: float, v0: float, v1: float, xi: float, zeta: float, k_p: float) -> float:
    """u after v moves monotonically from v0 to v1, starting at u0: eq. (6) u = k_p v + l(v)."""
    return k_p * v1 + l_term(v1, u0, v0, xi, zeta, k_p)  # eq. (6)


def response(v: np.ndarray, u0: float, xi: float, zeta: float, k_p: float) -> np.ndarray:
    """u along a sampled input v (piecewise-linear between samples), exact per segment."""
    u = np.empty_like(v, dtype=float)
    u[0] = u0
    for i in range(1, len(v)):
        u[i] = jump(u[i - 1], float(v[i - 1]), float(v[i]), xi, zeta, k_p)
    return u
