"""Tests for dphil.model.environment: spectra, realisations, sign conventions, API contract."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.model.environment import (
    CurrentParams,
    Environment,
    EnvironmentParams,
    WaveParams,
    WindParams,
    jonswap_spectrum,
    norsok_peak_period,
    norsok_wind_spectrum,
    ursell_reflection,
)
from tests.support.examples import examples

SHORT_S = 20.0  # duration for tests that only need a few steps


def _wind_only(**wind_kw: object) -> EnvironmentParams:
    """Paper wind without gusts, calm sea."""
    return EnvironmentParams(
        wind=WindParams(gusts=False, **wind_kw),  # type: ignore[arg-type]
        waves=WaveParams(hs_m=0.0),
    )


def _waves_only(**wave_kw: object) -> EnvironmentParams:
    return EnvironmentParams(
        wind=WindParams(mean_speed_mps=0.0, gusts=False),
        waves=WaveParams(**wave_kw),  # type: ignore[arg-type]
    )


@pytest.fixture(scope="module")
def paper_env() -> Environment:
    return Environment(EnvironmentParams(), seed=7, duration_s=60.0)


# --- spectra and formulas -------------------------------------------------------------------


def test_norsok_wind_spectrum_hand_values() -> None:
    # U10 = 15.3, z = 10, f = 0.01 Hz: (U/10)^2 = 2.3409 -> S0 = 749.088;
    # f~ = 1.72 * 1.53^-0.75 = 1.250299; (1 + f~^0.468)^(5/1.404) = 2.110203^3.561254 = 14.2890
    assert norsok_wind_spectrum(0.0, 15.3) == pytest.approx(749.088, rel=1e-9)
    assert norsok_wind_spectrum(0.01, 15.3) == pytest.approx(749.088 / 14.2890, rel=1e-4)
    # z = 20 m, f = 0.1 Hz: S0 = 749.088 * 2^0.45 = 1023.28; f~ = 17.2 * 2^(2/3) * 0.726918
    # = 19.8474; (1 + 19.8474^0.468)^3.561254 = 5.04888^3.561254 = 319.31
    assert norsok_wind_spectrum(0.1, 15.3, 20.0) == pytest.approx(1023.28 / 319.31, rel=1e-3)
    # high-frequency tail ~ f^-5/3
    s1, s2 = norsok_wind_spectrum(np.array([10.0, 80.0]), 15.3)
    assert math.log(s1 / s2) / math.log(8.0) == pytest.approx(5.0 / 3.0, rel=0.05)


def test_norsok_peak_period() -> None:
    # 5^0.54 = exp(0.54 ln 5) = 2.38477 -> 4.883 + 2.68 * 2.38477 = 11.2742
    assert norsok_peak_period(5.0) == pytest.approx(11.2742, abs=1e-3)
    assert norsok_peak_period(0.0) == pytest.approx(4.883)
    assert WaveParams(hs_m=5.0).tp_used_s == pytest.approx(11.2742, abs=1e-3)
    assert WaveParams(hs_m=5.0, tp_s=0.0).tp_used_s == pytest.approx(11.2742, abs=1e-3)
    assert WaveParams(hs_m=5.0, tp_s=9.0).tp_used_s == 9.0


@pytest.mark.parametrize(
    ("hs_m", "tp_s", "gamma"), [(5.0, 11.27, 3.3), (2.0, 7.0, 1.0), (8.0, 14.0, 5.0)]
)
def test_jonswap_m0_is_hs2_over_16(hs_m: float, tp_s: float, gamma: float) -> None:
    from scipy.integrate import quad  # 1 s to import: here, not when the tests are collected

    m0, _ = quad(lambda w: float(jonswap_spectrum(w, hs_m, tp_s, gamma)), 0.05, 10.0, limit=400)
    assert m0 == pytest.approx(hs_m**2 / 16.0, rel=0.03)


def test_discrete_wave_amplitudes_keep_m0() -> None:
    env = Environment(_waves_only(), seed=3, duration_s=1.0)
    assert np.sum(env.wave_amp_m**2) / 2.0 == pytest.approx(5.0**2 / 16.0, rel=0.03)


def test_scaled_bessel_functions_equal_scipys() -> None:
    """The quadratures that replace scipy.special (0.2 s to import) in the wave model."""
    from scipy.special import i1, i1e, k1, k1e

    from dphil.model.waves import X_LARGE, bessel_i1e, bessel_k1e

    x = np.geomspace(1e-6, X_LARGE, 3001)
    assert np.allclose(bessel_i1e(x), i1e(x), rtol=1e-13, atol=0.0)
    assert np.allclose(bessel_k1e(x), k1e(x), rtol=1e-13, atol=0.0)
    w = np.sqrt(np.geomspace(1e-20, 60.0, 500) * 9.81 / 4.0)  # kd 1e-20..60 at d = 4 m
    kd = w**2 / 9.81 * 4.0
    a = math.pi * i1(kd)
    assert np.allclose(ursell_reflection(w, 4.0), a / np.sqrt(a * a + k1(kd) ** 2),
                       rtol=1e-10, atol=1e-300)
    r = ursell_reflection(np.array([0.0, np.nan, np.inf, 1e3]), 4.0)
    assert r[0] == 0.0 and np.isnan(r[1]) and r[2] == 1.0 and r[3] == 1.0  # scipy: NaN at 1e3


def test_ursell_reflection_limits() -> None:
    d = 5.0
    w_small = 0.1  # kd = 0.0051: R ~ pi (kd)^2 / 2
    kd = w_small**2 / 9.81 * d
    assert ursell_reflection(w_small, d) == pytest.approx(math.pi * kd**2 / 2.0, rel=0.02)
    assert ursell_reflection(5.0, d) > 0.999
    r = ursell_reflection(np.linspace(0.1, 4.0, 50), d)
    assert np.all(np.diff(r) > 0.0) and np.all((r > 0.0) & (r < 1.0))


# --- realisations --------------------------------------------------------------------------


def test_gust_variance_matches_spectrum_integral() -> None:
    params = EnvironmentParams(waves=WaveParams(hs_m=0.0, n_components=1))
    variances = []
    for seed in (1, 2, 3):
        env = Environment(params, seed=seed, duration_s=40_000.0, dt_s=0.5)
        variances.append(np.var(env.gust_mps))
        band = env.gust_band_variance_m2ps2()
        assert np.sum(env.wind_amp_mps**2) / 2.0 == pytest.approx(band, rel=0.05)
    assert float(np.mean(variances)) == pytest.approx(band, rel=0.15)
    assert float(np.mean(env.wind_speed_mps)) == pytest.approx(15.3, abs=0.3)


def test_newman_envelope_mean_matches_mean_drift() -> None:
    env = Environment(_waves_only(), seed=5, duration_s=6_000.0, dt_s=0.25)
    assert np.all(env.drift_envelope_npm >= 0.0)
    assert float(np.mean(env.drift_envelope_npm)) == pytest.approx(env.mean_drift_npm, rel=0.15)
    still = Environment(
        _waves_only(drift=replace(WaveParams().drift, slowly_varying=False)),
        seed=5,
        duration_s=10.0,
    )
    assert np.all(still.drift_envelope_npm == still.mean_drift_npm)


def test_determinism_same_and_different_seed() -> None:
    a = Environment(EnvironmentParams(), seed=42, duration_s=SHORT_S)
    b = Environment(EnvironmentParams(), seed=42, duration_s=SHORT_S)
    c = Environment(EnvironmentParams(), seed=43, duration_s=SHORT_S)
    for name in ("wind_speed_mps", "wave_elevation_m", "drift_envelope_npm"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
        assert not np.array_equal(getattr(a, name), getattr(c, name))
    for k in (0, 500, a.n_steps):
        assert a.force(k, 2.4, 0.3, -0.1) == b.force(k, 2.4, 0.3, -0.1)


def test_gust_flag_does_not_change_wave_realisation() -> None:
    on = Environment(EnvironmentParams(), seed=9, duration_s=SHORT_S)
    off = Environment(EnvironmentParams(wind=WindParams(gusts=False)), seed=9, duration_s=SHORT_S)
    assert np.array_equal(on.drift_envelope_npm, off.drift_envelope_npm)
    assert np.all(off.wind_speed_mps == 15.3)


# --- sign conventions -----------------------------------------------------------------------


def test_head_wind_pushes_aft_and_stern_wind_pushes_ahead() -> None:
    env = Environment(_wind_only(), seed=0, duration_s=SHORT_S)  # wind from 180 (south)
    x, y, n = env.force(0, math.pi, 0.0, 0.0)  # heading south: wind from ahead
    assert x < 0.0 and abs(y) < 1e-6 * abs(x) and abs(n) < 1e-6 * abs(x) * 76.2
    x, _, _ = env.force(0, 0.0, 0.0, 0.0)  # heading north: wind from astern
    assert x > 0.0


def test_beam_wind_from_starboard_pushes_to_port() -> None:
    env = Environment(_wind_only(), seed=0, duration_s=SHORT_S)
    _, y_stbd, _ = env.force(0, math.radians(90.0), 0.0, 0.0)  # heading east: wind on starboard
    _, y_port, _ = env.force(0, math.radians(270.0), 0.0, 0.0)
    assert y_stbd < 0.0 < y_port
    assert y_port == pytest.approx(-y_stbd, rel=1e-9)


def test_bow_quartering_wind_turns_bow_downwind() -> None:
    env = Environment(_wind_only(), seed=0, duration_s=SHORT_S)
    x, y, n = env.force(0, math.radians(140.0), 0.0, 0.0)  # wind 40 deg off the starboard bow
    assert x < 0.0 and y < 0.0 and n < 0.0
    xm, ym, nm = env.force(0, math.radians(220.0), 0.0, 0.0)  # mirror: 40 deg off port bow
    assert (xm, ym, nm) == pytest.approx((x, -y, -n), rel=1e-9)


def test_ship_speed_gives_relative_head_wind() -> None:
    env = Environment(_wind_only(mean_speed_mps=0.0), seed=0, duration_s=SHORT_S)
    x, y, _ = env.force(0, 1.0, 2.0, 0.0)  # calm air, ship moving ahead
    assert x < 0.0 and abs(y) < 1e-9
    _, y, _ = env.force(0, 1.0, 0.0, 1.0)  # moving to starboard
    assert y < 0.0


def test_drift_rotates_with_heading() -> None:
    env = Environment(_waves_only(direction_deg=180.0), seed=11, duration_s=SHORT_S)
    env2 = Environment(_waves_only(direction_deg=180.0 + 70.0), seed=11, duration_s=SHORT_S)
    k = 300
    for psi_deg in (0.0, 30.0, 140.0, 200.0, 275.0):
        psi = math.radians(psi_deg)
        f1 = env.force(k, psi, 0.0, 0.0)
        # rotating both waves and ship by the same angle leaves the body load unchanged
        f2 = env2.force(k, psi + math.radians(70.0), 0.0, 0.0)
        assert f2 == pytest.approx(f1, rel=1e-9, abs=1e-3)
        # the earth-frame drift force points down-wave (toward north for waves from south)
        north = f1[0] * math.cos(psi) - f1[1] * math.sin(psi)
        assert north > 0.0
    x, y, n = env.force(k, math.pi, 0.0, 0.0)  # head seas
    assert x < 0.0 and abs(y) < 1e-9 * abs(x) and abs(n) < 1e-9 * abs(x) * 76.2
    _, y, n = env.force(k, math.radians(140.0), 0.0, 0.0)  # 40 deg off starboard bow
    assert y < 0.0 and n < 0.0  # pushed to port, turned toward beam seas


def test_current_velocity_body() -> None:
    params = EnvironmentParams(current=CurrentParams(speed_mps=1.0, direction_deg=0.0))
    env = Environment(params, seed=0, duration_s=1.0)
    assert env.current_velocity_body(0.0) == pytest.approx((-1.0, 0.0), abs=1e-12)
    assert env.current_velocity_body(math.pi / 2) == pytest.approx((0.0, 1.0), abs=1e-12)
    assert Environment(EnvironmentParams(), 0, 1.0).current_velocity_body(0.3) == (0.0, 0.0)


# --- API contract ---------------------------------------------------------------------------


def test_out_of_range_raises(paper_env: Environment) -> None:
    n = paper_env.n_steps
    assert n == 6000
    paper_env.force(n, 0.0, 0.0, 0.0)  # last grid point is valid
    for bad in (n + 1, -1):
        with pytest.raises(IndexError, match="outside the precomputed grid"):
            paper_env.force(bad, 0.0, 0.0, 0.0)
    with pytest.raises(IndexError):
        paper_env.wind_speed(n + 1)


def test_invalid_parameters() -> None:
    with pytest.raises(ValueError, match="first-order wave forces are not modelled"):
        WaveParams(first_order_forces=True)  # refused on load, not when the run starts
    with pytest.raises(ValueError):
        WindParams(f_min_hz=1.0, f_max_hz=0.5)
    with pytest.raises(ValueError):
        WaveParams(hs_m=-1.0)


def test_force_is_sum_of_parts_and_tuple(paper_env: Environment) -> None:
    k, psi, u, v = 1234, 2.2, 0.4, -0.2
    f = paper_env.force(k, psi, u, v)
    assert isinstance(f, tuple) and len(f) == 3 and all(isinstance(x, float) for x in f)
    w = paper_env.wind_force(k, psi, u, v)
    d = paper_env.drift_force(k, psi)
    assert f == pytest.approx(tuple(a + b for a, b in zip(w, d, strict=True)), rel=1e-12)
    assert paper_env.wind_speed(k) == paper_env.wind_speed_mps[k]


def test_paper_case_magnitudes(paper_env: Environment) -> None:
    d = paper_env.describe(140.0)
    assert d["tp_s"] == pytest.approx(11.274, abs=1e-3)
    assert 1e4 <= abs(d["mean_wind_x_n"]) <= 1e5
    assert 1e4 <= abs(d["mean_wind_y_n"]) <= 1e5
    assert 1e5 <= abs(d["mean_wind_n_nm"]) <= 1e6
    assert 1e4 <= math.hypot(d["mean_drift_x_n"], d["mean_drift_y_n"]) <= 5e4
    # 2 x 500 kN mains, ~4 x 130 kN lateral thrusters hold the mean load with margin
    assert abs(d["mean_wind_y_n"] + d["mean_drift_y_n"]) < 0.5 * 4 * 130e3
    series = paper_env.series(140.0)
    assert series["wind_speed_mps"].shape == (paper_env.n_steps + 1,)
    assert np.all(np.isfinite(series["drift_earth_magnitude_n"]))


@settings(max_examples=examples(200), deadline=None)
@given(
    step=st.integers(0, 6000),
    psi=st.floats(-20.0, 20.0),
    u=st.floats(-3.0, 3.0),
    v=st.floats(-3.0, 3.0),
)
def test_force_finite_and_bounded(
    paper_env: Environment, step: int, psi: float, u: float, v: float
) -> None:
    f = paper_env.force(step, psi, u, v)
    assert all(math.isfinite(x) for x in f)
    assert abs(f[0]) < 1e6 and abs(f[1]) < 2e6 and abs(f[2]) < 1e8


def test_a_sea_steeper_than_the_dnv_limit_is_refused() -> None:
    # Hs 15 m at Tp 3 s: Hs / lambda_p = 15 / 14.05 = 1.07, a sea that cannot exist
    from dphil.config import FieldError

    with pytest.raises(FieldError, match=r"Hs / lambda_p = 1\.07 .*allowed up to 1/15") as err:
        WaveParams(hs_m=15.0, tp_s=3.0)
    assert err.value.key == "tp_s"
    assert "hs_m <= 0.937 m at this Tp, or tp_s >= 12 s for this Hs" in err.value.allowed
    WaveParams(hs_m=0.936, tp_s=3.0)  # just inside the limit (0.9368 m)
    WaveParams(hs_m=15.0, tp_s=12.1)  # long enough
    WaveParams(hs_m=15.0)  # the NORSOK Tp of 15 m (16.5 s): 1/28


def test_precomputation_in_two_threads_is_bit_identical_to_one(monkeypatch) -> None:
    from dphil.model import series

    monkeypatch.setattr(series, "PRECOMPUTE_THREADS", 1)
    one = Environment(EnvironmentParams(), seed=5, duration_s=100.0)
    monkeypatch.setattr(series, "PRECOMPUTE_THREADS", 2)
    two = Environment(EnvironmentParams(), seed=5, duration_s=100.0)
    assert one.n_steps > 2 * series.TIME_CHUNK  # several blocks
    for name in ("gust_mps", "wave_elevation_m", "drift_envelope_npm"):
        assert getattr(one, name).tobytes() == getattr(two, name).tobytes(), name
