"""The bus monitor of a HIL run: logs every frame (candump by default) and measures the bus load on
the bus itself, on sim time in lockstep."""

from __future__ import annotations

import contextlib
import copy
import logging
from pathlib import Path
from types import SimpleNamespace

import can

from dphil.busload.batch import BlockMeter
from dphil.busload.meter import BusLoadMeter, Names
from dphil.canbus.buslog import remove_cut
from dphil.canbus.codec import Codec
from dphil.canbus.logformats import open_writer
from dphil.canbus.port import BusPort, PortStats
from dphil.protocol.messages import Heartbeat, NodeId, PositionMeasurement, SimSync
from dphil.resources import dbc_path

log = logging.getLogger(__name__)


class Monitor(can.Listener):
    """Logs every frame on the bus (candump format) and feeds the bus-load meter (a block of
    frames at a time: read ``meter`` after :meth:`stop`).

    In lockstep runs (``dt_s`` given) frames are stamped with sim time, taken from the plant's
    SimSync frames, so that the log and the load figures are on the simulated time axis
    whatever the wall-clock speed: a frame sent in step k gets t_k.  The plant sends its
    step-k frames just before SimSync(k); they are held until that sync arrives.

    Received frames are never changed (the in-process bus hands every receiver the same
    read-only frame): a frame whose timestamp is not already its sim time is logged as a
    restamped copy.  dphil stamps lockstep frames with sim time when it sends them, so that
    copy is the exception (frames released by a delay fault, the plant's last frames).
    """

    def __init__(self, log_path: Path | None, channel: str, bitrate: int, stuffing: str,
                 dt_s: float | None = None) -> None:
        self.meter = BusLoadMeter(bitrate=bitrate, stuffing=stuffing,
                                  names=Names.from_dbc(dbc_path()))
        self._accounting = BlockMeter(self.meter)  # the stuffing of a block of frames at once
        self.writer = open_writer(log_path, channel) if log_path else None
        self.log_path = log_path
        #: the log could not be written (a full disk): the frames are still measured, and
        #: :meth:`check_written` raises it, naming the log
        self.write_error: OSError | None = None
        self.frames = 0
        self.dt = dt_s
        codec = Codec.from_dbc()
        self._sync_id = codec.ids_of(SimSync)[0]
        self._plant_ids = set(codec.ids_of(PositionMeasurement)) | set(
            codec.ids_of(Heartbeat, int(NodeId.PLANT)))
        self._step = 0
        self._held: list[can.Message] = []

    def on_message_received(self, msg: can.Message) -> None:
        if self.dt is None:
            self._emit(msg)
            return
        arb = msg.arbitration_id
        if arb == self._sync_id and len(msg.data) >= 4 and not msg.is_error_frame:
            self._step = int.from_bytes(bytes(msg.data[:4]), "little")
            held, self._held = self._held, []
            t = self._step * self.dt
            for m in (*held, msg):
                self._emit(_stamped(m, t))
        elif arb in self._plant_ids:
            self._held.append(msg)
        else:
            self._emit(_stamped(msg, self._step * self.dt))

    def _emit(self, msg: can.Message) -> None:
        self.frames += 1
        self._accounting.on_message_received(msg)
        if self.writer is not None:
            try:
                self.writer.on_message_received(msg)
            except OSError as exc:  # raised where the run is (the notifier's: on_error)
                self._log_failed(exc)
                raise

    def _log_failed(self, exc: OSError) -> None:
        """The log could not be written: no more writes to it, the error kept (named), and
        the log, cut inside a line, removed (as every output dphil could not write whole)."""
        if exc.filename is None:  # a full disk under the writer's buffer names no file
            exc.filename = str(self.log_path)
        if self.write_error is None:
            self.write_error = exc
        writer, self.writer = self.writer, None
        if writer is not None:
            with contextlib.suppress(OSError, ValueError):  # what is left fails again
                writer.stop()
        if self.log_path is not None:
            remove_cut(self.log_path)

    def check_written(self) -> None:
        """Raise the error that stopped the log, if one did (after :meth:`stop`)."""
        if self.write_error is not None:
            raise self.write_error

    def note_dropped(self, frames: int | None, rcvbuf_bytes: int) -> None:
        """Frames the kernel dropped on the monitor's socket (dphil.canbus.rxqueue; None: it
        cannot say): bus.log and every bus-load figure miss them, so they are counted in the
        report and said."""
        self.meter.note_rx_dropped(frames)
        if frames:
            log.warning("the bus monitor's socket dropped %d frames (its receive queue of %d kB "
                        "was full): bus.log and the bus-load figures miss them", frames,
                        rcvbuf_bytes // 2048)

    def on_error(self, exc: Exception) -> None:  # never let the notifier thread die
        if exc is not self.write_error:  # that one is the run's error (check_written)
            self.meter.on_error(exc)

    def stop(self) -> None:
        for m in self._held:  # plant frames after the last sync: the step after it
            self._emit(m if self.dt is None else _stamped(m, (self._step + 1) * self.dt))
        self._held = []
        self._accounting.flush()
        if self.writer is not None:
            try:
                self.writer.stop()
            except OSError as exc:  # its last buffer: check_written raises it
                self._log_failed(exc)


def _stamped(msg: can.Message, t: float) -> can.Message:
    """``msg`` if it already carries timestamp ``t``, else a copy that does (the received
    frame itself is left alone: other receivers may hold the same object)."""
    if msg.timestamp == t:
        return msg
    out = copy.copy(msg)  # can.Message.__copy__: a new, mutable frame with its own payload
    out.timestamp = t
    return out


class _MonitorPort(BusPort):
    """The monitor's socket as a port without a node: every frame goes to the monitor."""

    def __init__(self, bus: can.BusABC, monitor: Monitor) -> None:
        self.bus = bus
        self.monitor = monitor
        self.node = SimpleNamespace(name="monitor")  # type: ignore[assignment]
        self.accept = None
        self.received = 0
        self.sent_ids = []
        self.stats = PortStats()
        self.faults = None  # the monitor only listens: no fault wrapper

    def dispatch(self, frame: can.Message) -> None:
        self.received += 1
        self.monitor.on_message_received(frame)


def frames_from_log(path: Path, ids: set[int] | None = None) -> list[tuple[float, int, bytes]]:
    """(timestamp, CAN ID, payload) of the frames in a candump log, optionally only ``ids``."""
    return [
        (msg.timestamp, msg.arbitration_id, bytes(msg.data))
        for msg in can.CanutilsLogReader(str(path))
        if ids is None or msg.arbitration_id in ids
    ]
