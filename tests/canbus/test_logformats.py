"""dphil hil --log-format: every format holds the same frames as the candump log, read back
with python-can's own readers."""

from __future__ import annotations

from dataclasses import replace

import can
import pytest

from dphil.canbus.logformats import LOG_FORMATS, log_name
from dphil.run.hil import HilOptions, run_hil


def _frames(path):
    return [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(path))
            if not m.is_error_frame]


@pytest.fixture(scope="module")
def candump_run(paper, tmp_path_factory):
    sc = replace(paper, run=replace(paper.run, duration_s=1.0))
    out = tmp_path_factory.mktemp("candump")
    run_hil(sc, HilOptions(), out)
    return sc, _frames(out / "bus.log")


@pytest.mark.parametrize("fmt", sorted(set(LOG_FORMATS) - {"candump"}))
def test_every_log_format_holds_the_candump_frames(fmt, candump_run, tmp_path):
    sc, reference = candump_run
    run_hil(sc, HilOptions(log_format=fmt), tmp_path)
    path = tmp_path / log_name(fmt)
    assert path.exists() and not (tmp_path / "bus.log").exists()
    assert len(reference) > 100 and _frames(path) == reference


def test_a_channel_name_ending_in_many_digits_still_makes_a_blf(candump_run, tmp_path):
    """python-can numbers a BLF frame's channel from the trailing digits of its name: a
    private channel `dphil-777777` must not overflow BLF's 16-bit channel field."""
    sc, reference = candump_run
    run_hil(sc, HilOptions(channel="dphil-777777", log_format="blf"), tmp_path)
    assert _frames(tmp_path / "bus.blf") == reference
