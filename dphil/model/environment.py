"""Environment loads for the DP supply-ship simulation: NORSOK wind and JONSWAP wave drift.

The models live in :mod:`dphil.model.wind`, :mod:`dphil.model.waves` and
:mod:`dphil.model.current`; this module joins them into one realisation (:class:`Environment`)
and re-exports their names.  The paper (Section 5) says only "the NORSOK wind and the JONSWAP
wave spectrums" (wind from 180 deg, 15.3 m/s, sea state 6); the details (docs/environment.md):

* wind: NORSOK N-003 gusts u_g(t) along the mean direction, added to the mean speed; loads
  from the relative wind with Blendermann's (1994) offshore supply vessel coefficients;
* waves: JONSWAP spectrum with the NORSOK peak period; only the second-order, slowly varying
  wave drift load is applied (Newman's approximation, reflection coefficient from Ursell's
  fixed-barrier solution). First-order (wave-frequency) loads are not modelled: a DP controller
  filters them out of its feedback and they do not drive the station-keeping thrust;
* current (optional) and scenario events (squalls, sea-state and current changes,
  :mod:`dphil.model.events`): applied by :meth:`Environment.with_events`; the current's load
  is the ship's damping of the velocity through the water (:class:`CurrentLoad`).

Conventions (NED, SI): x north, y east, heading psi clockwise from north; body x forward,
y starboard, yaw moment N positive bow-to-starboard. Every direction_deg is the direction the
wind / waves / current comes FROM, 0 = from north, 90 = from east.

Random numbers are drawn at construction; time-only quantities are precomputed on the grid,
so that :meth:`Environment.force` is a few dozen float operations.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np

from dphil.model.current import CurrentLoad, CurrentParams
from dphil.model.schedule import EventSchedule
from dphil.model.series import sum_cos, wave_series
from dphil.model.ship import ShipParams
from dphil.model.waves import (
    G_MPS2,
    WaveDriftParams,
    WaveParams,
    jonswap_spectrum,
    norsok_peak_period,
    ursell_reflection,
    vary_sea,
)
from dphil.model.wind import (
    BlendermannCoefficients,
    WindParams,
    blendermann_load,
    norsok_mean_wind_speed,
    norsok_wind_spectrum,
    vary_wind,
)

__all__ = [
    "G_MPS2", "BlendermannCoefficients", "CurrentParams", "Environment", "EnvironmentParams",
    "WaveDriftParams", "WaveParams", "WindParams", "blendermann_load", "jonswap_spectrum",
    "norsok_mean_wind_speed", "norsok_peak_period", "norsok_wind_spectrum", "ursell_reflection",
]



@dataclass(frozen=True)
class EnvironmentParams:
    """All environment parameters; defaults are the paper's Section 5 case."""

    wind: WindParams = field(default_factory=WindParams)
    waves: WaveParams = field(default_factory=WaveParams)
    current: CurrentParams = field(default_factory=CurrentParams)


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
        if not duration_s >= 0.0:
            raise ValueError(f"duration_s must be >= 0, got {duration_s!r}")
        if not 0.0 < dt_s < math.inf:
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        wind, waves = params.wind, params.waves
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
        self._init_wind(wind_pos, wind_phase)
        self._init_waves(wave_pos, wave_phase)
        self._init_step_constants()

    def _init_wind(self, wind_pos: np.ndarray, wind_phase: np.ndarray) -> None:
        """Wind: log-spaced bands, one random frequency per band; the gust series on the grid."""
        wind = self.params.wind
        edges = np.geomspace(wind.f_min_hz, wind.f_max_hz, wind.n_components + 1)
        df = np.diff(edges)
        self.wind_f_hz = edges[:-1] + wind_pos * df
        self._wind_df = df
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

    def _init_waves(self, wave_pos: np.ndarray, wave_phase: np.ndarray) -> None:
        """Waves: equal bands, one random frequency per band; elevation and drift envelope."""
        waves = self.params.waves
        self.tp_s = waves.tp_used_s
        w_edges = np.linspace(waves.omega_min_radps, waves.omega_max_radps, waves.n_components + 1)
        dw = np.diff(w_edges)
        self.wave_omega_radps = w_edges[:-1] + wave_pos * dw
        self._wave_dw = dw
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

    def _init_step_constants(self) -> None:
        """Per-step constants as plain floats (fast scalar code in force())."""
        wind, waves = self.params.wind, self.params.waves
        b = math.radians(wind.direction_deg)
        self._wind_to_n = -math.cos(b)  # unit vector of the air velocity (wind goes TO)
        self._wind_to_e = -math.sin(b)
        bw = math.radians(waves.direction_deg)
        self._wave_from_cos = math.cos(bw)
        self._wave_from_sin = math.sin(bw)
        c = wind.coefficients
        a_f, a_l = wind.frontal_area_m2, wind.lateral_area_m2
        self._wind_args = (wind.air_density_kgpm3, a_f, a_l, wind.length_overall_m,
                           wind.lateral_centroid_x_m, c.cd_l_af_bow * a_f / a_l,
                           c.cd_l_af_stern * a_f / a_l, c)
        d = waves.drift
        self._drift_x_m = d.bow_reflection_factor * d.beam_m
        self._drift_y_m = d.waterline_length_m
        self._drift_n_m2 = d.yaw_coefficient * d.waterline_length_m**2
        cur = self.params.current
        bc = math.radians(cur.direction_deg)
        self.current_ned_mps = (-cur.speed_mps * math.cos(bc), -cur.speed_mps * math.sin(bc))
        self._speed_list: list[float] = self.wind_speed_mps.tolist()
        self._env_list: list[float] = self.drift_envelope_npm.tolist()
        self._n_grid = self.n_steps + 1
        self._current: CurrentLoad | None = None  # bound by with_events

    def with_events(self, schedule: EventSchedule, ship: ShipParams) -> Environment:
        """This realisation under ``schedule``'s squalls, sea states and current (its load on a
        ship of ``ship``'s damping); ``self`` if nothing changes.  Other steps keep their bits."""
        if not (schedule.has_wind or schedule.has_sea or schedule.has_current):
            return self
        env = copy.copy(self)  # shares the stationary arrays; the varied ones are new
        t = self.t_s
        if schedule.has_wind:
            env.gust_mps, env.wind_speed_mps = vary_wind(
                self.params.wind, t, schedule.wind_mps.on(t), self.wind_f_hz,
                self.wind_phase_rad, self._wind_df, self.gust_mps, self.wind_speed_mps)
            env._speed_list = env.wind_speed_mps.tolist()
        if schedule.has_sea:
            env.wave_elevation_m, env.drift_envelope_npm = vary_sea(
                self.params.waves, t, schedule.hs_m.on(t), schedule.tp_s.on(t), self.tp_s,
                self.wave_omega_radps, self.wave_phase_rad, self._wave_dw, self.wave_reflection,
                self.wave_elevation_m, self.drift_envelope_npm)
            env._env_list = env.drift_envelope_npm.tolist()
        if schedule.has_current:
            env._current = CurrentLoad(schedule.current_n_mps.on(t).tolist(),
                                       schedule.current_e_mps.on(t).tolist(), ship)
        return env

    # -- precomputation helpers ---------------------------------------------------------------

    def _sum_cos(self, omega: np.ndarray, phase: np.ndarray, amp: np.ndarray) -> np.ndarray:
        """sum_i amp_i cos(omega_i t + phase_i) on the grid (dphil.model.series)."""
        return sum_cos(self.t_s, omega, phase, amp)

    def _wave_series(self, half_rho_g: float) -> tuple[np.ndarray, np.ndarray]:
        """Wave elevation at the origin and Newman slow-drift envelope on the grid."""
        slowly = self.params.waves.drift.slowly_varying
        amp = self.wave_amp_m
        eta, env = wave_series(self.t_s, self.wave_omega_radps, self.wave_phase_rad, amp,
                               amp * self.wave_reflection if slowly else None, half_rho_g)
        if not slowly:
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

    def force(self, step: int, psi_rad: float, u_mps: float, v_mps: float,
              r_rad_s: float = 0.0) -> tuple[float, float, float]:
        """Body-frame environmental load d_w = (X N, Y N, N N m) at t = step * dt_s.

        Sum of the wind load (relative wind from the ship's velocity over ground u, v and heading
        psi, NED, psi clockwise from north), the slowly varying wave drift load and, once bound
        by :meth:`with_events`, the current's load (:class:`CurrentLoad`, yaw rate r). Returns a
        tuple of three Python floats (cheaper than a numpy array; ``numpy.asarray`` it if
        needed). Raises IndexError outside steps 0..n_steps.
        """
        if not 0 <= step < self._n_grid:
            self._check(step)
        c = math.cos(psi_rad)
        s = math.sin(psi_rad)
        xw, yw, nw = self._wind(self._speed_list[step], c, s, u_mps, v_mps)
        xd, yd, nd = self._drift(self._env_list[step], c, s)
        if self._current is None:
            return xw + xd, yw + yd, nw + nd
        xc, yc, nc = self._current.load(step, c, s, u_mps, v_mps, r_rad_s)
        return xw + xd + xc, yw + yd + yc, nw + nd + nc

    def wind_speed(self, step: int) -> float:
        """Total wind speed (mean + gust) at step, m/s."""
        self._check(step)
        return self._speed_list[step]

    def wave_elevation(self, step: int) -> float:
        """First-order wave elevation at the NED origin at step, m."""
        self._check(step)
        return float(self.wave_elevation_m[step])

    def current_velocity_body(self, psi_rad: float, step: int = 0) -> tuple[float, float]:
        """Current velocity (u_c, v_c) in body axes at ``step``, m/s (the base current's,
        unless :meth:`with_events` bound a varying one). Zero by default."""
        c = math.cos(psi_rad)
        s = math.sin(psi_rad)
        if self._current is not None:
            self._check(step)
            return self._current.velocity_body(step, c, s)
        cn, ce = self.current_ned_mps
        return cn * c + ce * s, -cn * s + ce * c

    # -- summaries ------------------------------------------------------------------------------

    def gust_band_variance_m2ps2(self) -> float:
        """Integral of the NORSOK spectrum over the gust band (0 with gusts off), m^2/s^2."""
        wind = self.params.wind
        if not wind.gusts:
            return 0.0
        band = np.geomspace(wind.f_min_hz, wind.f_max_hz, 4001)
        spec = norsok_wind_spectrum(band, wind.mean_speed_mps, wind.reference_height_m)
        from scipy.integrate import trapezoid  # here: scipy costs 0.3 s to import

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
            "t_s": self.t_s, "wind_speed_mps": self.wind_speed_mps, "gust_mps": self.gust_mps,
            "wave_elevation_m": self.wave_elevation_m,
            "drift_envelope_npm": self.drift_envelope_npm,
            "wind_x_n": wind[:, 0], "wind_y_n": wind[:, 1], "wind_n_nm": wind[:, 2],
            "drift_x_n": drift[:, 0], "drift_y_n": drift[:, 1], "drift_n_nm": drift[:, 2],
            "drift_north_n": drift_n, "drift_east_n": drift_e,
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
            "mean_wind_x_n": xw, "mean_wind_y_n": yw, "mean_wind_n_nm": nw,
            "mean_drift_x_n": xd, "mean_drift_y_n": yd, "mean_drift_n_nm": nd,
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
