"""The receive queue of a listening SocketCAN socket: made large, and its kernel drops counted.

Each CAN socket has its own receive queue (``SO_RCVBUF``, by default about 212 kB, a few hundred
frames).  When a reader falls behind and the queue is full, the kernel drops frames for that
socket only, without a word to the reader: candump reports them with ``-d`` (``DROPCOUNT``).
A listener that must see every frame (the bus monitor of a HIL run, ``dphil busload`` live, a
role on a bus) raises its queue as ``candump -r`` does and reads the kernel's drop counter of
the socket (``SO_MEMINFO``, the same ``sk_drops`` that ``SO_RXQ_OVFL`` reports to candump), so
that a frame lost there is counted and said, never silently missing from a log or a figure.

Not counted here: frames the kernel drops before any socket (a full per-CPU backlog,
``netdev_max_backlog``; ``/proc/net/softnet_stat`` counts those for the whole machine).
"""

from __future__ import annotations

import logging
import platform
import socket
import struct
import sys
import time
from dataclasses import dataclass

import can

log = logging.getLogger(__name__)

#: What a listener asks for (as the tests' ``candump -r``): about 4000 classical frames.
RCVBUF_BYTES = 4 * 1024 * 1024
_SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # root (CAP_NET_ADMIN): past rmem_max
#: SO_MEMINFO (Linux >= 4.12): u32 sk_meminfo[SK_MEMINFO_VARS]; 55 in asm-generic (x86, arm,
#: powerpc, s390, mips, alpha), other values on parisc and sparc (not counted there)
_SO_MEMINFO = 55
_MEMINFO_VARS = 9
_MEMINFO_RMEM_ALLOC = 0  # SK_MEMINFO_RMEM_ALLOC: bytes of frames waiting in the queue
_MEMINFO_DROPS = 8  # SK_MEMINFO_DROPS: sk_drops


@dataclass
class RxQueue:
    """A bus's kernel receive queue: its size and the frames dropped since :meth:`attach`."""

    sock: socket.socket
    #: what the kernel reports (SO_RCVBUF: twice the bytes of frames it holds, with overhead)
    rcvbuf_bytes: int
    #: sk_drops when attached; None where the kernel cannot say (then nothing is counted)
    drops_at_start: int | None

    @classmethod
    def attach(cls, bus: can.BusABC, rcvbuf_bytes: int = RCVBUF_BYTES, *, name: str = "",
               sees_all: bool = False) -> RxQueue | None:
        """Raise ``bus``'s receive queue to at least ``rcvbuf_bytes`` (never lower it) and
        start counting its drops; None for a bus without a kernel socket (python-can virtual,
        inproc, vendor APIs).  ``name`` says whose socket it is in messages; a listener that
        must see every frame (``sees_all``: a monitor, bus load) warns, once per process,
        when its queue stays smaller than asked (others say so at INFO)."""
        sock = getattr(bus, "socket", None)
        if not isinstance(sock, socket.socket):
            return None
        who = f"{name} socket on {bus.channel_info}" if name else str(bus.channel_info)
        current = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        if current < 2 * rcvbuf_bytes:  # the kernel reports twice what was set
            _raise(sock, current, rcvbuf_bytes, who)
        granted = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        if granted < 2 * rcvbuf_bytes:
            level = logging.WARNING if sees_all and not _warned else logging.INFO
            if level == logging.WARNING:
                _warned.append(who)
            log.log(level, "the receive queue of the %s is %d kB, not the %d kB asked for "
                    "(raise net.core.rmem_max, or run as root): a reader that falls behind "
                    "loses frames sooner (they are counted)", who, granted // 2048,
                    rcvbuf_bytes // 1024)
        drops = _drops(sock)
        if drops is None:
            log.warning("this kernel cannot say how many frames the %s drops when its "
                        "receive queue is full: such losses are not counted", who)
        return cls(sock, granted, drops)

    def dropped(self) -> int | None:
        """Frames the kernel dropped on this socket since it was attached; None if that cannot
        be told (no counter, or the socket is closed: read it before the bus is shut down)."""
        now = _drops(self.sock)
        if now is None or self.drops_at_start is None:
            return None
        return (now - self.drops_at_start) & 0xFFFFFFFF

    def queued_bytes(self) -> int | None:
        """Bytes of frames waiting in the queue, not read yet (0: the reader has taken every
        frame that arrived); None if that cannot be told."""
        return _meminfo(self.sock, _MEMINFO_RMEM_ALLOC)

    def wait_read(self, timeout_s: float, poll_s: float = 0.01) -> bool:
        """Wait until a reader in another thread has taken every frame that arrived (at most
        ``timeout_s``); False if frames still wait then (or if that cannot be told)."""
        deadline = time.monotonic() + timeout_s
        while (left := self.queued_bytes()) != 0:
            if left is None or time.monotonic() >= deadline:
                return False
            time.sleep(poll_s)
        return True


_warned: list[str] = []  # the capped queue a monitor was warned about (once per process)


def _raise(sock: socket.socket, current: int, rcvbuf_bytes: int, who: str) -> None:
    """SO_RCVBUFFORCE (root), else SO_RCVBUF as far as net.core.rmem_max lets, unless that
    would leave the queue smaller than it is."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_RCVBUFFORCE, rcvbuf_bytes)
        return
    except OSError:
        pass
    cap = _rmem_max()
    if cap is None or current >= 2 * min(rcvbuf_bytes, cap):
        return  # as large as SO_RCVBUF could make it, or that cannot be told: never shrink
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
    except OSError as exc:
        log.warning("cannot raise the receive queue of the %s: %s", who, exc)


def _rmem_max() -> int | None:
    """net.core.rmem_max (the most SO_RCVBUF may set without privileges), None if unknown."""
    try:
        with open("/proc/sys/net/core/rmem_max", encoding="ascii") as fh:
            return int(fh.read().strip())
    except (OSError, ValueError):
        return None


def _drops(sock: socket.socket) -> int | None:
    """The socket's kernel drop counter, or None where SO_MEMINFO is not available."""
    return _meminfo(sock, _MEMINFO_DROPS)


def _meminfo(sock: socket.socket, index: int) -> int | None:
    """Entry ``index`` of the socket's SO_MEMINFO, or None where it is not available."""
    if not sys.platform.startswith("linux") or platform.machine().startswith(("parisc",
                                                                               "sparc")):
        return None
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, _SO_MEMINFO, 4 * _MEMINFO_VARS)
    except OSError:
        return None
    if len(raw) < 4 * (index + 1):
        return None
    return int(struct.unpack_from("I", raw, 4 * index)[0])
