"""dphil.canbus.buslog: the candump log of an in-process run (its lines are checked against
python-can's writer in tests/run/test_sim.py); here, what a failing disk gives."""

from __future__ import annotations

import errno
from pathlib import Path

import pytest

from dphil.canbus.buslog import FrameTap
from dphil.protocol.messages import Command


def test_a_full_disk_under_the_buffer_names_the_log():
    """/dev/full takes the open and fails the first write that reaches it (ENOSPC): the
    error, raised where the run is, names the log (it named no file)."""
    tap = FrameTap(Path("/dev/full"), 0.01)
    with pytest.raises(OSError) as caught:
        for k in range(100_000):  # more than the buffer holds
            tap(k, "controller", Command("p1", 0.5))
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == "/dev/full"


def test_a_full_disk_at_close_names_the_log():
    """A short run's frames all fit in the buffer: the close writes them, and fails so."""
    tap = FrameTap(Path("/dev/full"), 0.01)
    tap(0, "controller", Command("p1", 0.5))
    with pytest.raises(OSError) as caught:
        tap.close()
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == "/dev/full"
