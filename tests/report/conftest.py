"""Fixtures of the report tests."""

from __future__ import annotations

import pytest

from dphil.run.sim import simulate


@pytest.fixture(scope="module")
def runs(paper):
    """The same 20-s run with its traces on disk and in memory."""
    disk = simulate(paper, "self", duration_s=20.0, seed=2)
    mem = simulate(paper, "self", duration_s=20.0, seed=2, stream_traces=False)
    return disk, mem
