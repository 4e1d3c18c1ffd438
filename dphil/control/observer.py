"""RBF neural network (eq. (10)-(11), (13)), its weight law (22), and the velocity observer (12).

Only eta is measured; the observer estimates nu from eta and the applied thrust tau.  The NN
W^T S(v-hat) stands for the unknown D_l v + D_n(v) (eq. (13)) and is shared by the observer and
the controller (eq. (21)); its weights are driven by the control error v_e (eq. (22)).
Deviations from the printed equations (the unavailable Q v-tilde term, the units of the
injection gains, the NN output scale) are in docs/paper-notes.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dphil.config import require
from dphil.model.ship import wrap_pi

#: Upper bound of ``nodes``: the paper uses 25; every step evaluates all of them.
MAX_NODES = 10_000
#: Lower bound of ``width``: narrower Gaussians are 0 at every float distance off their centre.
MIN_WIDTH = 1e-6


@dataclass(frozen=True)
class ObserverParams:
    """Observer and NN parameters; paper values from eq. (39) and Section 5."""

    c: tuple[float, float, float] = (5.0, 5.0, 5.0)  # C of eq. (12), 1/s
    k2_per_s2: tuple[float, float, float] = (4.0, 4.0, 4.0)  # R^T eta-tilde injection / M, 1/s^2
    nodes: int = 25  # RBF nodes
    u_range_mps: float = 2.5  # centres spaced in [-2.5, 2.5] m/s for u
    v_range_mps: float = 2.5  # and for v
    r_range_rad_s: float = 0.6  # and [-0.6, 0.6] rad/s for r
    width: float = 3.0  # varsigma_j of eq. (11)
    gamma_w: float = 0.12  # Gamma_wu = Gamma_wv = Gamma_wr (diagonal)
    sigma_w: float = 1.7  # sigma_wu = sigma_wv = sigma_wr
    nn_accel_scale: float = 1.0  # NN output is M * scale * W^T S (m/s^2 per unit), see notes

    def __post_init__(self) -> None:
        require(self, "c", lambda x: x > 0.0, "every value must be > 0 1/s (C of eq. (12))")
        require(self, "k2_per_s2", lambda x: x >= 0.0, "every value must be >= 0 1/s^2")
        require(self, "nodes", lambda n: 1 <= n <= MAX_NODES,
                f"must be an integer in [1, {MAX_NODES}] (the paper uses 25; every step "
                "evaluates all of them)")
        require(self, ("u_range_mps", "v_range_mps", "r_range_rad_s"), lambda x: x >= 0.0,
                "must be >= 0 (centres are spaced in [-range, range])")
        require(self, "width", lambda x: x >= MIN_WIDTH,
                f"must be >= {MIN_WIDTH:g} (varsigma of eq. (11), divides; the paper uses 3)")
        require(self, ("gamma_w", "sigma_w", "nn_accel_scale"), lambda x: x >= 0.0,
                "must be >= 0")

    def euler_step_limit(self) -> tuple[float, str]:
        """The step (s) at and above which the explicit Euler steps of eq. (12) and (22) grow
        without bound, and the gains that set it (for validating a run's dt; no maths here).

        Per axis, eq. (12)'s linear error dynamics have the roots s of s^2 + c s + k2 = 0;
        Euler is stable for |1 + s dt| < 1: dt < 2 / max|s| (real roots) or dt < c / k2
        (complex).  The weight law (22) decays at gamma_w sigma_w: dt < 2 / (gamma_w sigma_w).
        """
        best = (math.inf, "")
        for i, (c, k2) in enumerate(zip(self.c, self.k2_per_s2)):
            disc = c * c - 4.0 * k2
            limit = 2.0 / (0.5 * (c + math.sqrt(disc))) if disc >= 0.0 else c / k2
            if limit < best[0]:
                best = (limit, f"observer.c[{i}] = {c:g} 1/s, observer.k2_per_s2[{i}] = "
                               f"{k2:g} 1/s^2 (eq. (12))")
        rate = self.gamma_w * self.sigma_w
        if rate > 0.0 and 2.0 / rate < best[0]:
            best = (2.0 / rate, f"observer.gamma_w * observer.sigma_w = {rate:g} 1/s (eq. (22))")
        return best


class RbfNetwork:
    """Gaussian RBF vector S(x) of eq. (11) and the three weight vectors W_u, W_v, W_r."""

    def __init__(self, p: ObserverParams) -> None:
        self.p = p
        n = p.nodes
        self.centers = np.stack(
            [
                np.linspace(-p.u_range_mps, p.u_range_mps, n),
                np.linspace(-p.v_range_mps, p.v_range_mps, n),
                np.linspace(-p.r_range_rad_s, p.r_range_rad_s, n),
            ],
            axis=1,
        )  # mu_j, one row per node
        self._norm = 1.0 / (math.sqrt(2.0 * math.pi) * p.width)
        self._inv2w2 = 1.0 / (2.0 * p.width * p.width)
        self.w = np.zeros((n, 3))  # W-hat, column m = u, v, r
        self.w0 = self.w.copy()  # W-hat(0) of eq. (22)

    def basis(self, x: np.ndarray) -> np.ndarray:
        """S(x) of eq. (11)."""
        d = self.centers - x
        return self._norm * np.exp(-np.einsum("ij,ij->i", d, d) * self._inv2w2)  # eq. (11)

    def output(self, s: np.ndarray) -> np.ndarray:
        """W-hat^T S: one value per DOF."""
        return s @ self.w

    def update(self, s: np.ndarray, v_e: np.ndarray, dt_s: float) -> None:
        """Weight law (22), one Euler step: W-dot_m = Gamma_w [S m_e - sigma_w (W_m - W_m(0))]."""
        p = self.p
        self.w += dt_s * p.gamma_w * (np.outer(s, v_e) - p.sigma_w * (self.w - self.w0))  # eq. (22)


class NnObserver:
    """Velocity observer of eq. (12), with the injection written so it can be implemented."""

    def __init__(self, p: ObserverParams, mass: np.ndarray, eta0: np.ndarray) -> None:
        self.p = p
        self.mass = mass
        self.minv = np.linalg.inv(mass)
        self.c = np.array(p.c)
        self.k2 = mass @ np.diag(p.k2_per_s2)  # N/m, N m/rad
        self.eta_hat = np.array(eta0, dtype=float)
        self.nu_hat = np.zeros(3)
        self.nn = RbfNetwork(p)
        self.nn_scale = np.diag(mass) * p.nn_accel_scale

    def nn_force(self, s: np.ndarray) -> np.ndarray:
        """The NN estimate of D_l v + D_n(v) in N, N, N m (eq. (13))."""
        return self.nn_scale * self.nn.output(s)

    def step(self, eta: np.ndarray, r: np.ndarray, tau: np.ndarray, f_nn: np.ndarray,
             dt_s: float) -> None:
        """Advance eq. (12) by one Euler step given measured eta, R(psi) and applied tau."""
        eta_tilde = eta - self.eta_hat
        eta_tilde[2] = wrap_pi(float(eta_tilde[2]))
        eta_hat_dot = r @ self.nu_hat + self.c * eta_tilde  # eq. (12), first line
        nu_hat_dot = self.minv @ (-f_nn + tau + r.T @ (self.k2 @ eta_tilde))  # eq. (12), second
        self.eta_hat = self.eta_hat + dt_s * eta_hat_dot
        self.nu_hat = self.nu_hat + dt_s * nu_hat_dot
