"""RBF neural network (eq. (10)-(11), (13)), its weight law (22), and the velocity observer (12).

Only eta is measured; the observer estimates nu from eta and the applied thrust tau.  The NN
W^T S(v-hat) stands for the unknown D_l v + D_n(v) (eq. (13)) and is shared by the observer and
the controller (eq. (21)); its weights are driven by the control error v_e (eq. (22)).
Deviations from the printed equations (the unavailable Q v-tilde term, the units of the
injection gains, the NN output scale) are in docs/paper-notes.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dphil.config import require
from dphil.model.ship import matrix_rows, wrap_pi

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
        require(self, ("u_range_mps", "v_range_mps", "r_range_rad_s"),
                lambda x: 0.0 <= x <= 1e3,
                "must be in [0, 1000] m/s (rad/s for r; centres are spaced in [-range, range])")
        require(self, "width", lambda x: MIN_WIDTH <= x <= 1e6,
                f"must be in [{MIN_WIDTH:g}, 1e6] (varsigma of eq. (11), divides; the paper "
                "uses 3)")
        require(self, ("gamma_w", "sigma_w", "nn_accel_scale"), lambda x: 0.0 <= x <= 1e6,
                "must be in [0, 1e6] (the paper: gamma_w 0.12, sigma_w 1.7; larger values "
                "overflow the NN weights)")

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
    """Gaussian RBF vector S(x) of eq. (11) and the three weight vectors W_u, W_v, W_r.

    S and the weights are numpy arrays (with 25 nodes, and up to ``MAX_NODES``, numpy beats a
    Python loop; the rest of the controller is plain floats), laid out so that a step takes
    five numpy calls: basis (a product and an exp), products (one matrix product: W^T S and
    |W_m|), update (an outer product and an add).  ``w`` is W-hat as an array.
    """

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
        # eq. (11) with the square expanded: ln S_j = ln(norm) - |mu_j|^2 / (2 varsigma^2)
        # + mu_j . x / varsigma^2 - |x|^2 / (2 varsigma^2), one row of _expo per node, applied
        # to (x, 1, |x|^2): one matrix-vector product and one exp per step.  Exact to a few
        # units in the last place while |mu_j|^2 / (2 varsigma^2) is moderate (the paper's:
        # 0.7); narrower Gaussians are evaluated from x - mu_j directly.
        mu2 = np.einsum("ij,ij->i", self.centers, self.centers)
        self._expanded = float(mu2.max(initial=0.0)) * self._inv2w2 <= 64.0
        self._expo = np.column_stack([self.centers * (2.0 * self._inv2w2),
                                      math.log(self._norm) - mu2 * self._inv2w2,
                                      np.full(n, -self._inv2w2)])
        # W-hat = W-hat(0) + c V: the decay of eq. (22) is the scalar c, the weights' array V
        # only takes the new term.  V^T shares one array with S (rows 1-3 and row 0, each
        # contiguous), so that one product V^T [S | V] gives W-hat^T S and |W-hat_m| together
        # (see products()).
        self._z = np.zeros((4, n))
        self._vt = self._z[1:]  # V^T, row m = u, v, r
        self._zt = self._z.T
        self._c = 1.0
        self.w0 = np.zeros((n, 3))  # W-hat(0) of eq. (22)
        self._outer = np.empty((3, n))  # scratch: (dt Gamma v_e / c) S^T

    @property
    def w(self) -> np.ndarray:
        """W-hat (nodes x 3, column m = u, v, r), a new array."""
        return self._w0 + self._c * self._vt.T

    @w.setter
    def w(self, value: np.ndarray) -> None:
        self._c = 1.0
        self._vt[...] = (np.asarray(value, dtype=float) - self._w0).T

    @property
    def w0(self) -> np.ndarray:
        """W-hat(0) of eq. (22) (assign a new array to change it)."""
        return self._w0

    @w0.setter
    def w0(self, value: np.ndarray) -> None:
        self._w0 = np.array(value, dtype=float)
        self._w0_zero = not self._w0.any()

    def basis(self, x: Sequence[float]) -> np.ndarray:
        """S(x) of eq. (11): S_j = exp(-|x - mu_j|^2 / (2 varsigma^2)) / (sqrt(2 pi) varsigma).

        The array returned is reused by the next call (copy it to keep it)."""
        u, v, r = x
        s = self._z[0]
        if self._expanded:
            return np.exp(np.dot(self._expo, (u, v, r, 1.0, u * u + v * v + r * r)),
                          out=s)  # eq. (11)
        d = self.centers - (u, v, r)
        np.exp(np.einsum("ij,ij->i", d, d) * -self._inv2w2, out=s)
        s *= self._norm  # eq. (11)
        return s

    def output(self, s: np.ndarray) -> list[float]:
        """W-hat^T S of eq. (10): one value per DOF."""
        o = np.dot(self._vt, s).tolist()
        c = self._c
        o0, o1, o2 = c * o[0], c * o[1], c * o[2]
        if not self._w0_zero:
            a = np.dot(s, self._w0).tolist()
            return [a[0] + o0, a[1] + o1, a[2] + o2]
        return [o0, o1, o2]

    def norms(self) -> list[float]:
        """|W-hat_m| per DOF (for the trace)."""
        if not self._w0_zero:
            w = self.w
            return np.sqrt(np.einsum("ij,ij->j", w, w)).tolist()
        g = (self._vt @ self._vt.T).tolist()  # Gram matrix of V: its diagonal is |V_m|^2
        c = self._c
        return [c * math.sqrt(g[0][0]), c * math.sqrt(g[1][1]), c * math.sqrt(g[2][2])]

    def products(self) -> tuple[list[float], list[float]]:
        """(W-hat^T S, |W-hat_m|) for the S of the last basis() call, from one product."""
        if not self._w0_zero:
            return self.output(self._z[0]), self.norms()
        g = (self._vt @ self._zt).tolist()  # row m: V_m . S, then V_m . V_0..2
        c = self._c
        return ([c * g[0][0], c * g[1][0], c * g[2][0]],  # eq. (10)
                [c * math.sqrt(g[0][1]), c * math.sqrt(g[1][2]), c * math.sqrt(g[2][3])])

    def update(self, s: np.ndarray, v_e: Sequence[float], dt_s: float) -> None:
        """Weight law (22), one Euler step: W-dot_m = Gamma_w [S m_e - sigma_w (W_m - W_m(0))],
        i.e. W - W(0) <- (1 - dt Gamma sigma) (W - W(0)) + S (dt Gamma v_e)^T, done as
        c <- (1 - dt Gamma sigma) c and V <- V + S (dt Gamma v_e / c)^T."""
        p = self.p
        g = dt_s * p.gamma_w
        c = self._c = self._c * (1.0 - g * p.sigma_w)  # eq. (22)
        if c < 1e-60:  # fold c into V long before |V|^2 could overflow
            self._vt *= c
            c = self._c = 1.0
        k = g / c
        self._vt += np.multiply.outer((k * v_e[0], k * v_e[1], k * v_e[2]), s, out=self._outer)


class NnObserver:
    """Velocity observer of eq. (12), with the injection written so it can be implemented.

    Plain Python floats: eta-hat and nu-hat are 3-tuples, the 3 x 3 matrices tuples of rows.
    """

    def __init__(self, p: ObserverParams, mass: np.ndarray, eta0: Sequence[float]) -> None:
        self.p = p
        self.mass = mass
        self.minv = np.linalg.inv(mass)
        self.c = tuple(float(c) for c in p.c)
        self.k2 = mass @ np.diag(p.k2_per_s2)  # N/m, N m/rad
        self._minv = matrix_rows(self.minv)
        self._k2 = matrix_rows(self.k2)
        self.eta_hat: tuple[float, float, float] = (float(eta0[0]), float(eta0[1]),
                                                    float(eta0[2]))
        self.nu_hat: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.nn = RbfNetwork(p)
        self.nn_scale = tuple(float(m) * p.nn_accel_scale for m in np.diag(mass))

    def nn_force(self, s: np.ndarray) -> tuple[float, float, float]:
        """The NN estimate of D_l v + D_n(v) in N, N, N m (eq. (13))."""
        return self.nn_force_of(self.nn.output(s))

    def nn_force_of(self, wts: Sequence[float]) -> tuple[float, float, float]:
        """Eq. (13) from W-hat^T S (``RbfNetwork.output`` or ``products``)."""
        k = self.nn_scale
        return k[0] * wts[0], k[1] * wts[1], k[2] * wts[2]  # eq. (13)

    def step(self, eta: Sequence[float], cos_psi: float, sin_psi: float, tau: Sequence[float],
             f_nn: Sequence[float], dt_s: float) -> None:
        """Advance eq. (12) by one Euler step given measured eta, R(psi) (as cos psi, sin psi)
        and applied tau."""
        c, s = cos_psi, sin_psi
        xh, yh, ph = self.eta_hat
        u, v, r = self.nu_hat
        ex, ey, ep = eta[0] - xh, eta[1] - yh, wrap_pi(eta[2] - ph)  # eta-tilde
        c0, c1, c2 = self.c
        # eq. (12), first line: eta-hat-dot = R(psi) nu-hat + C eta-tilde
        dx, dy, dp = c * u - s * v + c0 * ex, s * u + c * v + c1 * ey, r + c2 * ep
        # eq. (12), second line: M nu-hat-dot = -W^T S + tau + R^T(psi) K_2 eta-tilde
        (a0, a1, a2), (b0, b1, b2), (g0, g1, g2) = self._k2
        kx = a0 * ex + a1 * ey + a2 * ep  # K_2 eta-tilde
        ky = b0 * ex + b1 * ey + b2 * ep
        kp = g0 * ex + g1 * ey + g2 * ep
        fx = -f_nn[0] + tau[0] + (c * kx + s * ky)
        fy = -f_nn[1] + tau[1] + (-s * kx + c * ky)
        fp = -f_nn[2] + tau[2] + kp
        (a0, a1, a2), (b0, b1, b2), (g0, g1, g2) = self._minv
        du = a0 * fx + a1 * fy + a2 * fp
        dv = b0 * fx + b1 * fy + b2 * fp
        dr = g0 * fx + g1 * fy + g2 * fp
        self.eta_hat = (xh + dt_s * dx, yh + dt_s * dy, ph + dt_s * dp)
        self.nu_hat = (u + dt_s * du, v + dt_s * dv, r + dt_s * dr)

