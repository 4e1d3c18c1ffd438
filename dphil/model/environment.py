"""Environment loads for the DP supply-ship simulation: NORSOK wind and JONSWAP wave drift.

The paper (Section 5) loads its ship with "the NORSOK wind and the JONSWAP wave spectrums"
(wind from 180 deg, mean 15.3 m/s, wind-generated sea state 6) without further detail. This
module fills in the detail with standard, documented models (see docs/environment.md):

* wind: NORSOK N-003 gust spectrum -> 1-D gust u_g(t) along the mean wind direction, added to
  the mean speed; loads from the relative wind with Blendermann (1994) coefficients for an
  offshore supply vessel;
* waves: JONSWAP spectrum with the NORSOK peak period; only the second-order, slowly varying
  wave drift load is applied (Newman's approximation, reflection coefficient from Ursell's
  fixed-barrier solution). First-order (wave-frequency) loads are not modelled: a DP controller
  filters them out of its feedback and they do not drive the station-keeping thrust;
* current: an optional constant current, given to the vessel model (relative-velocity
  damping), not turned into a load here.

Conventions (NED, SI): x north, y east, heading psi clockwise from north; body x forward,
y starboard, yaw moment N positive bow-to-starboard. Every direction_deg is the direction the
wind / waves / current comes FROM, 0 = from north, 90 = from east.

Every random number is drawn at construction from ``numpy.random.default_rng(seed)``; all
time-only quantities are precomputed on the grid t_k = k dt_s, k = 0..n_steps, so that
:meth:`Environment.force` is a few dozen float operations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import trapezoid
from scipy.special import i1, k1

__all__ = [
    "G_MPS2",
    "BlendermannCoefficients",
    "CurrentParams",
    "Environment",
    "EnvironmentParams",
    "WaveDriftParams",
    "WaveParams",
    "WindParams",
    "blendermann_load",
    "jonswap_spectrum",
    "norsok_mean_wind_speed",
    "norsok_peak_period",
    "norsok_wind_spectrum",
    "ursell_reflection",
]

G_MPS2 = 9.81  # gravitational acceleration (true constant)

_TIME_CHUNK = 4096  # rows per block in the precomputation (bounds memory, not physics)


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BlendermannCoefficients:
    """Blendermann (1994) wind-load parameters; defaults: "offshore supply vessel".

    Source: W. Blendermann, "Parameter identification of wind loads on ships", J. Wind Eng.
    Ind. Aerodyn. 51 (1994) 339-351, as tabulated in Fossen, Handbook of Marine Craft
    Hydrodynamics and Motion Control (2021), Ch. 10.1 (offshore supply vessel row:
    CD_t 0.90, CD_l,AF(0) 0.55, CD_l,AF(pi) 0.80, delta 0.55; the roll factor kappa is not
    needed in 3 DOF).
    """

    cd_t: float = 0.90
    """Transverse (beam-wind) drag coefficient on the lateral area A_L."""
    cd_l_af_bow: float = 0.55
    """Longitudinal drag coefficient on the frontal area A_F, wind from ahead (|gamma| <= 90)."""
    cd_l_af_stern: float = 0.80
    """Longitudinal drag coefficient on the frontal area A_F, wind from astern (|gamma| > 90)."""
    delta: float = 0.55
    """Cross-force parameter of the denominator 1 - delta/2 (1 - CD_l/CD_t) sin^2(2 gamma)."""
    yaw_slope_per_rad: float = 0.18
    """Slope of the centre-of-pressure shift, C_N = [s_L/L_oa - 0.18 (|gamma| - pi/2)] C_Y."""


@dataclass(frozen=True)
class WindParams:
    """Mean wind, NORSOK gusts and the ship's wind-load model (defaults: the paper's case)."""

    mean_speed_mps: float = 15.3
    """1-hour mean wind speed U10 at 10 m (paper, Section 5: V_wind = 15.3 m/s)."""
    direction_deg: float = 180.0
    """Direction the wind comes FROM, NED, 0 = from north (paper: psi_wind = 180 deg)."""
    reference_height_m: float = 10.0
    """Height z of the wind used for the loads; 10 m is the height Blendermann's coefficients
    refer to, and the NORSOK mean profile then returns U10 itself."""
    n_components: int = 100
    """Number of gust sinusoids (one per logarithmically spaced frequency band)."""
    f_min_hz: float = 1.0e-3
    """Lower gust band edge: slowest component has a ~1000 s period, ~3x the paper's 300-s run;
    slower NORSOK content (23 % of its variance) would act as a mean-speed offset."""
    f_max_hz: float = 0.5
    """Upper gust band edge: well above the surge/sway/yaw bandwidth of a DP vessel."""
    air_density_kgpm3: float = 1.224
    """Air density at about 15-20 C (value used with Blendermann's coefficients by Fossen)."""
    frontal_area_m2: float = 200.0
    """Frontal projected area A_F: beam ~18.8 m times ~10-11 m mean height of hull above the
    waterline plus forward superstructure (an 88.8 m PSV in the open literature has 238 m^2)."""
    lateral_area_m2: float = 400.0
    """Lateral projected area A_L: ~2 m freeboard over 76 m plus a ~25 m x 9 m forward
    superstructure, mast and deck cargo (the 88.8 m PSV above has 339 m^2 without cargo)."""
    length_overall_m: float = 76.2
    """Length overall L_oa (paper: 76.2 m)."""
    lateral_centroid_x_m: float = 3.0
    """s_L: centroid of A_L forward of midships (superstructure forward, open aft deck)."""
    coefficients: BlendermannCoefficients = field(default_factory=BlendermannCoefficients)
    """Wind-load coefficient model, see :class:`BlendermannCoefficients`."""
    gusts: bool = True
    """If False the wind speed is the constant mean (random numbers are still drawn)."""

    def __post_init__(self) -> None:
        _require(self.mean_speed_mps >= 0.0, "mean_speed_mps must be >= 0")
        _require(self.reference_height_m > 0.0, "reference_height_m must be > 0")
        _require(self.n_components >= 1, "n_components must be >= 1")
        _require(0.0 < self.f_min_hz < self.f_max_hz, "need 0 < f_min_hz < f_max_hz")
        _require(self.air_density_kgpm3 > 0.0, "air_density_kgpm3 must be > 0")
        _require(self.frontal_area_m2 > 0.0 and self.lateral_area_m2 > 0.0, "areas must be > 0")
        _require(self.length_overall_m > 0.0, "length_overall_m must be > 0")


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
        _require(self.draft_m > 0.0, "draft_m must be > 0")
        _require(self.beam_m > 0.0 and self.waterline_length_m > 0.0, "dimensions must be > 0")
        _require(self.bow_reflection_factor >= 0.0, "bow_reflection_factor must be >= 0")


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
    controller filters them); True raises NotImplementedError."""

    def __post_init__(self) -> None:
        _require(self.hs_m >= 0.0, "hs_m must be >= 0")
        _require(self.tp_s is None or self.tp_s >= 0.0, "tp_s must be None, 0 or > 0")
        _require(self.gamma >= 1.0, "gamma must be >= 1")
        _require(self.n_components >= 1, "n_components must be >= 1")
        _require(
            0.0 < self.omega_min_radps < self.omega_max_radps,
            "need 0 < omega_min_radps < omega_max_radps",
        )
        _require(self.water_density_kgpm3 > 0.0, "water_density_kgpm3 must be > 0")

    @property
    def tp_used_s(self) -> float:
        """Peak period actually used: tp_s, or the NORSOK value when tp_s is None or 0."""
        if self.tp_s:
            return float(self.tp_s)
        return norsok_peak_period(self.hs_m)


@dataclass(frozen=True)
class CurrentParams:
    """Constant current; default none (the paper does not mention a current)."""

    speed_mps: float = 0.0
    """Current speed over ground."""
    direction_deg: float = 0.0
    """Direction the current comes FROM, NED (same convention as wind and waves)."""


@dataclass(frozen=True)
class EnvironmentParams:
    """All environment parameters; defaults are the paper's Section 5 case."""

    wind: WindParams = field(default_factory=WindParams)
    waves: WaveParams = field(default_factory=WaveParams)
    current: CurrentParams = field(default_factory=CurrentParams)


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


# --------------------------------------------------------------------------------------------
# Spectra and coefficient models (each equation in one place)
# --------------------------------------------------------------------------------------------


def norsok_wind_spectrum(f_hz: np.ndarray | float, u10_mps: float, z_m: float = 10.0) -> np.ndarray:
    """NORSOK N-003 (Froya) gust spectrum S(f) in m^2/s^2/Hz, f in Hz, U10 the 1-h mean at 10 m."""
    f = np.asarray(f_hz, dtype=float)
    if u10_mps <= 0.0:
        return np.zeros_like(f)  # no mean wind, no gusts
    n = 0.468
    # NORSOK N-003 wind spectrum
    f_tilde = 172.0 * f * (z_m / 10.0) ** (2.0 / 3.0) * (u10_mps / 10.0) ** -0.75
    s0 = 320.0 * (u10_mps / 10.0) ** 2 * (z_m / 10.0) ** 0.45
    return s0 / (1.0 + f_tilde**n) ** (5.0 / (3.0 * n))


def norsok_mean_wind_speed(u10_mps: float, z_m: float) -> float:
    """One-hour mean wind speed at height z (m/s) from U10."""
    # NORSOK N-003 / DNV-RP-C205 logarithmic 1-hour mean wind profile
    c = 5.73e-2 * math.sqrt(1.0 + 0.148 * u10_mps)
    return u10_mps * (1.0 + c * math.log(z_m / 10.0))


def norsok_peak_period(hs_m: float) -> float:
    """Peak period Tp (s) of a wind sea of significant height Hs (m)."""
    # NORSOK N-003 relation between Hs and Tp
    return 4.883 + 2.68 * hs_m**0.54


def jonswap_spectrum(
    omega_radps: np.ndarray | float, hs_m: float, tp_s: float, gamma: float = 3.3
) -> np.ndarray:
    """JONSWAP wave spectrum S(omega) in m^2 s/rad; integrates to about Hs^2/16."""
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


def ursell_reflection(omega_radps: np.ndarray | float, draft_m: float) -> np.ndarray:
    """Reflection coefficient |R| of a fixed vertical barrier of draft d in deep water."""
    kd = np.asarray(omega_radps, dtype=float) ** 2 / G_MPS2 * draft_m
    # Ursell (1947): |R| = pi I1(kd) / sqrt(pi^2 I1(kd)^2 + K1(kd)^2), k = omega^2/g
    a = math.pi * i1(kd)
    return a / np.sqrt(a * a + k1(kd) ** 2)


def blendermann_load(
    vr_x_mps: float,
    vr_y_mps: float,
    rho_a: float,
    a_f: float,
    a_l: float,
    l_oa: float,
    s_l: float,
    cdl_bow: float,
    cdl_stern: float,
    c: BlendermannCoefficients,
) -> tuple[float, float, float]:
    """Body-frame wind load (X N, Y N, N N m) from the relative air velocity (vr_x, vr_y).

    (vr_x, vr_y) is the velocity of the air relative to the ship in body axes. The relative
    wind comes from gamma = atan2(-vr_y, -vr_x): 0 = from ahead, +90 deg = from starboard.
    ``cdl_bow``/``cdl_stern`` are CD_l = CD_l,AF A_F / A_L, precomputed by the caller.
    """
    vr2 = vr_x_mps * vr_x_mps + vr_y_mps * vr_y_mps
    if vr2 == 0.0:
        return 0.0, 0.0, 0.0
    vr = math.sqrt(vr2)
    cos_g = -vr_x_mps / vr
    sin_g = -vr_y_mps / vr
    if cos_g >= 0.0:
        cdl_af, cdl = c.cd_l_af_bow, cdl_bow
    else:
        cdl_af, cdl = c.cd_l_af_stern, cdl_stern
    sin_2g = 2.0 * sin_g * cos_g
    q = 0.5 * rho_a * vr2
    # Blendermann (1994) wind coefficients, signs: X<0 for head wind, Y<0 for wind from starboard
    den = 1.0 - 0.5 * c.delta * (1.0 - cdl / c.cd_t) * sin_2g * sin_2g
    c_x = -cdl_af * cos_g / den
    c_y = -c.cd_t * sin_g / den
    c_n = (s_l / l_oa - c.yaw_slope_per_rad * (math.atan2(abs(sin_g), cos_g) - 0.5 * math.pi)) * c_y
    return q * a_f * c_x, q * a_l * c_y, q * a_l * l_oa * c_n


# --------------------------------------------------------------------------------------------
# The environment
# --------------------------------------------------------------------------------------------


class Environment:
    """One realisation of wind, waves and current on the grid t_k = k dt_s, k = 0..n_steps.

    ``Environment(params, seed, duration_s, dt_s=0.01)`` draws every random number from
    ``numpy.random.default_rng(seed)`` here (same seed -> bit-identical series) and precomputes
    the gust speed and the wave-drift envelope on the grid. n_steps = round(duration_s / dt_s);
    steps 0..n_steps inclusive are valid.
    """

    def __init__(
        self, params: EnvironmentParams, seed: int, duration_s: float, dt_s: float = 0.01
    ) -> None:
        _require(duration_s >= 0.0, "duration_s must be >= 0")
        _require(dt_s > 0.0, "dt_s must be > 0")
        wind, waves = params.wind, params.waves
        if waves.first_order_forces:
            raise NotImplementedError(
                "first-order wave forces are not modelled (need force RAOs); "
                "set WaveParams.first_order_forces=False"
            )
        self.params = params
        self.seed = int(seed)
        self.dt_s = float(dt_s)
        self.n_steps = round(duration_s / dt_s)
        self.duration_s = self.n_steps * self.dt_s
        self.t_s = np.arange(self.n_steps + 1, dtype=float) * self.dt_s

        rng = np.random.default_rng(seed)
        # Fixed draw order (wind, then waves), independent of on/off flags.
        wind_pos = rng.random(wind.n_components)
        wind_phase = rng.uniform(0.0, 2.0 * math.pi, wind.n_components)
        wave_pos = rng.random(waves.n_components)
        wave_phase = rng.uniform(0.0, 2.0 * math.pi, waves.n_components)

        # --- wind: log-spaced bands, one random frequency per band
        edges = np.geomspace(wind.f_min_hz, wind.f_max_hz, wind.n_components + 1)
        df = np.diff(edges)
        self.wind_f_hz = edges[:-1] + wind_pos * df
        self.wind_phase_rad = wind_phase
        self.mean_wind_speed_mps = norsok_mean_wind_speed(
            wind.mean_speed_mps, wind.reference_height_m
        )
        s_f = norsok_wind_spectrum(self.wind_f_hz, wind.mean_speed_mps, wind.reference_height_m)
        # discrete spectral amplitudes sqrt(2 S(f_i) df_i)
        self.wind_amp_mps = np.sqrt(2.0 * s_f * df) if wind.gusts else np.zeros_like(s_f)
        gust = self._sum_cos(2.0 * math.pi * self.wind_f_hz, self.wind_phase_rad, self.wind_amp_mps)
        self.gust_mps = gust
        # gust along the mean direction; clipped so the speed cannot become negative
        self.wind_speed_mps = np.maximum(self.mean_wind_speed_mps + gust, 0.0)

        # --- waves: equal bands, one random frequency per band
        self.tp_s = waves.tp_used_s
        w_edges = np.linspace(waves.omega_min_radps, waves.omega_max_radps, waves.n_components + 1)
        dw = np.diff(w_edges)
        self.wave_omega_radps = w_edges[:-1] + wave_pos * dw
        self.wave_phase_rad = wave_phase
        s_w = jonswap_spectrum(self.wave_omega_radps, waves.hs_m, self.tp_s, waves.gamma)
        self.wave_amp_m = np.sqrt(2.0 * s_w * dw)
        self.wave_reflection = ursell_reflection(self.wave_omega_radps, waves.drift.draft_m)
        half_rho_g = 0.5 * waves.water_density_kgpm3 * G_MPS2
        # Maruo mean drift per unit reflecting length: 0.5 rho g a_i^2 R_i^2, summed (N/m)
        amp_r = self.wave_amp_m * self.wave_reflection
        self.mean_drift_npm = float(half_rho_g * np.sum(amp_r**2))
        eta, envelope = self._wave_series(half_rho_g)
        self.wave_elevation_m = eta
        self.drift_envelope_npm = envelope

        # --- per-step constants as plain floats (fast scalar code in force())
        b = math.radians(wind.direction_deg)
        self._wind_to_n = -math.cos(b)  # unit vector of the air velocity (wind goes TO)
        self._wind_to_e = -math.sin(b)
        bw = math.radians(waves.direction_deg)
        self._wave_from_cos = math.cos(bw)
        self._wave_from_sin = math.sin(bw)
        c = wind.coefficients
        self._wind_args = (
            wind.air_density_kgpm3,
            wind.frontal_area_m2,
            wind.lateral_area_m2,
            wind.length_overall_m,
            wind.lateral_centroid_x_m,
            c.cd_l_af_bow * wind.frontal_area_m2 / wind.lateral_area_m2,
            c.cd_l_af_stern * wind.frontal_area_m2 / wind.lateral_area_m2,
            c,
        )
        d = waves.drift
        self._drift_x_m = d.bow_reflection_factor * d.beam_m
        self._drift_y_m = d.waterline_length_m
        self._drift_n_m2 = d.yaw_coefficient * d.waterline_length_m**2
        cur = params.current
        bc = math.radians(cur.direction_deg)
        self.current_ned_mps = (-cur.speed_mps * math.cos(bc), -cur.speed_mps * math.sin(bc))
        self._speed_list: list[float] = self.wind_speed_mps.tolist()
        self._env_list: list[float] = self.drift_envelope_npm.tolist()
        self._n_grid = self.n_steps + 1

    # -- precomputation helpers ---------------------------------------------------------------

    def _sum_cos(self, omega: np.ndarray, phase: np.ndarray, amp: np.ndarray) -> np.ndarray:
        """sum_i amp_i cos(omega_i t + phase_i) on the grid, in time blocks."""
        out = np.empty_like(self.t_s)
        for k0 in range(0, self.t_s.size, _TIME_CHUNK):
            t = self.t_s[k0 : k0 + _TIME_CHUNK]
            out[k0 : k0 + t.size] = (np.cos(np.outer(t, omega) + phase) * amp).sum(axis=1)
        return out

    def _wave_series(self, half_rho_g: float) -> tuple[np.ndarray, np.ndarray]:
        """Wave elevation at the origin and Newman slow-drift envelope on the grid."""
        waves = self.params.waves
        amp = self.wave_amp_m
        amp_r = amp * self.wave_reflection
        eta = np.empty_like(self.t_s)
        env = np.empty_like(self.t_s)
        for k0 in range(0, self.t_s.size, _TIME_CHUNK):
            t = self.t_s[k0 : k0 + _TIME_CHUNK]
            theta = np.outer(t, self.wave_omega_radps) + self.wave_phase_rad
            cos_t = np.cos(theta)
            # first-order elevation: eta = sum a_i cos(theta_i)
            eta[k0 : k0 + t.size] = (cos_t * amp).sum(axis=1)
            if waves.drift.slowly_varying:
                # Newman's approximation T_ij = sqrt(T_ii T_jj):
                # F(t) = 0.5 rho g |sum a_i R_i exp(i theta_i)|^2
                re = (cos_t * amp_r).sum(axis=1)
                im = (np.sin(theta) * amp_r).sum(axis=1)
                env[k0 : k0 + t.size] = half_rho_g * (re * re + im * im)
        if not waves.drift.slowly_varying:
            env[:] = self.mean_drift_npm
        return eta, env

    # -- per-step API ---------------------------------------------------------------------------

    def _check(self, step: int) -> None:
        if not 0 <= step < self._n_grid:
            raise IndexError(
                f"environment step {step} outside the precomputed grid 0..{self.n_steps} "
                f"(duration {self.duration_s} s, dt {self.dt_s} s); size the Environment "
                "for the whole run"
            )

    def wind_force(
        self, step: int, psi_rad: float, u_mps: float, v_mps: float
    ) -> tuple[float, float, float]:
        """Body-frame wind load (X N, Y N, N N m) at step for heading psi, body velocity u, v."""
        self._check(step)
        c, s = math.cos(psi_rad), math.sin(psi_rad)
        return self._wind(self._speed_list[step], c, s, u_mps, v_mps)

    def drift_force(self, step: int, psi_rad: float) -> tuple[float, float, float]:
        """Body-frame slowly varying wave drift load (X N, Y N, N N m) at step for heading psi."""
        self._check(step)
        return self._drift(self._env_list[step], math.cos(psi_rad), math.sin(psi_rad))

    def _wind(
        self, speed: float, c: float, s: float, u: float, v: float
    ) -> tuple[float, float, float]:
        vn = speed * self._wind_to_n
        ve = speed * self._wind_to_e
        # air velocity relative to the ship, body axes (rotation R(psi)^T, minus ship velocity)
        return blendermann_load(vn * c + ve * s - u, -vn * s + ve * c - v, *self._wind_args)

    def _drift(self, envelope: float, c: float, s: float) -> tuple[float, float, float]:
        # chi = wave-from direction relative to the bow: cos/sin(beta - psi)
        cos_chi = self._wave_from_cos * c + self._wave_from_sin * s
        sin_chi = self._wave_from_sin * c - self._wave_from_cos * s
        # wall-sided box drift directionality (Faltinsen sin^2 law), see WaveDriftParams
        return (
            -envelope * self._drift_x_m * cos_chi * abs(cos_chi),
            -envelope * self._drift_y_m * sin_chi * abs(sin_chi),
            -envelope * self._drift_n_m2 * 2.0 * sin_chi * cos_chi,
        )

    def force(
        self, step: int, psi_rad: float, u_mps: float, v_mps: float
    ) -> tuple[float, float, float]:
        """Body-frame environmental load d_w = (X N, Y N, N N m) at t = step * dt_s.

        Sum of the wind load (relative wind from the ship's velocity over ground u, v and heading
        psi, NED, psi clockwise from north) and the slowly varying wave drift load. Returns a
        tuple of three Python floats (cheaper than a numpy array; ``numpy.asarray`` it if
        needed). Raises IndexError outside steps 0..n_steps.
        """
        if not 0 <= step < self._n_grid:
            self._check(step)
        c = math.cos(psi_rad)
        s = math.sin(psi_rad)
        xw, yw, nw = self._wind(self._speed_list[step], c, s, u_mps, v_mps)
        xd, yd, nd = self._drift(self._env_list[step], c, s)
        return xw + xd, yw + yd, nw + nd

    def wind_speed(self, step: int) -> float:
        """Total wind speed (mean + gust) at step, m/s."""
        self._check(step)
        return self._speed_list[step]

    def wave_elevation(self, step: int) -> float:
        """First-order wave elevation at the NED origin at step, m."""
        self._check(step)
        return float(self.wave_elevation_m[step])

    def current_velocity_body(self, psi_rad: float) -> tuple[float, float]:
        """Current velocity (u_c, v_c) in body axes, m/s; the vessel model's damping should use
        the relative velocity nu - nu_c. Zero by default."""
        cn, ce = self.current_ned_mps
        c = math.cos(psi_rad)
        s = math.sin(psi_rad)
        return cn * c + ce * s, -cn * s + ce * c

    # -- summaries ------------------------------------------------------------------------------

    def gust_band_variance_m2ps2(self) -> float:
        """Integral of the NORSOK spectrum over the gust band (0 with gusts off), m^2/s^2."""
        wind = self.params.wind
        if not wind.gusts:
            return 0.0
        band = np.geomspace(wind.f_min_hz, wind.f_max_hz, 4001)
        spec = norsok_wind_spectrum(band, wind.mean_speed_mps, wind.reference_height_m)
        return float(trapezoid(spec, band))

    def series(self, heading_deg: float = 140.0) -> dict[str, np.ndarray]:
        """Arrays over the grid for plotting; loads for a ship at rest at heading_deg."""
        c = math.cos(math.radians(heading_deg))
        s = math.sin(math.radians(heading_deg))
        wind = np.array([self._wind(sp, c, s, 0.0, 0.0) for sp in self._speed_list])
        drift = np.array([self._drift(e, c, s) for e in self._env_list])
        # earth-frame drift force (NED), rotation R(psi)
        drift_n = drift[:, 0] * c - drift[:, 1] * s
        drift_e = drift[:, 0] * s + drift[:, 1] * c
        return {
            "t_s": self.t_s,
            "wind_speed_mps": self.wind_speed_mps,
            "gust_mps": self.gust_mps,
            "wave_elevation_m": self.wave_elevation_m,
            "drift_envelope_npm": self.drift_envelope_npm,
            "wind_x_n": wind[:, 0],
            "wind_y_n": wind[:, 1],
            "wind_n_nm": wind[:, 2],
            "drift_x_n": drift[:, 0],
            "drift_y_n": drift[:, 1],
            "drift_n_nm": drift[:, 2],
            "drift_north_n": drift_n,
            "drift_east_n": drift_e,
            "drift_earth_magnitude_n": np.hypot(drift_n, drift_e),
        }

    def describe(self, heading_deg: float = 140.0) -> dict[str, float | bool]:
        """Derived figures for the run summary (loads for a ship at rest at heading_deg)."""
        waves = self.params.waves
        c = math.cos(math.radians(heading_deg))
        s = math.sin(math.radians(heading_deg))
        xw, yw, nw = self._wind(self.mean_wind_speed_mps, c, s, 0.0, 0.0)
        xd, yd, nd = self._drift(self.mean_drift_npm, c, s)
        gust_var = self.gust_band_variance_m2ps2()
        ser = self.series(heading_deg)
        return {
            "heading_deg": float(heading_deg),
            "hs_m": waves.hs_m,
            "tp_s": self.tp_s,
            "tp_from_norsok": not waves.tp_s,
            "wave_peak_omega_radps": 2.0 * math.pi / self.tp_s,
            "wave_m0_m2": float(np.sum(self.wave_amp_m**2) / 2.0),
            "wind_mean_speed_mps": self.mean_wind_speed_mps,
            "wind_gust_std_band_mps": math.sqrt(gust_var),
            "wind_gust_std_run_mps": float(np.std(self.gust_mps)),
            "mean_wind_x_n": xw,
            "mean_wind_y_n": yw,
            "mean_wind_n_nm": nw,
            "mean_drift_x_n": xd,
            "mean_drift_y_n": yd,
            "mean_drift_n_nm": nd,
            "run_mean_total_x_n": float(np.mean(ser["wind_x_n"] + ser["drift_x_n"])),
            "run_mean_total_y_n": float(np.mean(ser["wind_y_n"] + ser["drift_y_n"])),
            "run_mean_total_n_nm": float(np.mean(ser["wind_n_nm"] + ser["drift_n_nm"])),
            "run_max_abs_total_y_n": float(np.max(np.abs(ser["wind_y_n"] + ser["drift_y_n"]))),
        }


def _main() -> None:
    import time

    env = Environment(EnvironmentParams(), seed=1, duration_s=300.0)
    for key, value in env.describe(140.0).items():
        print(f"{key:28s} {value:.6g}" if isinstance(value, float) else f"{key:28s} {value}")
    psi = math.radians(140.0)
    n = env.n_steps
    t0 = time.perf_counter()
    for k in range(n):
        env.force(k, psi, 0.1, -0.05)
    per_call = (time.perf_counter() - t0) / n
    print(f"{'force_call_us':28s} {per_call * 1e6:.3g}")


if __name__ == "__main__":
    _main()
