"""A python-can interface that behaves like hardware for the safety tests: dphil sees an
interface other than ``virtual``/``vcan*`` (so it reaches hardware), and every frame sent is
appended to $DPHIL_RECORD_FILE (candump-like ``ID#DATA`` lines, flushed at once) so that a test
can read what left a process even after it was killed.  Delivery is python-can's virtual bus.
While the file $DPHIL_RECORD_HOLD_FILE exists (up to 30 s), every send waits, as on a bus whose
transmit queue is full: a test can hold a process inside its stop sequence while it signals it.

Register it with :func:`register` (in-process) or run :data:`LAUNCH` with ``python -c``."""

from __future__ import annotations

import os
import time
from typing import Any

import can
from can.interfaces.virtual import VirtualBus

NAME = "dphil_recording"


class RecordingBus(VirtualBus):
    """VirtualBus that records what is sent."""

    def __init__(self, channel: Any = None, **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        path = os.environ.get("DPHIL_RECORD_FILE")
        self._record = open(path, "a", buffering=1) if path else None  # noqa: SIM115
        self._hold = os.environ.get("DPHIL_RECORD_HOLD_FILE")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._hold is not None:
            deadline = time.monotonic() + 30.0
            while os.path.exists(self._hold) and time.monotonic() < deadline:
                time.sleep(0.001)
        super().send(msg, timeout)
        if self._record is not None:
            self._record.write(f"{msg.arbitration_id:03X}#{bytes(msg.data).hex()}\n")

    def shutdown(self) -> None:
        if self._record is not None:
            self._record.close()
            self._record = None
        super().shutdown()


def register() -> None:
    """Make ``interface="dphil_recording"`` available to python-can in this process."""
    import can.util

    can.interfaces.BACKENDS[NAME] = (__name__, "RecordingBus")
    valid = frozenset({*can.interfaces.VALID_INTERFACES, NAME})
    can.interfaces.VALID_INTERFACES = valid
    can.util.VALID_INTERFACES = valid  # python-can's config check holds its own reference


def main_with_stand_in_plant(argv: list[str], channel: str) -> int:
    """``dphil ARGV`` with the interface registered and a stand-in plant on ``channel`` (the
    ship at rest at the start point, measured every 10 ms), so that a controller commands."""
    import threading
    import time

    from dphil.canbus.codec import Codec
    from dphil.cli.main import main
    from dphil.protocol.messages import PositionMeasurement

    register()
    plant = can.Bus(interface="virtual", channel=channel)
    enc = Codec.from_dbc()

    def measure() -> None:
        while True:
            plant.send(enc.encode(PositionMeasurement(0.0, 0.0, 156.0)))
            time.sleep(0.01)

    threading.Thread(target=measure, daemon=True).start()
    return main(argv)


#: ``python -c LAUNCH CHANNEL ARGS...`` runs ``dphil ARGS...`` with the interface registered
#: and a stand-in plant measuring on CHANNEL.
LAUNCH = ("import sys; from tests.support.recording_bus import main_with_stand_in_plant as m; "
          "sys.exit(m(sys.argv[2:], sys.argv[1]))")
