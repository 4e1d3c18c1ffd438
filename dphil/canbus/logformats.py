"""The bus-log formats a HIL run can write, as a registry (name -> file suffix and writer), the
way python-can's ``can.Logger`` maps suffixes to writers.

candump (``candump -L`` text, the default: can-utils' tools and ``dphil busload`` read it),
Vector ASC and BLF (CANalyzer / CANoe), PEAK TRC and python-can's CSV.  Every writer is
python-can's own, so a log is what python-can users and those tools expect.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can

from dphil.canbus.buslog import CandumpWriter


@dataclass(frozen=True)
class LogFormat:
    """One format: its file suffix and how to open its writer."""

    suffix: str
    open: Callable[[Path, str], can.Listener]  # (path, channel name) -> writer
    description: str


def _candump(path: Path, channel: str) -> can.Listener:
    return CandumpWriter(path, channel=channel)


class OnChannel(can.Listener):
    """A writer of a numbered-channel format (ASC, BLF, TRC) fed every frame on channel 1:
    python-can takes a channel number from the trailing digits of a channel name, and a
    private channel such as ``dphil-3a81234`` would give 81234, more than BLF's 16 bits."""

    def __init__(self, writer: can.Listener, number: int = 1) -> None:
        self.writer, self.number = writer, number

    def on_message_received(self, msg: can.Message) -> None:
        copy = can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                           is_extended_id=msg.is_extended_id,
                           is_remote_frame=msg.is_remote_frame,
                           is_error_frame=msg.is_error_frame, channel=self.number,
                           dlc=msg.dlc, data=msg.data, is_fd=msg.is_fd,
                           is_rx=msg.is_rx, bitrate_switch=msg.bitrate_switch,
                           error_state_indicator=msg.error_state_indicator)
        self.writer.on_message_received(copy)

    def stop(self) -> None:
        self.writer.stop()


#: name -> format; ``dphil hil --log-format NAME`` writes DIR/bus<suffix>
LOG_FORMATS: dict[str, LogFormat] = {
    "candump": LogFormat(".log", _candump, "candump -L text (can-utils)"),
    "asc": LogFormat(".asc", lambda p, _c: OnChannel(can.ASCWriter(p)),
                     "Vector ASCII (CANoe, CANalyzer)"),
    "blf": LogFormat(".blf", lambda p, _c: OnChannel(can.BLFWriter(p)),
                     "Vector binary logging format"),
    "trc": LogFormat(".trc", lambda p, _c: OnChannel(can.TRCWriter(p)), "PEAK-System trace"),
    "csv": LogFormat(".csv", lambda p, _c: can.CSVWriter(p), "python-can CSV"),
}


def log_name(fmt: str) -> str:
    """The bus log's file name in a run directory for format ``fmt`` (``bus.log`` ...)."""
    return "bus" + LOG_FORMATS[fmt].suffix


def open_writer(path: Path, channel: str) -> can.Listener:
    """The writer for ``path``, chosen by its suffix (candump for an unknown one)."""
    for fmt in LOG_FORMATS.values():
        if path.suffix.lower() == fmt.suffix:
            return fmt.open(path, channel)
    return _candump(path, channel)
