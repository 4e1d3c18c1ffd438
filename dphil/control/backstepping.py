"""Adaptive backstepping with dynamic surface control: eq. (16)-(21), (31)-(33).

Step 1 (kinematics): virtual law alpha_1 (16) and the first-order DSC filter (17).
Step 2 (kinetics): the force law alpha_2 (21), pseudo-inverse allocation with the adaptive
lambda-hat (32)-(33), and the pitch ratio (31).  Gains are in SI units (the paper's are not
dimensionally consistent); how they map to eq. (39) is in docs/paper-notes.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dphil.config import FieldError, require
from dphil.model.ship import matrix_rows, wrap_pi
from dphil.model.thrusters import Allocation


@dataclass(frozen=True)
class ControllerParams:
    """Design parameters of eq. (16)-(21), (33) in SI units."""

    k_eta: tuple[float, float, float] = (0.05, 0.05, 0.05)  # k_eta of eq. (16), 1/s
    chi1: tuple[float, float, float] = (2.0, 2.0, 2.0)  # chi_1 of eq. (17), s (paper: 0.01)
    k_v: tuple[float, float, float] = (0.2, 0.2, 0.2)  # k_v of eq. (21), 1/s (times M)
    k_c_per_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)  # R^T eta_e term of (21), /M, 1/s^2
    gamma: tuple[float, ...] = (0.8, 0.8, 0.2, 0.2, 0.3, 0.3, 0.2)  # Gamma_i of eq. (33)
    sigma: tuple[float, ...] = (10.8, 10.8, 14.0, 12.2, 6.3, 4.2, 10.5)  # sigma_i of eq. (33)
    lambda0: float = 1.0  # lambda-hat_i(0): nominal 1/g_pi in units of 1/kappa_i
    lambda_v_ref_mps: float = 0.1  # velocity that normalises the adaptation signal of (33)
    max_speed_mps: float = 0.0  # optional limit on |alpha_1| (0 = none, as the paper)

    def __post_init__(self) -> None:
        for name in ("gamma", "sigma"):
            if len(getattr(self, name)) != 7:
                raise FieldError(name, getattr(self, name),
                                 "gamma and sigma need 7 values (one per equivalent thruster)")
        require(self, "chi1", lambda x: x > 0.0, "time constants must be > 0 s")
        require(self, ("k_eta", "k_v", "k_c_per_s2", "gamma", "sigma"), lambda x: x >= 0.0,
                "every value must be >= 0 (a negative gain destabilises the law)")
        require(self, ("lambda0", "max_speed_mps"), lambda x: x >= 0.0,
                "must be >= 0 (max_speed_mps: 0 = no limit)")
        require(self, "lambda_v_ref_mps", lambda x: 1e-6 <= x <= 1e3,
                "must be in [1e-06, 1000] m/s (a ship's velocity scale; it divides)")
        require(self, "k_c_per_s2", lambda x: x <= 1e6, "every value must be in [0, 1e6] 1/s^2")

    def euler_step_limit(self) -> tuple[float, str]:
        """The step (s) at and above which the explicit Euler step of the lambda-hat law (33)
        grows without bound, dt >= 2 / (gamma_i sigma_i), and the gains that set it (for
        validating a run's dt; no maths here)."""
        best = (math.inf, "")
        for i, (g, s) in enumerate(zip(self.gamma, self.sigma)):
            if g * s > 0.0 and 2.0 / (g * s) < best[0]:
                best = (2.0 / (g * s), f"controller.gamma[{i}] = {g:g}, controller.sigma[{i}] = "
                                       f"{s:g} (eq. (33))")
        return best


class Backstepping:
    """The control law proper; holds beta_1 (DSC state) and lambda-hat.

    Plain Python floats (3-vectors and the 7 lambda-hat as tuples): at this size they are
    several times faster than numpy in CPython.
    """

    def __init__(self, p: ControllerParams, mass: np.ndarray, allocation: Allocation,
                 eta_d: Sequence[float], eta0: Sequence[float]) -> None:
        self.p = p
        self.mass = mass
        self.alloc = allocation
        self.eta_d: tuple[float, float, float] = (float(eta_d[0]), float(eta_d[1]),
                                                  float(eta_d[2]))
        self.k_eta = tuple(float(x) for x in p.k_eta)
        self.k_v = tuple(float(x) for x in p.k_v)
        self.k_c = mass @ np.diag(p.k_c_per_s2)
        self._m = matrix_rows(mass)
        self._k_c = matrix_rows(self.k_c)
        self._use_k_c = any(x != 0.0 for x in p.k_c_per_s2)  # adding 0.0 changes nothing
        self.chi1 = tuple(float(x) for x in p.chi1)
        self._vmax = p.max_speed_mps
        self.lam: tuple[float, ...] = (float(p.lambda0),) * allocation.q  # lambda-hat_i
        self.lam0 = self.lam
        self.gamma = tuple(float(x) for x in p.gamma)
        self.sigma = tuple(float(x) for x in p.sigma)
        eta0 = (float(eta0[0]), float(eta0[1]), float(eta0[2]))
        self.beta1 = self.alpha1(eta0, None)  # beta_1(0) = alpha_1(0)
        self._bt_scale = tuple(float(x) for x in
                               1.0 / (allocation.kappa_ext * p.lambda_v_ref_mps))
        # per equivalent thruster i, the constants of eq. (33): lambda-hat_i(0), Gamma_i,
        # sigma_i, column i of B (for (B^T v_e)_i) and 1 / (kappa_i v_ref)
        self._adapt = tuple(zip(self.lam0, self.gamma, self.sigma, allocation.b_columns,
                                self._bt_scale))
        self._decay_dt = math.nan
        self._decay = (1.0, 1.0, 1.0)  # exp(-dt / chi_1) for the last dt

    def error(self, eta: Sequence[float]) -> tuple[float, float, float]:
        """eta_e = eta_d - eta, heading wrapped to (-pi, pi]."""
        d = self.eta_d
        return d[0] - eta[0], d[1] - eta[1], wrap_pi(d[2] - eta[2])

    def alpha1(self, eta: Sequence[float],
               cs: tuple[float, float] | None) -> tuple[float, float, float]:
        """Virtual law (16): alpha_1 = R^T(psi) k_eta eta_e (optionally speed-limited);
        ``cs`` = (cos psi, sin psi) of R(psi), computed from eta if None."""
        if cs is None:
            cs = (math.cos(eta[2]), math.sin(eta[2]))
        return self._alpha1(self.error(eta), cs[0], cs[1])

    def _alpha1(self, e: tuple[float, float, float], c: float,
                s: float) -> tuple[float, float, float]:
        kx, ky, kp = self.k_eta
        gx, gy = kx * e[0], ky * e[1]
        ax, ay, ap = c * gx + s * gy, -s * gx + c * gy, kp * e[2]  # eq. (16)
        vmax = self._vmax
        if vmax > 0.0:
            sp = math.hypot(ax, ay)
            if sp > vmax:
                ax *= vmax / sp
                ay *= vmax / sp
        return ax, ay, ap

    def step(self, eta: Sequence[float], cs: tuple[float, float], nu_hat: Sequence[float],
             f_nn: Sequence[float], dt_s: float
             ) -> tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, ...]]:
        """One control step: returns (alpha_2, v_e, omega_p) and advances beta_1, lambda-hat.
        ``cs`` = (cos psi, sin psi) of R(psi) at the measured heading."""
        c, s = cs
        e = self.error(eta)
        a1x, a1y, a1p = self._alpha1(e, c, s)
        b1x, b1y, b1p = self.beta1
        chx, chy, chp = self.chi1
        # eq. (17): chi_1 beta_1-dot + beta_1 = alpha_1
        bdx, bdy, bdp = (a1x - b1x) / chx, (a1y - b1y) / chy, (a1p - b1p) / chp
        v_e = (b1x - nu_hat[0], b1y - nu_hat[1], b1p - nu_hat[2])  # v_e = beta_1 - v-hat
        kvx, kvy, kvp = self.k_v
        gx, gy, gp = kvx * v_e[0] + bdx, kvy * v_e[1] + bdy, kvp * v_e[2] + bdp
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = self._m
        # eq. (21): alpha_2 = M (k_v v_e + beta_1-dot) + W^T S + R^T(psi) K_c eta_e
        ax = m00 * gx + m01 * gy + m02 * gp + f_nn[0]
        ay = m10 * gx + m11 * gy + m12 * gp + f_nn[1]
        ap = m20 * gx + m21 * gy + m22 * gp + f_nn[2]
        if self._use_k_c:
            (k00, k01, k02), (k10, k11, k12), (k20, k21, k22) = self._k_c
            ex, ey, ep = e
            kx = k00 * ex + k01 * ey + k02 * ep
            ky = k10 * ex + k11 * ey + k12 * ep
            ax += c * kx + s * ky
            ay += -s * kx + c * ky
            ap += k20 * ex + k21 * ey + k22 * ep
        alpha2 = (ax, ay, ap)
        w_des = self.alloc.desired(alpha2)  # T^dagger alpha_2
        omega = tuple([lam * w for lam, w in zip(self.lam, w_des)])  # eq. (32)
        # eq. (33): sum_m sum_n T+_in T_mi m_e alpha_2n = (T^T v_e)_i (T^dagger alpha_2)_i
        vx, vy, vp = v_e
        self.lam = tuple([
            lam + dt_s * g * ((bx * vx + by * vy + bp * vp) * k * w - sg * (lam - lam0))
            for lam, (lam0, g, sg, (bx, by, bp), k), w in zip(self.lam, self._adapt, w_des)
        ])
        # exact discretisation of the DSC filter (17) over the step
        if dt_s != self._decay_dt:
            self._decay_dt = dt_s
            self._decay = (math.exp(-dt_s / chx), math.exp(-dt_s / chy), math.exp(-dt_s / chp))
        dx, dy, dp = self._decay
        self.beta1 = (a1x + (b1x - a1x) * dx, a1y + (b1y - a1y) * dy, a1p + (b1p - a1p) * dp)
        return alpha2, v_e, omega
