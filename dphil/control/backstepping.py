"""Adaptive backstepping with dynamic surface control: eq. (16)-(21), (31)-(33).

Step 1 (kinematics): virtual law alpha_1 (16) and the first-order DSC filter (17).
Step 2 (kinetics): the force law alpha_2 (21), pseudo-inverse allocation with the adaptive
lambda-hat (32)-(33), and the pitch ratio (31).  Gains are in SI units (the paper's are not
dimensionally consistent); how they map to eq. (39) is in docs/paper-notes.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dphil.config import FieldError, require
from dphil.model.ship import rotation, wrap_pi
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
        require(self, "lambda_v_ref_mps", lambda x: x > 0.0, "must be > 0 m/s (divides)")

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
    """The control law proper; holds beta_1 (DSC state) and lambda-hat."""

    def __init__(self, p: ControllerParams, mass: np.ndarray, allocation: Allocation,
                 eta_d: np.ndarray, eta0: np.ndarray) -> None:
        self.p = p
        self.mass = mass
        self.alloc = allocation
        self.eta_d = np.array(eta_d, dtype=float)
        self.k_eta = np.array(p.k_eta)
        self.k_v = np.array(p.k_v)
        self.k_c = mass @ np.diag(p.k_c_per_s2)
        self.chi1 = np.array(p.chi1)
        self.lam = np.full(allocation.q, p.lambda0)  # lambda-hat_i
        self.lam0 = self.lam.copy()
        self.gamma = np.array(p.gamma)
        self.sigma = np.array(p.sigma)
        self.beta1 = self.alpha1(np.array(eta0, dtype=float), None)  # beta_1(0) = alpha_1(0)
        self._bt_scale = 1.0 / (allocation.kappa_ext * p.lambda_v_ref_mps)

    def error(self, eta: np.ndarray) -> np.ndarray:
        """eta_e = eta_d - eta, heading wrapped to (-pi, pi]."""
        e = self.eta_d - eta
        e[2] = wrap_pi(float(e[2]))
        return e

    def alpha1(self, eta: np.ndarray, rt: np.ndarray | None) -> np.ndarray:
        """Virtual law (16): alpha_1 = R^T(psi) k_eta eta_e (optionally speed-limited)."""
        if rt is None:
            rt = rotation(float(eta[2])).T
        a1 = rt @ (self.k_eta * self.error(eta))  # eq. (16)
        vmax = self.p.max_speed_mps
        if vmax > 0.0:
            sp = math.hypot(a1[0], a1[1])
            if sp > vmax:
                a1[:2] *= vmax / sp
        return a1

    def step(self, eta: np.ndarray, rt: np.ndarray, nu_hat: np.ndarray, f_nn: np.ndarray,
             dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control step: returns (alpha_2, v_e, omega_p) and advances beta_1, lambda-hat."""
        eta_e = self.error(eta)
        a1 = self.alpha1(eta, rt)
        beta1_dot = (a1 - self.beta1) / self.chi1  # eq. (17): chi_1 beta_1-dot + beta_1 = alpha_1
        v_e = self.beta1 - nu_hat  # v_e = beta_1 - v-hat
        m = self.mass
        alpha2 = m @ (self.k_v * v_e + beta1_dot) + f_nn + rt @ (self.k_c @ eta_e)  # eq. (21)
        w_des = self.alloc.desired(alpha2)  # T^dagger alpha_2
        omega = self.lam * w_des  # eq. (32)
        # eq. (33): sum_m sum_n T+_in T_mi m_e alpha_2n = (T^T v_e)_i (T^dagger alpha_2)_i
        signal = (self.alloc.b.T @ v_e) * self._bt_scale * w_des
        self.lam = self.lam + dt_s * self.gamma * (signal - self.sigma * (self.lam - self.lam0))
        # exact discretisation of the DSC filter (17) over the step
        self.beta1 = a1 + (self.beta1 - a1) * np.exp(-dt_s / self.chi1)
        return alpha2, v_e, omega
