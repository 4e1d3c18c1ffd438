"""The 3-DOF ship of eq. (1)-(3): kinematics, mass, linear and nonlinear damping, RK4 stepping.

State eta = [x, y, psi] (NED: x north, y east, psi clockwise from north) and nu = [u, v, r]
(surge, sway, yaw rate, body frame).  Parameters are Table 1 of the paper (the "Northern Clipper"
supply vessel of Fossen & Strand); sign conventions and the cleaned-up D_n are in
docs/paper-notes.md.  The step is plain Python on floats: a 3-DOF model is too small for numpy to
pay off, and the step runs 30,000 times per 300-s run (bench/bench_simulate.py times it alone).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dphil.config import FieldError, require

#: Upper bound of ``mass_kg``: more than the largest ship ever built (~6.6e8 kg displacement).
MAX_MASS_KG = 1e9


@dataclass(frozen=True)
class ShipParams:
    """Table 1 of the paper.  Damping values are the magnitudes printed there (see notes)."""

    length_m: float = 76.2
    mass_kg: float = 4.591e6
    x_udot: float = -0.7212e6  # added mass in surge, kg
    y_vdot: float = -3.6921e6  # added mass in sway, kg
    y_rdot: float = -1.0234e6  # added mass sway-yaw coupling, kg m
    iz_minus_nrdot: float = 3.7454e9  # I_z - N_rdot, kg m^2
    x_g_m: float = 0.0  # CG ahead of the origin; not given, taken 0 (M23 = -Y_rdot)
    x_u: float = 5.0242e4  # -X_u, N s/m
    y_v: float = 2.7229e5  # -Y_v, N s/m
    y_r: float = -4.3933e6  # -Y_r, N s
    n_v: float = -4.3821e6  # -N_v, N s
    n_r: float = 4.1894e8  # -N_r, N m s
    x_uu: float = 1.0179e3  # -X_|u|u, N s^2/m^2
    y_vv: float = 1.7860e4  # -Y_|v|v
    y_vr: float = -3.0068e5  # -Y_|v|r
    n_vv: float = -2.4684e5  # -N_|v|v
    n_vr: float = 6.5759e6  # -N_|v|r
    coriolis: bool = True  # include rigid-body and added-mass Coriolis-centripetal terms

    def __post_init__(self) -> None:
        require(self, "length_m", lambda x: x > 0.0, "must be > 0 m")
        require(self, "mass_kg", lambda x: 0.0 < x <= MAX_MASS_KG,
                f"must be > 0 and <= {MAX_MASS_KG:g} kg (the largest ship ever built displaced "
                "~6.6e8 kg)")
        require(self, ("x_udot", "y_vdot"), lambda x: abs(x) <= 1e10,
                "must be in [-1e10, 1e10] kg (added mass: at most ten times the largest ship's)")
        require(self, ("y_rdot", "iz_minus_nrdot"), lambda x: abs(x) <= 1e16,
                "must be in [-1e16, 1e16] (kg m, kg m^2; a 460-m ship's I_z is ~1e13 kg m^2)")
        self._check_mass_matrix()

    def _check_mass_matrix(self) -> None:
        """M of eq. (2) must be positive definite (else M^-1 of eq. (1) accelerates the ship
        along the force's opposite, or does not exist)."""
        m = self.mass_kg
        m11, m22, m33 = m - self.x_udot, m - self.y_vdot, self.iz_minus_nrdot
        m23 = m * self.x_g_m - self.y_rdot
        pd = "for a positive definite mass matrix M of eq. (2)"
        if not m11 > 0.0:
            raise FieldError("x_udot", self.x_udot, f"mass_kg - x_udot must be > 0 kg {pd}")
        if not m22 > 0.0:
            raise FieldError("y_vdot", self.y_vdot, f"mass_kg - y_vdot must be > 0 kg {pd}")
        if not m33 > 0.0:
            raise FieldError("iz_minus_nrdot", m33, f"must be > 0 kg m^2 {pd}")
        if not m22 * m33 - m23 * m23 > 0.0:
            raise FieldError("y_rdot", self.y_rdot,
                             f"(mass_kg - y_vdot) iz_minus_nrdot - (mass_kg x_g_m - y_rdot)^2 "
                             f"must be > 0 {pd}")

    def mass_matrix(self) -> np.ndarray:
        """M of eq. (2)."""
        m = self.mass_kg
        m23 = m * self.x_g_m - self.y_rdot
        return np.array(
            [
                [m - self.x_udot, 0.0, 0.0],
                [0.0, m - self.y_vdot, m23],
                [0.0, m23, self.iz_minus_nrdot],
            ]
        )

    def linear_damping(self) -> np.ndarray:
        """D_l of eq. (3), entries as printed in Table 1 (they are the -X_u, ... magnitudes)."""
        return np.array(
            [[self.x_u, 0.0, 0.0], [0.0, self.y_v, self.y_r], [0.0, self.n_v, self.n_r]]
        )


def rotation(psi_rad: float) -> np.ndarray:
    """R(psi) of eq. (2): body-frame velocity to NED rate of eta."""
    c, s = math.cos(psi_rad), math.sin(psi_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


Rows3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


def matrix_rows(m: np.ndarray) -> Rows3:
    """A 3 x 3 matrix as a tuple of rows of Python floats (for the per-step float maths)."""
    (a, b, c), (d, e, f), (g, h, i) = (tuple(float(x) for x in m[j]) for j in range(3))
    return (a, b, c), (d, e, f), (g, h, i)


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    a = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def water_coefficients(p: ShipParams) -> tuple[float, ...]:
    """The coefficients of :func:`water_terms`, in its order: D_l (-X_u, -Y_v, -Y_r, -N_v,
    -N_r), D_n (-X_|u|u, -Y_|v|v, -Y_|v|r, -N_|v|v, -N_|v|r), M_A (X_udot, Y_vdot, Y_rdot)."""
    dl = p.linear_damping()
    return (float(dl[0][0]), float(dl[1][1]), float(dl[1][2]), float(dl[2][1]),
            float(dl[2][2]), p.x_uu, p.y_vv, p.y_vr, p.n_vv, p.n_vr,
            p.x_udot, p.y_vdot, p.y_rdot)


def water_terms(k: Sequence[float], u: float, v: float, r: float,
                added_coriolis: bool) -> tuple[float, float, float]:
    """The hydrodynamic terms of eq. (3) at nu = (u, v, r): D_l nu + D_n(nu) nu, plus the
    added-mass Coriolis C_A(nu) nu when ``added_coriolis`` (``ShipParams.coriolis``); ``k``
    from :func:`water_coefficients`.  These act on the velocity through the water (the
    current's load, dphil.model.current); the rigid-body C_RB(nu) nu acts over ground.
    ``Ship._stage`` inlines the same expressions in the same order (its hot path);
    tests/model/test_ship.py checks that the two agree bit for bit."""
    xu, yv, yr, nv, nr, x_uu, y_vv, y_vr, n_vv, n_vr, xud, yvd, yrd = k
    fx = xu * u
    fy = yv * v + yr * r
    fn = nv * v + nr * r
    au, av = abs(u), abs(v)
    fx += x_uu * au * u
    fy += y_vv * av * v + y_vr * av * r
    fn += n_vv * av * v + n_vr * av * r
    if added_coriolis:
        fx += (yvd * v + yrd * r) * r
        fy += -xud * u * r
        fn += (xud - yvd) * u * v - yrd * u * r
    return fx, fy, fn


class Ship:
    """Integrates eq. (1) with classical RK4 at a fixed step, forces held over the step."""

    def __init__(self, params: ShipParams, eta0: tuple[float, float, float],
                 nu0: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.params = params
        self.state = [*map(float, eta0), *map(float, nu0)]
        self._minv = matrix_rows(np.linalg.inv(params.mass_matrix()))
        p = params
        # every coefficient of eq. (3) as a Python float, in the order hydrodynamic_force uses
        self._coef = (*water_coefficients(p), p.mass_kg, p.x_g_m)
        self._coriolis = p.coriolis

    @property
    def eta(self) -> tuple[float, float, float]:
        """[x (m), y (m), psi (rad)]."""
        s = self.state
        return s[0], s[1], s[2]

    @property
    def nu(self) -> tuple[float, float, float]:
        """[u (m/s), v (m/s), r (rad/s)]."""
        s = self.state
        return s[3], s[4], s[5]

    def hydrodynamic_force(self, u: float, v: float, r: float) -> tuple[float, float, float]:
        """D_l nu + D_n(nu): damping plus Coriolis-centripetal terms, eq. (3) as cleaned up."""
        f = self._stage(0.0, u, v, r, 0.0, 0.0, 0.0)
        return f[6], f[7], f[8]

    def rates(self, psi: float, u: float, v: float, r: float, tau_x: float, tau_y: float,
              tau_n: float) -> tuple[float, float, float, float, float, float]:
        """d/dt [eta, nu] of eq. (1), the state and body force ``tau`` (thrust + environment)
        as scalars (eta-dot does not depend on x, y)."""
        f = self._stage(psi, u, v, r, tau_x, tau_y, tau_n)
        return f[0], f[1], f[2], f[3], f[4], f[5]

    def _stage(self, psi: float, u: float, v: float, r: float, tau_x: float, tau_y: float,
               tau_n: float) -> tuple[float, ...]:
        """Eq. (1) with (3): d/dt [eta, nu], then D_l nu + D_n(nu) nu (9 values; one call
        per RK4 stage)."""
        xu, yv, yr, nv, nr, x_uu, y_vv, y_vr, n_vv, n_vr, xud, yvd, yrd, m, xg = self._coef
        # water_terms inlined (calling it made a stage ~9 % slower, timeit); keep them equal
        # eq. (3): linear damping D_l nu
        fx = xu * u
        fy = yv * v + yr * r
        fn = nv * v + nr * r
        # quadratic damping, dissipative for the Table 1 magnitudes
        au, av = abs(u), abs(v)
        fx += x_uu * au * u
        fy += y_vv * av * v + y_vr * av * r
        fn += n_vv * av * v + n_vr * av * r
        if self._coriolis:
            # added-mass Coriolis C_A(nu) nu (the X_udot, Y_vdot, Y_rdot terms of eq. (3))
            fx += (yvd * v + yrd * r) * r
            fy += -xud * u * r
            fn += (xud - yvd) * u * v - yrd * u * r
            # rigid-body Coriolis C_RB(nu) nu
            fx += -m * (v + xg * r) * r
            fy += m * u * r
            fn += m * xg * u * r
        c, sn = math.cos(psi), math.sin(psi)
        bx, by, bn = tau_x - fx, tau_y - fy, tau_n - fn
        (a0, a1, a2), (b0, b1, b2), (g0, g1, g2) = self._minv
        return (c * u - sn * v, sn * u + c * v, r,  # eq. (1): eta-dot = R(psi) nu
                a0 * bx + a1 * by + a2 * bn,  # M nu-dot = tau - D_l nu - D_n(nu) nu
                b0 * bx + b1 * by + b2 * bn,
                g0 * bx + g1 * by + g2 * bn,
                fx, fy, fn)

    def derivative(self, s: Sequence[float], tau: Sequence[float]) -> list[float]:
        """d/dt [eta, nu] of eq. (1) for total body force ``tau`` (thrust + environment)."""
        return list(self.rates(s[2], s[3], s[4], s[5], tau[0], tau[1], tau[2]))

    def step(self, tau: Sequence[float], dt_s: float) -> None:
        """Advance one step of ``dt_s`` with classical RK4 (4th order), ``tau`` held."""
        x, y, psi, u, v, r = self.state
        tx, ty, tn = tau
        f = self._stage
        h2 = 0.5 * dt_s
        a0, a1, a2, a3, a4, a5, _, _, _ = f(psi, u, v, r, tx, ty, tn)
        b0, b1, b2, b3, b4, b5, _, _, _ = f(psi + h2 * a2, u + h2 * a3, v + h2 * a4,
                                            r + h2 * a5, tx, ty, tn)
        c0, c1, c2, c3, c4, c5, _, _, _ = f(psi + h2 * b2, u + h2 * b3, v + h2 * b4,
                                            r + h2 * b5, tx, ty, tn)
        d0, d1, d2, d3, d4, d5, _, _, _ = f(psi + dt_s * c2, u + dt_s * c3, v + dt_s * c4,
                                            r + dt_s * c5, tx, ty, tn)
        h6 = dt_s / 6.0
        self.state = [x + h6 * (a0 + 2.0 * b0 + 2.0 * c0 + d0),
                      y + h6 * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
                      psi + h6 * (a2 + 2.0 * b2 + 2.0 * c2 + d2),
                      u + h6 * (a3 + 2.0 * b3 + 2.0 * c3 + d3),
                      v + h6 * (a4 + 2.0 * b4 + 2.0 * c4 + d4),
                      r + h6 * (a5 + 2.0 * b5 + 2.0 * c5 + d5)]
