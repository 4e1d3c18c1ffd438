"""Wind for the DP simulation: NORSOK N-003 mean profile and gust spectrum, Blendermann (1994)
wind loads on an offshore supply vessel (see dphil.model.environment and docs/environment.md).

Conventions (NED, SI) as in :mod:`dphil.model.environment`: ``direction_deg`` is the direction the
wind comes FROM, 0 = from north; body x forward, y starboard.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dphil.config import require

__all__ = [
    "COMPONENTS_ALLOWED",
    "MAX_COMPONENTS",
    "BlendermannCoefficients",
    "WindParams",
    "blendermann_load",
    "gust_rows",
    "mean_wind_rows",
    "norsok_mean_wind_speed",
    "norsok_wind_spectrum",
    "vary_wind",
]

#: Upper bound of ``n_components`` (wind and waves).  The precomputation evaluates blocks of
#: 4096 time steps x n_components sinusoids (~330 MB per array at 10,000 components, ~1.4 GB
#: peak measured) and n_components x n_steps cosines per run; the defaults are 100 and 200.
MAX_COMPONENTS = 10_000
COMPONENTS_ALLOWED = (
    f"must be an integer in [1, {MAX_COMPONENTS}] (the precomputation's memory and time grow "
    "with it: ~1.4 GB peak at the bound; the defaults are 100 wind and 200 wave components)"
)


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

    def __post_init__(self) -> None:
        # CD_t divides, and with 0 <= delta <= 1 the denominator stays >= 1/2 (Blendermann's
        # ships have CD_t 0.45-1.0, CD_l,AF 0.4-1.0, delta 0.4-0.8)
        require(self, "cd_t", lambda x: 0.0 < x <= 10.0, "must be in (0, 10] (it divides)")
        require(self, ("cd_l_af_bow", "cd_l_af_stern"), lambda x: 0.0 <= x <= 10.0,
                "must be in [0, 10]")
        require(self, "delta", lambda x: 0.0 <= x <= 1.0,
                "must be in [0, 1] (keeps the denominator of the loads above 1/2)")
        require(self, "yaw_slope_per_rad", lambda x: abs(x) <= 10.0, "must be in [-10, 10]")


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
        require(self, "mean_speed_mps", lambda x: x == 0.0 or 0.01 <= x <= 100.0,
                "must be 0 (no wind) or in [0.01, 100] m/s (a 1-hour mean at 10 m; the "
                "strongest hurricanes sustain about 80 m/s)")
        require(self, "reference_height_m", lambda x: 0.01 <= x <= 1e3,
                "must be in [0.01, 1000] m")
        require(self, "n_components", lambda n: 1 <= n <= MAX_COMPONENTS, COMPONENTS_ALLOWED)
        require(self, "f_max_hz", lambda x: 0.0 < x <= 100.0, "must be in (0, 100] Hz")
        require(self, "f_min_hz", lambda x: 0.0 < x < self.f_max_hz,
                f"need 0 < f_min_hz < f_max_hz = {self.f_max_hz!r} Hz")
        require(self, "air_density_kgpm3", lambda x: x > 0.0, "must be > 0 kg/m^3")
        require(self, ("frontal_area_m2", "lateral_area_m2"), lambda x: x > 0.0,
                "areas must be > 0 m^2")
        require(self, "length_overall_m", lambda x: 0.1 <= x <= 1e3,
                "must be in [0.1, 1000] m (a model ship in a basin to the longest ship built, "
                "458 m)")
        require(self, "lateral_centroid_x_m", lambda x: abs(x) <= 1e3,
                "must be in [-1000, 1000] m (ahead of midships)")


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


def gust_rows(t_s: np.ndarray, f_hz: np.ndarray, phase_rad: np.ndarray, df_hz: np.ndarray,
              u10_mps: np.ndarray, z_m: float, chunk: int = 4096) -> np.ndarray:
    """The gust u_g(t_k) = sum_i sqrt(2 S(f_i; U10(t_k)) df_i) cos(2 pi f_i t_k + phi_i) when
    the mean wind changes: at each instant the components (the same frequencies and phases as
    the stationary realisation) take the NORSOK amplitudes of the instantaneous mean speed
    (quasi-stationary; docs/paper-notes.md, "Scenario events")."""
    out = np.empty(len(t_s))
    omega = 2.0 * math.pi * f_hz
    n = 0.468
    for k0 in range(0, len(t_s), chunk):
        t = t_s[k0:k0 + chunk]
        u = np.maximum(u10_mps[k0:k0 + chunk], 1e-9)[:, None]
        # NORSOK N-003 wind spectrum, one row per instant
        f_tilde = 172.0 * f_hz[None, :] * (z_m / 10.0) ** (2.0 / 3.0) * (u / 10.0) ** -0.75
        s0 = 320.0 * (u / 10.0) ** 2 * (z_m / 10.0) ** 0.45
        s_f = s0 / (1.0 + f_tilde**n) ** (5.0 / (3.0 * n))
        amp = np.sqrt(2.0 * s_f * df_hz[None, :]) * (u10_mps[k0:k0 + chunk] > 0.0)[:, None]
        out[k0:k0 + t.size] = (np.cos(np.outer(t, omega) + phase_rad) * amp).sum(axis=1)
    return out


def mean_wind_rows(u10_mps: np.ndarray, z_m: float) -> np.ndarray:
    """:func:`norsok_mean_wind_speed` on an array of U10 (m/s)."""
    if z_m == 10.0:
        return np.asarray(u10_mps, dtype=float).copy()  # the profile returns U10 at 10 m
    c = 5.73e-2 * np.sqrt(1.0 + 0.148 * u10_mps)
    return u10_mps * (1.0 + c * math.log(z_m / 10.0))


def vary_wind(wind: WindParams, t_s: np.ndarray, u10_mps: np.ndarray, f_hz: np.ndarray,
              phase_rad: np.ndarray, df_hz: np.ndarray, gust_mps: np.ndarray,
              speed_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """New (gust, wind speed) series on the grid ``t_s`` for a mean wind U10 ``u10_mps`` that
    changes (squalls); steps where it is the stationary mean keep their values bit for bit."""
    rows = np.flatnonzero(u10_mps != wind.mean_speed_mps)
    gust, speed = gust_mps.copy(), speed_mps.copy()
    u10 = u10_mps[rows]
    gust[rows] = gust_rows(t_s[rows], f_hz, phase_rad, df_hz, u10, wind.reference_height_m) \
        if wind.gusts else 0.0
    # gust along the mean direction; clipped so the speed cannot become negative
    speed[rows] = np.maximum(mean_wind_rows(u10, wind.reference_height_m) + gust[rows], 0.0)
    return gust, speed
