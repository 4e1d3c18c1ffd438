"""The environment model split into wind, waves and current modules: every old name still
imports from dphil.model.environment, and one realisation equals the values the single-module
code (before the split) produced, to the last bit or two of numpy's cos on this CPU."""

from __future__ import annotations

import inspect

import numpy as np

import dphil.model.current as current
import dphil.model.environment as environment
import dphil.model.waves as waves
import dphil.model.wind as wind
from dphil.model.environment import Environment, EnvironmentParams


def test_old_names_still_import_from_environment() -> None:
    for module in (wind, waves, current):
        for name in module.__all__:
            if name in environment.__all__:
                assert getattr(environment, name) is getattr(module, name), name
    assert {"Environment", "EnvironmentParams", "WindParams", "WaveParams", "CurrentParams",
            "WaveDriftParams", "BlendermannCoefficients", "G_MPS2", "jonswap_spectrum",
            "norsok_peak_period", "norsok_wind_spectrum", "norsok_mean_wind_speed",
            "ursell_reflection", "blendermann_load"} <= set(environment.__all__)


def test_modules_and_init_are_short() -> None:
    for module in (environment, wind, waves, current):
        assert len(inspect.getsource(module).splitlines()) < 400, module.__name__
    for name, fn in inspect.getmembers(Environment, inspect.isfunction):
        assert len(inspect.getsource(fn).splitlines()) < 60, name


def test_realisation_is_bit_identical_to_before_the_split() -> None:
    e = Environment(EnvironmentParams(), seed=3, duration_s=50.0)
    assert e.n_steps == 5000
    # from the single-module environment.py (seed 3, 50 s, dt 0.01), recorded on a CPU with
    # AVX-512, where numpy's cos is its own SIMD code; elsewhere it is glibc's, and the two differ
    # in the last bit of some values (docs/environment.md): equal to 1e-14 here, bit for bit on
    # one machine (test_environment.py)
    expected = {
        "gust_mps": (-4.3358302734375, 1.068122535215896, -7377.421429148577),
        "wind_speed_mps": (10.9641697265625, 16.368122535215896, 69137.87857085143),
        "wave_elevation_m": (-0.49458086820617964, 1.5950952147697335, -180.40017681103393),
    }
    for name, (at_1234, last, total) in expected.items():
        a = getattr(e, name)
        assert np.allclose([a[1234], a[-1], np.sum(a)], [at_1234, last, total],
                           rtol=1e-14, atol=0.0), name
        assert float(a[1234]) != 0.0 and np.ptp(a) > 0.1, name  # not a flat series
    # the drift uses Ursell's reflection, whose Bessel functions are now numpy quadratures
    # (not scipy.special's): equal to 1e-14
    a = e.drift_envelope_npm
    assert np.allclose([a[1234], a[-1], np.sum(a), e.mean_drift_npm],
                       [80.38231868026196, 249.0108695987267, 4981653.831670143,
                        900.8848658414947], rtol=1e-14, atol=0.0)
    assert e.mean_wind_speed_mps == 15.3
