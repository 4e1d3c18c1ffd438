"""A candump log of an in-process simulation: every message encoded as the frame its sender's
codec would put on the bus, stamped with sim time.  Lets ``dphil busload`` analyse a simulation
and lets tests compare a simulation frame by frame with a HIL run.

The lines are the text python-can's ``CanutilsLogWriter`` writes (``candump -L``:
``(12.340000) vcan0 120#5A01...  R``), byte for byte, but formatted here: each sender has its
own :class:`Codec` (so its own E2E alive counter per CAN ID, as on a bus), whose compiled
encoders give the frame.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import can

from dphil.canbus.codec import Codec
from dphil.canbus.dbcfile import load_dbc
from dphil.protocol.messages import Message
from dphil.resources import dbc_path


def remove_cut(path: Path) -> None:
    """Remove a log that could not be written whole: the regular file it is (through a
    symlink: that file, which the open truncated, and the link), never a device."""
    if not path.is_file():  # (a device such as /dev/full, a FIFO, nothing)
        return
    with contextlib.suppress(OSError):
        path.resolve().unlink()
        if path.is_symlink():
            path.unlink()


#: the CAN ID field of an error frame in candump -L (CAN_ERR_FLAG | CAN_ERR_BUSERROR)
_ERROR_ID = "20000080"


def candump_line(stamp: str, channel: str, frame: can.Message) -> str:
    """One ``candump -L`` line as python-can's ``CanutilsLogWriter`` writes it (``stamp`` is
    the ``(seconds)`` field): error and remote frames, CAN FD, R(eceived) or T(ransmitted)."""
    if frame.is_error_frame:
        ident, eol = _ERROR_ID, "\n"
    else:
        ident = f"{frame.arbitration_id:08X}" if frame.is_extended_id else \
            f"{frame.arbitration_id:03X}"
        eol = " R\n" if frame.is_rx else " T\n"
    if frame.is_remote_frame:
        return f"{stamp} {channel} {ident}#R{eol}"
    flags = ""
    if frame.is_fd:  # as CanutilsLogWriter: "##" and the BRS (1) / ESI (2) flags
        bits = (1 if frame.bitrate_switch else 0) | (2 if frame.error_state_indicator else 0)
        flags = f"#{bits:X}"
    return f"{stamp} {channel} {ident}#{flags}{frame.data.hex().upper()}{eol}"


class CandumpWriter(can.CanutilsLogWriter):
    """python-can's candump writer (the same lines, the same time stamps), but every line on
    its own ``channel``: a frame's channel, a HIL run's private in-process one with a random
    name, would make two runs of the same scenario write different logs."""

    def __init__(self, file: Any, channel: str = "vcan0", **kwargs: Any) -> None:
        super().__init__(file, channel=channel, **kwargs)
        self.channel = f"can{channel}" if channel.isdigit() else channel

    def on_message_received(self, msg: can.Message) -> None:
        if self.last_timestamp is None:
            self.last_timestamp = msg.timestamp or 0.0
        ts = msg.timestamp
        if ts is None or ts < self.last_timestamp:
            ts = self.last_timestamp
        self.file.write(candump_line(f"({ts:f})", self.channel, msg))


class _Frame:
    """What the tap's codecs encode into: the fields of a ``can.Message`` a line needs."""

    __slots__ = ("arbitration_id", "data")
    is_extended_id = False
    is_fd = False

    def __init__(self, timestamp: float, arbitration_id: int, is_extended_id: bool, dlc: int,
                 data: bytearray) -> None:
        self.arbitration_id = arbitration_id
        self.data = data


#: the channel column of a log of a simulated bus (simulate's, and hil's on a private
#: in-process channel, whose random name would make two runs' logs differ)
SIM_CHANNEL = "vcan0"


class FrameTap:
    """A transport tap (``tap(k, sender, msg)``) writing encoded frames to a candump log."""

    def __init__(self, path: Path, dt_s: float, channel: str = SIM_CHANNEL) -> None:
        self.dt = dt_s
        self.channel = channel
        self.path = path
        self.file = open(path, "w", encoding="utf-8")  # noqa: SIM115 (closed by close())
        self._db: Any = load_dbc(dbc_path())
        self.codecs: dict[str, Codec] = {}  # per sender: its own alive counters
        self._first_ts: float | None = None
        self._k = -1
        self._stamp = ""
        self.frames = 0
        self._heads: dict[int, str] = {}  # " vcan0 101#" per standard ID

    def __call__(self, k: int, sender: str, msg: Message) -> None:
        try:  # (free in CPython 3.11 unless raised)
            if k != self._k:  # the time stamp of this step (CanutilsLogWriter's rules)
                ts = k * self.dt
                if self._first_ts is None:
                    self._first_ts = ts or 0.0
                if ts < self._first_ts:
                    ts = self._first_ts
                self._k = k
                self._stamp = f"({ts:f})"
            codec = self.codecs.get(sender)
            if codec is None:  # one DBC parse; each sender binds its own counters to it
                codec = self.codecs[sender] = Codec(self._db, frame=_Frame)
            frame = codec.encode(msg, k * self.dt)
            if type(frame) is _Frame:  # a classical frame of a standard ID, as encoders make
                head = self._heads.get(frame.arbitration_id)
                if head is None:
                    head = self._heads[frame.arbitration_id] = \
                        f" {self.channel} {frame.arbitration_id:03X}#"
                self.file.write(f"{self._stamp}{head}{frame.data.hex().upper()} R\n")
            else:  # the reference path's can.Message
                self.file.write(candump_line(self._stamp, self.channel, frame))
        except OSError as exc:  # a full disk under the buffer names no file: this one does
            self._failed(exc)
            raise
        self.frames += 1

    def _failed(self, exc: OSError) -> None:
        """The log could not be written: named in the error, and removed (cut inside a line,
        it would look like a log of the run's first part)."""
        if exc.filename is None:
            exc.filename = str(self.path)
        with contextlib.suppress(OSError, ValueError):  # its buffer fails again
            self.file.close()
        remove_cut(self.path)

    def close(self) -> None:
        """Flush and close the log (an OSError names it, and the log is removed)."""
        try:
            self.file.close()
        except OSError as exc:
            self._failed(exc)
            raise
