"""dphil.canbus.buslog: the candump log of an in-process run (its lines are checked against
python-can's writer in tests/run/test_sim.py); here, what a failing disk gives."""

from __future__ import annotations

import errno
from pathlib import Path

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.canbus.buslog import CandumpWriter, FrameTap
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


_FRAMES = st.builds(
    can.Message,
    timestamp=st.one_of(st.none(), st.floats(0.0, 1e6)),
    arbitration_id=st.integers(0, 0x7FF), is_extended_id=st.just(False),
    data=st.binary(max_size=8), is_remote_frame=st.booleans(), is_error_frame=st.booleans(),
    is_rx=st.booleans(), channel=st.sampled_from([None, "vcan0"]),
) | st.builds(
    can.Message,
    timestamp=st.floats(0.0, 1e6), arbitration_id=st.integers(0, 0x1FFFFFFF),
    is_extended_id=st.just(True), is_fd=st.just(True), data=st.binary(max_size=64),
    bitrate_switch=st.booleans(), error_state_indicator=st.booleans(), is_rx=st.booleans(),
)


@given(st.lists(_FRAMES, max_size=12), st.sampled_from(["vcan0", "0"]))
@settings(max_examples=50)
def test_candump_writer_writes_python_cans_lines(tmp_path_factory, frames, channel):
    """CandumpWriter's lines are CanutilsLogWriter's, byte for byte, where a frame's channel
    is the writer's (or none); error, remote, FD, received and sent frames."""
    d = tmp_path_factory.mktemp("candump")
    frames = [can.Message(**{**_fields(m), "channel": None if m.channel is None else
                             (f"can{channel}" if channel.isdigit() else channel)})
              for m in frames]
    ours, theirs = CandumpWriter(d / "a.log", channel=channel), \
        can.CanutilsLogWriter(d / "b.log", channel=channel)
    for m in frames:
        ours.on_message_received(m)
        theirs.on_message_received(m)
    ours.stop()
    theirs.stop()
    assert (d / "a.log").read_bytes() == (d / "b.log").read_bytes()


def _fields(m: can.Message) -> dict:
    return {k: getattr(m, k) for k in ("timestamp", "arbitration_id", "is_extended_id",
                                       "is_remote_frame", "is_error_frame", "is_rx", "is_fd",
                                       "bitrate_switch", "error_state_indicator", "data")}


def test_a_private_channel_is_not_written(tmp_path):
    """A HIL run's frames carry its private channel's random name: not in the log."""
    w = CandumpWriter(tmp_path / "a.log", channel="vcan0")
    w.on_message_received(can.Message(timestamp=1.0, arbitration_id=0x101, data=b"\x01",
                                      is_extended_id=False, channel="dphil-3a81f0c2"))
    w.stop()
    assert (tmp_path / "a.log").read_text() == "(1.000000) vcan0 101#01 R\n"
