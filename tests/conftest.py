"""Fixtures shared by every test package (tests mirror dphil's layers: tests/<layer>/)."""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

from dphil.scenario import Scenario, load_scenario
from tests.support.examples import examples

# No test depends on timing: under load (CI beside other jobs) hypothesis's per-example
# deadline only produces flaky failures. DPHIL_HYPOTHESIS_PROFILE=dev brings it back.
# A suite without its own count draws examples(100) (tests/support/examples.py): a quarter in
# the default run, all in CI's thorough pass (DPHIL_HYPOTHESIS_PROFILE=thorough).
settings.register_profile("ci", deadline=None, max_examples=examples(100))
settings.register_profile("thorough", deadline=None, max_examples=100)
settings.register_profile("dev", deadline=200, max_examples=examples(100))
settings.load_profile(os.environ.get("DPHIL_HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def paper() -> Scenario:
    """The paper scenario (Section 5, eq. (39)), loaded once; it is frozen, so safe to share."""
    return load_scenario("paper")
