"""A candump log of an in-process simulation: every message encoded as the frame its sender's
codec would put on the bus, stamped with sim time.  Lets ``dphil busload`` analyse a simulation
and lets tests compare a simulation frame by frame with a HIL run."""

from __future__ import annotations

from pathlib import Path

import can

from dphil.canbus.codec import Codec
from dphil.protocol.messages import Message


class FrameTap:
    """A transport tap (``tap(k, sender, msg)``) writing encoded frames to a candump log."""

    def __init__(self, path: Path, dt_s: float, channel: str = "vcan0") -> None:
        self.dt = dt_s
        self.writer = can.CanutilsLogWriter(path, channel=channel)
        self.codecs: dict[str, Codec] = {}  # one per sender: its own alive counters
        self.frames = 0

    def __call__(self, k: int, sender: str, msg: Message) -> None:
        codec = self.codecs.get(sender)
        if codec is None:
            codec = self.codecs[sender] = Codec.from_dbc()
        self.writer.on_message_received(codec.encode(msg, k * self.dt))
        self.frames += 1

    def close(self) -> None:
        """Flush and close the log."""
        self.writer.stop()
