"""Every scenarios/*.toml loads; calm and storm run 10 s with finite results."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from dphil.run.sim import simulate
from dphil.scenario import load_scenario, scenario_path

SCENARIOS = sorted((Path(__file__).resolve().parents[2] / "scenarios").glob("*.toml"))


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_scenario_file_loads(path):
    sc = load_scenario(str(path))
    assert sc.name == path.stem and sc.description
    assert scenario_path(path.stem).resolve() == path.resolve()  # also packaged by name


@pytest.mark.parametrize("name", ["calm", "storm"])
def test_short_run_is_finite(name):
    s = simulate(load_scenario(name), "self", duration_s=10.0).summary()
    assert s["bounded"]["finite"]
    assert s["total_transmissions"] > 0
    vals = [*s["metrics"]["mae"].values(), *s["metrics"]["station_keeping"].values()]
    assert all(math.isfinite(v) for v in vals)
