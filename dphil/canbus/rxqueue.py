"""The receive queue of a listening SocketCAN socket: made large, and its kernel drops counted.

Each CAN socket has its own receive queue (``SO_RCVBUF``, by default about 212 kB, a few hundred
frames).  When a reader falls behind and the queue is full, the kernel drops frames for that
socket only, without a word to the reader: candump reports them with ``-d`` (``DROPCOUNT``).
A listener that must see every frame (the bus monitor of a HIL run, ``dphil busload`` live)
raises its queue as ``candump -r`` does and reads the kernel's drop counter of the socket
(``SO_MEMINFO``, the same ``sk_drops`` that ``SO_RXQ_OVFL`` reports to candump), so that a
frame lost there is counted and said, never silently missing from the log and the load.
"""

from __future__ import annotations

import logging
import socket
import struct
from dataclasses import dataclass

import can

log = logging.getLogger(__name__)

#: What a listener asks for (as the tests' ``candump -r``): about 4000 classical frames.
RCVBUF_BYTES = 4 * 1024 * 1024
_SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # root (CAP_NET_ADMIN): past rmem_max
_SO_MEMINFO = 55  # Linux >= 4.12: u32 sk_meminfo[SK_MEMINFO_VARS]
_MEMINFO_VARS = 9
_MEMINFO_DROPS = 8  # SK_MEMINFO_DROPS: sk_drops


@dataclass
class RxQueue:
    """A bus's kernel receive queue: its size and the frames dropped since :meth:`attach`."""

    sock: socket.socket
    rcvbuf_bytes: int  # what the kernel granted (it doubles the request for its bookkeeping)
    drops_at_start: int

    @classmethod
    def attach(cls, bus: can.BusABC, rcvbuf_bytes: int = RCVBUF_BYTES) -> RxQueue | None:
        """Raise ``bus``'s receive queue to ``rcvbuf_bytes`` and start counting its drops;
        None for a bus without a kernel socket (python-can virtual, inproc, hardware APIs)
        or a kernel that cannot say."""
        sock = getattr(bus, "socket", None)
        if not isinstance(sock, socket.socket):
            return None
        try:
            sock.setsockopt(socket.SOL_SOCKET, _SO_RCVBUFFORCE, rcvbuf_bytes)
        except OSError:  # not root: as far as net.core.rmem_max lets
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
            except OSError as exc:
                log.warning("cannot raise the receive queue of %s: %s", bus.channel_info, exc)
        drops = _drops(sock)
        if drops is None:
            return None
        granted = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        if granted < rcvbuf_bytes:
            log.info("receive queue of %s: %d kB (asked %d kB; raise net.core.rmem_max or run "
                     "as root)", bus.channel_info, granted // 1024, rcvbuf_bytes // 1024)
        return cls(sock, granted, drops)

    def dropped(self) -> int:
        """Frames the kernel dropped on this socket since it was attached (0 once the socket
        is closed: read it before the bus is shut down)."""
        now = _drops(self.sock)
        return 0 if now is None else (now - self.drops_at_start) & 0xFFFFFFFF


def _drops(sock: socket.socket) -> int | None:
    """The socket's kernel drop counter, or None where SO_MEMINFO is not available."""
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, _SO_MEMINFO, 4 * _MEMINFO_VARS)
    except OSError:
        return None
    if len(raw) < 4 * (_MEMINFO_DROPS + 1):
        return None
    return int(struct.unpack_from("I", raw, 4 * _MEMINFO_DROPS)[0])
