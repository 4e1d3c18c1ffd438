"""Waves for the DP simulation: the JONSWAP spectrum with the NORSOK peak period, and the
second-order wave drift model (Newman's approximation, Ursell's reflection coefficient); see
dphil.model.environment and docs/environment.md.

Conventions (NED, SI) as in :mod:`dphil.model.environment`: ``direction_deg`` is the direction
the waves come FROM, 0 = from north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dphil.config import FieldError, require
from dphil.model.wind import COMPONENTS_ALLOWED, MAX_COMPONENTS

__all__ = [
    "G_MPS2",
    "MAX_STEEPNESS",
    "WaveDriftParams",
    "WaveParams",
    "jonswap_spectrum",
    "norsok_peak_period",
    "steepest_on_ramp",
    "steepness_error",
    "ursell_reflection",
    "vary_sea",
    "wave_rows",
]

G_MPS2 = 9.81  # gravitational acceleration (true constant)
#: Steepest sea state allowed, Hs / lambda_p with lambda_p = g Tp^2 / (2 pi) (deep water):
#: DNV-RP-C205 (the JONSWAP spectrum's average steepness S_p = 2 pi Hs / (g Tp^2)) limits it
#: to 1/15 for Tp <= 8 s and to less (1/25) for longer periods; the bound here is the 1/15 at
#: every Tp: what DNV allows anywhere is accepted (docs/paper-notes.md, section 15).
MAX_STEEPNESS = 1.0 / 15.0


@dataclass(frozen=True)
class WaveDriftParams:
    """Second-order wave drift model for a ~76 m supply vessel.

    Mean drift per unit length of a reflecting waterline (Maruo / Longuet-Higgins 2-D result)
    is 0.5 rho g a^2 R(omega)^2; R is Ursell's (1947) reflection coefficient of a fixed vertical
    barrier of the ship's draft in deep water. The hull is idealised as a wall-sided box
    (waterline length x beam); a wall meeting waves at angle theta takes sin^2(theta) of the
    normal-incidence load (Faltinsen's short-wave asymptote), which gives
    X = -F B_eff cos(chi)|cos(chi)|, Y = -F L_wl sin(chi)|sin(chi)|,
    N = -F L_wl^2 c_N sin(2 chi), chi = wave-from direction relative to the bow.
    """

    draft_m: float = 5.0
    """Draft T: displacement 4.591e6 kg / 1025 = 4480 m^3 with L_pp ~70 m, B 18.8 m, C_B ~0.7
    gives T ~4.9 m."""
    beam_m: float = 18.8
    """Beam B of a 76 m supply vessel (L/B ~4)."""
    waterline_length_m: float = 70.0
    """Waterline length L_wl ~0.92 L_oa (reflecting length of the side in beam seas)."""
    bow_reflection_factor: float = 0.4
    """Head-sea reduction of the flat-box surge drift: a wedge bow of half-angle alpha reflects
    sin^2(alpha) of a flat wall (Faltinsen's asymptote); alpha ~40 deg -> 0.4."""
    yaw_coefficient: float = 0.05
    """c_N in N = -F L_wl^2 c_N sin(2 chi): at chi = 45 deg the sway drift acts ~0.1 L_wl
    forward of midships, turning the ship beam-on to the waves (the known drift tendency)."""
    slowly_varying: bool = True
    """True: Newman's approximation, F(t) = 0.5 rho g |sum a_i R_i exp(i theta_i(t))|^2
    (difference-frequency force); False: only its mean, sum 0.5 rho g a_i^2 R_i^2."""

    def __post_init__(self) -> None:
        require(self, "draft_m", lambda x: x > 0.0, "must be > 0 m")
        require(self, ("beam_m", "waterline_length_m"), lambda x: 0.0 < x <= 1e3,
                "dimensions must be in (0, 1000] m (the ship's; the longest built: 458 m)")
        require(self, "yaw_coefficient", lambda x: abs(x) <= 10.0,
                "must be in [-10, 10] (the lever arm as a share of the waterline length)")
        require(self, "bow_reflection_factor", lambda x: x >= 0.0, "must be >= 0")


@dataclass(frozen=True)
class WaveParams:
    """JONSWAP sea state and wave-drift model (defaults: the paper's sea state 6)."""

    hs_m: float = 5.0
    """Significant wave height; sea state 6 ("very rough") spans 4-6 m, 5 m is its middle."""
    tp_s: float | None = None
    """Peak period; None or 0 -> NORSOK Tp = 4.883 + 2.68 Hs^0.54 (11.27 s at Hs 5 m)."""
    gamma: float = 3.3
    """JONSWAP peak-enhancement factor (the standard North Sea value)."""
    direction_deg: float = 180.0
    """Direction the waves come FROM, NED; the paper's waves are wind-generated: as the wind."""
    n_components: int = 200
    """Number of wave sinusoids (equal-width bands of the frequency range)."""
    omega_min_radps: float = 0.3
    """Lower band edge: keeps 99.9 % of m0 for Tp 8-14 s."""
    omega_max_radps: float = 3.0
    """Upper band edge: keeps 98 % of the drift integral (drift weights high frequencies)."""
    water_density_kgpm3: float = 1025.0
    """Sea water density."""
    drift: WaveDriftParams = field(default_factory=WaveDriftParams)
    """Second-order drift model, see :class:`WaveDriftParams`."""
    first_order_forces: bool = False
    """First-order wave-frequency loads. Not modelled (they need the hull's force RAOs and a DP
    controller filters them); True is refused."""

    def __post_init__(self) -> None:
        require(self, "first_order_forces", lambda x: x is False,
                "must be false: first-order wave forces are not modelled (they need the hull's "
                "force RAOs; the slowly varying drift is)")
        require(self, "hs_m", lambda x: x >= 0.0, "must be >= 0 m")
        if self.tp_s is not None:
            require(self, "tp_s", lambda x: x >= 0.0,
                    "must be 0 (or absent: the NORSOK Tp from hs_m) or > 0 s")
        require(self, "gamma", lambda x: 1.0 <= x <= 20.0,
                "must be in [1, 20] (JONSWAP's peak enhancement; 3.3 is the mean)")
        require(self, "n_components", lambda n: 1 <= n <= MAX_COMPONENTS, COMPONENTS_ALLOWED)
        require(self, "omega_max_radps", lambda x: 0.0 < x <= 100.0, "must be in (0, 100] rad/s")
        require(self, "omega_min_radps", lambda x: 0.0 < x < self.omega_max_radps,
                f"need 0 < omega_min_radps < omega_max_radps = {self.omega_max_radps!r} rad/s")
        require(self, "water_density_kgpm3", lambda x: x > 0.0, "must be > 0 kg/m^3")
        self._check_peak_in_band()
        self._check_steepness()

    def _check_steepness(self) -> None:
        """Hs / lambda_p must not exceed :data:`MAX_STEEPNESS` (steeper seas break)."""
        if self.hs_m == 0.0:
            return
        key = "tp_s" if self.tp_s else "hs_m"
        why = steepness_error(self.hs_m, self.tp_used_s)
        if why:
            raise FieldError(key, getattr(self, key), why)

    def _check_peak_in_band(self) -> None:
        """The spectral peak must lie in the modelled band, else most of the sea is cut off."""
        if self.hs_m == 0.0:
            return  # calm: no spectrum to cut
        tp = self.tp_used_s
        lo, hi = self.omega_min_radps, self.omega_max_radps
        if lo <= 2.0 * math.pi / tp <= hi:
            return
        band = (f"outside the modelled band [omega_min_radps, omega_max_radps] = [{lo:g}, {hi:g}] "
                f"rad/s, which holds peak periods {2.0 * math.pi / hi:.3g} .. "
                f"{2.0 * math.pi / lo:.3g} s")
        if self.tp_s:
            raise FieldError("tp_s", self.tp_s,
                             f"the spectral peak 2 pi / tp_s = {2.0 * math.pi / tp:.3g} rad/s lies "
                             f"{band}; use a tp_s in that range, 0 for the NORSOK value, or "
                             "widen the band")
        raise FieldError("hs_m", self.hs_m,
                         f"its NORSOK peak period {tp:.3g} s lies {band}; set tp_s or widen "
                         "the band")

    @property
    def tp_used_s(self) -> float:
        """Peak period actually used: tp_s, or the NORSOK value when tp_s is None or 0."""
        if self.tp_s:
            return float(self.tp_s)
        return norsok_peak_period(self.hs_m)


def steepness_error(hs_m: float, tp_s: float) -> str:
    """Why the sea state (Hs, Tp) is too steep (what is allowed), or "" if it is not."""
    length_m = G_MPS2 * tp_s * tp_s / (2.0 * math.pi)
    if hs_m <= MAX_STEEPNESS * length_m:
        return ""
    tp_min = math.sqrt(2.0 * math.pi * hs_m / (G_MPS2 * MAX_STEEPNESS))
    return (f"Hs {hs_m:g} m at Tp {tp_s:.4g} s is a significant steepness Hs / lambda_p = "
            f"{hs_m / length_m:.3g} (lambda_p = g Tp^2 / (2 pi) = {length_m:.3g} m); allowed "
            f"up to 1/15 (DNV-RP-C205's limit; steeper seas break): hs_m <= "
            f"{MAX_STEEPNESS * length_m:.3g} m at this Tp, or tp_s >= {tp_min:.3g} s for this Hs")


def steepest_on_ramp(hs0_m: float, tp0_s: float, hs1_m: float, tp1_s: float
                     ) -> tuple[float, float] | None:
    """(Hs, Tp) inside a linear ramp of both where Hs / Tp^2 is largest, if not at an end."""
    dh, dt = hs1_m - hs0_m, tp1_s - tp0_s
    if dh == 0.0 or dt == 0.0:
        return None
    s = tp0_s / dt - 2.0 * hs0_m / dh  # d/ds [(hs0 + dh s) / (tp0 + dt s)^2] = 0
    return (hs0_m + dh * s, tp0_s + dt * s) if 0.0 < s < 1.0 else None


def norsok_peak_period(hs_m: float) -> float:
    """Peak period Tp (s) of a wind sea of significant height Hs (m)."""
    # NORSOK N-003 relation between Hs and Tp
    return 4.883 + 2.68 * hs_m**0.54


def jonswap_spectrum(
    omega_radps: np.ndarray | float, hs_m: float | np.ndarray, tp_s: float | np.ndarray,
    gamma: float = 3.3,
) -> np.ndarray:
    """JONSWAP wave spectrum S(omega) in m^2 s/rad; integrates to about Hs^2/16.  Hs and Tp
    may be arrays that broadcast against omega (one spectrum per row)."""
    w = np.asarray(omega_radps, dtype=float)
    w0 = 2.0 * math.pi / tp_s
    sigma = np.where(w < w0, 0.07, 0.09)
    alpha = 5.0 / 16.0 * hs_m**2 * w0**4 / G_MPS2**2
    # JONSWAP spectrum (DNV-RP-C205 form with normalising factor 1 - 0.287 ln gamma)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        s = (
            (1.0 - 0.287 * math.log(gamma))
            * alpha
            * G_MPS2**2
            * w**-5
            * np.exp(-1.25 * (w0 / w) ** 4)
            * gamma ** np.exp(-((w - w0) ** 2) / (2.0 * sigma**2 * w0**2))
        )
    return np.where(w > 0.0, s, 0.0)


#: Nodes of the quadratures below: each converges geometrically (an analytic periodic
#: integrand for I1, a doubly exponentially decaying one for K1), so these reach double
#: precision for 1e-6 <= x <= X_LARGE (checked against scipy.special in the tests).
_N_I1 = 96
_H_K1, _T_K1 = 0.02, 22.0  # exp(-x (cosh 22 - 1)) underflows for x >= 1e-6
#: Beyond this k d, K1/I1 < 1e-34: |R| is 1 in double precision.
X_LARGE = 40.0


def bessel_i1e(x: np.ndarray) -> np.ndarray:
    """exp(-x) I1(x) for 0 < x <= X_LARGE: (1/pi) int_0^pi exp(x (cos t - 1)) cos t dt by
    the midpoint rule, or below x = 0.01 its series (the integral cancels to ~x/2 there);
    numpy only: scipy.special costs 0.2 s to import."""
    t = (np.arange(_N_I1) + 0.5) * (math.pi / _N_I1)
    c = np.cos(t)
    quad = np.exp(np.multiply.outer(x, c - 1.0)) @ c / _N_I1
    x2 = x * x
    series = np.exp(-x) * x / 2.0 * (1.0 + x2 / 8.0 * (1.0 + x2 / 24.0 * (1.0 + x2 / 48.0)))
    return np.where(x < 0.01, series, quad)


def bessel_k1e(x: np.ndarray) -> np.ndarray:
    """exp(x) K1(x) for 1e-6 <= x <= X_LARGE: int_0^inf exp(-x (cosh t - 1)) cosh t dt by the
    trapezoidal rule (exponentially accurate for this integrand)."""
    t = np.arange(0.0, _T_K1, _H_K1)
    ch = np.cosh(t)
    w = np.full(t.size, _H_K1)
    w[0] = _H_K1 / 2.0
    with np.errstate(under="ignore"):
        return np.exp(-np.multiply.outer(x, ch - 1.0)) @ (ch * w)


def ursell_reflection(omega_radps: np.ndarray | float, draft_m: float) -> np.ndarray:
    """Reflection coefficient |R| of a fixed vertical barrier of draft d in deep water
    (an array of the shape of ``omega_radps``; NaN where omega is not finite)."""
    kd = np.asarray(omega_radps, dtype=float) ** 2 / G_MPS2 * draft_m
    # Ursell (1947): |R| = pi I1(kd) / sqrt(pi^2 I1(kd)^2 + K1(kd)^2), k = omega^2/g;
    # with the scaled functions, K1 / I1 = k1e / i1e exp(-2 kd)
    flat = kd.ravel()
    out = np.ones_like(flat)  # beyond X_LARGE (and an infinite kd): 1 in double precision
    out[np.isnan(flat)] = np.nan
    out[flat <= 0.0] = 0.0
    tiny = (flat > 0.0) & (flat < 1e-6)  # I1 ~ x/2, K1 ~ 1/x: |R| ~ pi x^2 / 2 (rel. 1e-11)
    out[tiny] = math.pi * flat[tiny] ** 2 / 2.0
    mid = (flat >= 1e-6) & (flat <= X_LARGE)
    x = flat[mid]
    a = math.pi * bessel_i1e(x)
    b = bessel_k1e(x) * np.exp(-2.0 * x)
    out[mid] = a / np.sqrt(a * a + b * b)
    return out.reshape(kd.shape)


def wave_rows(t_s: np.ndarray, omega_radps: np.ndarray, phase_rad: np.ndarray,
              domega_radps: np.ndarray, reflection: np.ndarray, hs_m: np.ndarray,
              tp_s: np.ndarray, waves: WaveParams, chunk: int = 4096
              ) -> tuple[np.ndarray, np.ndarray]:
    """Elevation and slow-drift envelope (N/m) at instants ``t_s`` of a sea state that changes:
    at each instant the components (the frequencies and phases of the stationary realisation)
    take the JONSWAP amplitudes of the instantaneous (Hs, Tp), quasi-stationary; for a change
    of Hs alone this is the amplitude scaling eta * Hs(t)/Hs (docs/paper-notes.md, "Scenario
    events")."""
    half_rho_g = 0.5 * waves.water_density_kgpm3 * G_MPS2
    eta = np.empty(len(t_s))
    env = np.empty(len(t_s))
    for k0 in range(0, len(t_s), chunk):
        t = t_s[k0:k0 + chunk]
        hs, tp = hs_m[k0:k0 + chunk, None], tp_s[k0:k0 + chunk, None]
        s_w = jonswap_spectrum(omega_radps[None, :], hs, tp, waves.gamma)
        amp = np.sqrt(2.0 * s_w * domega_radps[None, :])
        amp_r = amp * reflection[None, :]
        theta = np.outer(t, omega_radps) + phase_rad
        cos_t = np.cos(theta)
        eta[k0:k0 + t.size] = (cos_t * amp).sum(axis=1)
        if waves.drift.slowly_varying:  # Newman's approximation, as Environment._wave_series
            re = (cos_t * amp_r).sum(axis=1)
            im = (np.sin(theta) * amp_r).sum(axis=1)
            env[k0:k0 + t.size] = half_rho_g * (re * re + im * im)
        else:
            env[k0:k0 + t.size] = half_rho_g * (amp_r**2).sum(axis=1)
    return eta, env


def vary_sea(waves: WaveParams, t_s: np.ndarray, hs_m: np.ndarray, tp_s: np.ndarray,
             tp0_s: float, omega_radps: np.ndarray, phase_rad: np.ndarray,
             domega_radps: np.ndarray, reflection: np.ndarray, eta_m: np.ndarray,
             envelope_npm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """New (elevation, drift envelope) series on the grid ``t_s`` for a sea state (Hs, Tp)
    that changes; steps in the stationary sea state (Hs ``waves.hs_m``, Tp ``tp0_s``) keep
    their values bit for bit."""
    rows = np.flatnonzero((hs_m != waves.hs_m) | (tp_s != tp0_s))
    eta, env = eta_m.copy(), envelope_npm.copy()
    eta[rows], env[rows] = wave_rows(t_s[rows], omega_radps, phase_rad, domega_radps, reflection,
                                     hs_m[rows], tp_s[rows], waves)
    return eta, env
