"""A node's connection to a python-can bus: open the bus, encode what the node sends, decode and
check what it receives.

This is the bus transport of dphil: the same node objects as in the in-process simulation,
with frames in between.  Receiving never raises: an undecodable, corrupted, repeated or
out-of-range frame is counted in the codec's statistics and dropped; the node never sees it.
"""

from __future__ import annotations

import errno
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import can

from dphil.canbus.codec import DecodeResult, FrameCodec
from dphil.canbus.mapping import NotCarried
from dphil.canbus.rxqueue import RxQueue
from dphil.errors import BusError
from dphil.protocol.messages import Message, SimAck, SimSync
from dphil.protocol.node import Node

#: bounded retry when the kernel's TX queue is full (ENOBUFS): attempts and pause between
SEND_RETRIES = 20
SEND_RETRY_PAUSE_S = 0.0005


@runtime_checkable
class FaultLayer(Protocol):
    """What the drivers use of a fault wrapper (:class:`dphil.canbus.faults.FaultyBus`) under
    a port: frames it holds back and releases, what really went on the wire, and the frames
    it took off or added to the receive side (so that lockstep can count what must arrive)."""

    discarded_rx: int  # frames a cut took off the receive side
    injected_rx: int  # error frames handed to the receive side

    def poll(self, now_s: float | None = None) -> int:
        """Release the delayed / reordered frames due at ``now_s``; how many."""
        ...

    def take_sent(self) -> list[can.Message]:
        """The frames that went on the wire since the last call (copies included)."""
        ...

    def release_all(self) -> int:
        """Send every frame still held; how many."""
        ...


@dataclass
class BusInfo:
    """Which bus was opened, as python-can resolved it (arguments, environment, config files)."""

    interface: str
    channel: str
    bitrate: int | None
    source: str

    def describe(self) -> str:
        """One line naming the bus, for the log and the operator."""
        rate = f", bitrate {self.bitrate}" if self.bitrate else ""
        return f"{self.interface} channel {self.channel}{rate} ({self.source})"


def resolve_bus(interface: str | None, channel: str | None,
                bitrate: int | None = None) -> tuple[dict[str, Any], str]:
    """(interface, channel, bitrate as python-can will take them, where they came from):
    python-can falls back to CAN_INTERFACE / CAN_CHANNEL and ~/.canrc for what is None."""
    given = {k: v for k, v in (("interface", interface), ("channel", channel)) if v is not None}
    source = "command line" if len(given) == 2 else "command line + python-can configuration"
    cfg: dict[str, Any]
    try:
        asked = {**given, **({"bitrate": bitrate} if bitrate else {})}
        cfg = dict(can.util.load_config(config=asked))
    except can.CanInterfaceNotImplementedError as exc:
        if interface is not None:
            raise BusError(f"{exc}; known python-can interfaces: "
                           f"{', '.join(sorted(can.interfaces.VALID_INTERFACES))}") from None
        cfg = {}
    if cfg.get("interface") in (None, "None"):
        raise BusError("no CAN interface given: use -i/--interface (and -c/--channel), or set "
                       "CAN_INTERFACE / ~/.canrc as python-can reads them")
    return cfg, source


def open_bus(interface: str | None, channel: str | None, bitrate: int | None = None,
             can_filters: list[dict[str, Any]] | None = None, **kwargs: Any) -> tuple[can.BusABC,
                                                                                     BusInfo]:
    """Open a python-can bus and say where its configuration came from.

    python-can falls back to CAN_INTERFACE / CAN_CHANNEL and ~/.canrc when an argument is None;
    the returned :class:`BusInfo` says which bus that actually was.
    """
    cfg, source = resolve_bus(interface, channel, bitrate)
    extra = dict(kwargs)
    if cfg["interface"] == "virtual":
        extra.setdefault("preserve_timestamps", True)
    where = f"{cfg['interface']} channel {cfg.get('channel')}"
    try:
        bus = can.Bus(interface=cfg["interface"], channel=cfg.get("channel"),
                      bitrate=cfg.get("bitrate"), can_filters=can_filters, **extra)
    except (OSError, can.CanError, ValueError, ImportError) as exc:
        raise BusError(f"cannot open {where}: {_why(exc)}") from None
    info = BusInfo(str(cfg["interface"]), str(cfg.get("channel")), cfg.get("bitrate"), source)
    return bus, info


def _why(exc: BaseException) -> str:
    """What went wrong opening a bus, with the fix where dphil knows one."""
    cause: BaseException | None = exc
    while cause is not None:
        if isinstance(cause, OSError) and cause.errno == errno.EAFNOSUPPORT:
            return (f"{exc} - this kernel has no SocketCAN (AF_CAN); load the can and vcan "
                    "modules, or run the SocketCAN tests in the QEMU guest: see docs/vcan.md")
        if isinstance(cause, OSError) and cause.errno == errno.ENODEV:
            return (f"{exc} - no such CAN interface; `ip link show type can` / "
                    "`ip link show type vcan` list the ones this machine has")
        cause = cause.__cause__ or cause.__context__
    return str(exc)


def id_filters(ids: Iterable[int], extended: Iterable[int] = ()) -> list[dict[str, Any]]:
    """python-can acceptance filters for exactly these IDs (29-bit for those in ``extended``)."""
    ext = set(extended)
    return [{"can_id": i, "can_mask": 0x1FFFFFFF if i in ext else 0x7FF, "extended": i in ext}
            for i in sorted(set(ids))]


@dataclass
class PortStats:
    """What a port saw that the codec does not count."""

    sent: int = 0
    send_retries: int = 0
    send_failed: int = 0
    error_frames: int = 0
    foreign: int = 0  # frames outside the accepted IDs (only if the bus does not filter)
    lateness_s: list[float] = field(default_factory=list)
    sent_by_id: dict[int, int] = field(default_factory=dict)
    #: frames the kernel dropped on this port's socket (its receive queue full; SocketCAN
    #: only, see dphil.canbus.rxqueue); None: it cannot say
    rx_dropped: int | None = None
    rx_watched: bool = False

    def to_dict(self) -> dict[str, Any]:
        out = {"sent": self.sent, "send_retries": self.send_retries,
               "send_failed": self.send_failed, "error_frames": self.error_frames,
               "sent_by_id": {f"0x{k:03X}": v for k, v in sorted(self.sent_by_id.items())}}
        if self.rx_watched:
            out["rx_dropped"] = self.rx_dropped
        return out


class BusPort:
    """Connects one node to one bus through its own codec (its own counters and checks)."""

    def __init__(self, node: Node, bus: can.BusABC, codec: FrameCodec,
                 accept: set[int] | None = None,
                 outgoing: Callable[[float, list[Message]], list[Message]] | None = None,
                 rx: RxQueue | None = None) -> None:
        self.node = node
        self.outgoing = outgoing  # e.g. the controller's safety gate
        self.bus = bus
        self.codec = codec
        self.accept = accept
        self.stats = PortStats()
        self.received = 0  # every frame this port took off the bus, good or bad
        self.sent_ids: list[int] = []  # IDs sent since the driver last looked (lockstep)
        self.sync: list[SimSync] = []  # lockstep frames, for the driver
        self.acks: list[SimAck] = []
        #: the fault wrapper this port sends through, if any (checked once, here)
        self.faults: FaultLayer | None = bus if isinstance(bus, FaultLayer) else None
        #: the pause between ENOBUFS retries; lockstep drivers set it to no pause (simulated
        #: time: the wall clock drains no queue, and ``--fault enobufs`` must not cost seconds)
        self.retry_pause: Callable[[float], None] = time.sleep
        #: the socket's receive queue, if the bus has one (attached by who opened the bus,
        #: before any wrapper): its drops are read by :meth:`count_rx_drops`
        self.rx = rx

    def send(self, messages: Sequence[Message], timestamp: float) -> None:
        """Encode and send, one message after the other; ENOBUFS is retried a bounded number
        of times, then counted."""
        for frame in self._encoded(messages, timestamp):
            self.send_frame(frame)

    def frames(self, messages: Sequence[Message], timestamp: float) -> list[can.Message]:
        """The frames :meth:`send` would send for ``messages`` (through the outgoing gate,
        encoded with the next alive counters), not sent."""
        return list(self._encoded(messages, timestamp))

    def _encoded(self, messages: Sequence[Message], timestamp: float) -> Iterator[can.Message]:
        if self.outgoing is not None:
            messages = self.outgoing(timestamp, list(messages))
        for msg in messages:
            try:
                yield self.codec.encode(msg, timestamp)
            except NotCarried:  # a real bus through a mapping may lack e.g. this heartbeat
                continue

    def count_rx_drops(self) -> int | None:
        """Read what the kernel dropped on this port's socket into ``stats`` (call it before
        the bus is shut down); the count, None if there is none."""
        if self.rx is None:
            return None
        self.stats.rx_watched = True
        self.stats.rx_dropped = self.rx.dropped()
        return self.stats.rx_dropped

    def send_frame(self, frame: can.Message) -> bool:
        """Send one frame with bounded retry; False if it could not be sent."""
        for attempt in range(SEND_RETRIES):
            try:
                self.bus.send(frame)
                self.stats.sent += 1
                arb = frame.arbitration_id
                self.sent_ids.append(arb)
                self.stats.sent_by_id[arb] = self.stats.sent_by_id.get(arb, 0) + 1
                return True
            except can.CanOperationError as exc:
                if getattr(exc, "error_code", None) not in (errno.ENOBUFS, None):
                    break
                self.stats.send_retries += 1
                self.retry_pause(SEND_RETRY_PAUSE_S * (attempt + 1))
        self.stats.send_failed += 1
        return False

    def dispatch(self, frame: can.Message) -> DecodeResult | None:
        """Check and decode one received frame; hand data to the node, lockstep frames to the
        driver; anything bad is counted and dropped."""
        self.received += 1
        if frame.is_error_frame:
            self.stats.error_frames += 1
            return None
        if self.accept is not None and frame.arbitration_id not in self.accept:
            self.stats.foreign += 1
            return None
        res = self.codec.decode(frame)
        if not res.ok:
            return res
        for msg in getattr(res, "messages", None) or (res.message,):  # a shared frame: several
            if isinstance(msg, SimSync):
                self.sync.append(msg)
            elif isinstance(msg, SimAck):
                self.acks.append(msg)
            elif msg is not None:
                self.node.handle(msg)
        return res

    def release_held(self) -> bool:
        """Send what a fault wrapper still holds (delayed, reordered frames) at the end of a
        run; False if the bus holds nothing back."""
        if self.faults is None:
            return False
        self.faults.release_all()
        return True

    def drain(self) -> int:
        """Dispatch every frame already waiting; returns how many."""
        n = 0
        recv = self.bus.recv
        while True:
            frame = recv(timeout=0.0)
            if frame is None:
                return n
            self.dispatch(frame)
            n += 1

    def wait(self, timeout_s: float) -> bool:
        """Block for one frame (up to ``timeout_s``) and dispatch it; False on timeout."""
        frame = self.bus.recv(timeout=timeout_s)
        if frame is None:
            return False
        self.dispatch(frame)
        return True

    def report(self) -> dict[str, Any]:
        """Port and codec statistics for the summary."""
        return {"port": self.stats.to_dict(), "decode": self.codec.stats.to_dict()}
