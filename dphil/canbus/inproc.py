"""An in-process CAN bus for python-can (``interface="inproc"``): every node of a run in one
process, each on its own :class:`InprocBus`, the buses of one channel joined by a fan-out.

Why not python-can's ``virtual`` bus: it deep-copies every frame for every receiver and filters
in ``recv()``, so a HIL run spends a quarter of its loop copying and another tenth polling
empty queues.  Here:

* ``send()`` builds ONE read-only :class:`InprocFrame` per frame sent and puts that same object
  in the queue of every other bus of the channel whose acceptance filters take it; nothing is
  copied per receiver.  Receivers must not mutate received frames (an attempt raises
  AttributeError, and the payload is ``bytes``); ``copy.copy(frame)`` gives a mutable
  :class:`can.Message`.  The sender's own message is never touched, and may be reused.
* Acceptance filters (python-can's ``can_filters``: ``can_id``, ``can_mask``, optional
  ``extended``; a frame passes when ``arbitration_id & can_mask == can_id & can_mask``) are
  applied on delivery, so a receiver's queue only ever holds frames it accepts.  Error frames
  pass every filter, as on SocketCAN with the error mask python-can sets.
* One deque per receiver: ``recv(timeout=0)`` on an empty queue returns None at once; with a
  timeout it waits on a condition that ``send()`` signals, so there are no empty polls.
* ``receive_own_messages=False`` (the default) as on SocketCAN: a bus does not get its own
  frames; with True it gets them too, as a separate frame with ``is_rx=False``.
* One global order: a frame reaches every receiver of the channel before the next frame sent
  on the channel (from any thread) reaches any of them.
* Timestamps: a frame keeps the sender's timestamp (like ``virtual`` with
  ``preserve_timestamps=True``; dphil stamps a frame when it encodes it: sim time in lockstep,
  the wall clock in real time); ``preserve_timestamps=False`` stamps ``time.time()`` at send.

Importing this module registers the interface with python-can, so that
``can.Bus(interface="inproc", channel=...)`` and :func:`dphil.canbus.port.open_bus` open it.
The bus never reaches hardware.
"""

from __future__ import annotations

__all__ = ["INTERFACE", "InprocBus", "InprocFrame", "register"]

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import can
from can.typechecking import AutoDetectedConfig, CanFilters, Channel

#: the python-can interface name
INTERFACE = "inproc"
#: the channel of a bus opened without one
DEFAULT_CHANNEL = "inproc"

_channels: dict[Channel, _Channel] = {}
_channels_lock = threading.Lock()


class InprocFrame(can.Message):
    """A frame as the in-process bus delivers it: one object shared by every receiver, so it
    is read-only (setting an attribute raises AttributeError; ``data`` is ``bytes``).
    ``copy.copy(frame)`` is an ordinary, mutable :class:`can.Message`."""

    __slots__ = ()

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(
            f"a frame from the in-process bus is shared by every receiver and read-only "
            f"(cannot set {name}); copy.copy(frame) gives a mutable can.Message")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"a frame from the in-process bus is read-only (cannot delete "
                             f"{name})")

    def __reduce__(self) -> tuple[Any, ...]:
        return (_rebuild, (self.timestamp, self.arbitration_id, self.is_extended_id,
                           self.is_remote_frame, self.is_error_frame, self.channel, self.dlc,
                           bytes(self.data), self.is_fd, self.is_rx, self.bitrate_switch,
                           self.error_state_indicator))


def _rebuild(*fields: Any) -> InprocFrame:
    (ts, arb, ext, rtr, err, channel, dlc, data, fd, rx, brs, esi) = fields
    msg = can.Message(timestamp=ts, arbitration_id=arb, is_extended_id=ext, is_remote_frame=rtr,
                      is_error_frame=err, channel=channel, dlc=dlc, is_fd=fd, is_rx=rx,
                      bitrate_switch=brs, error_state_indicator=esi)
    return _freeze(msg, data)


def _freeze(msg: can.Message, data: bytes) -> InprocFrame:
    """``msg`` (a fresh can.Message nobody else holds) made the read-only frame, payload
    ``data``."""
    msg.data = data  # type: ignore[assignment]  # bytes: receivers cannot change the payload
    msg.__class__ = InprocFrame
    return msg  # type: ignore[return-value]


def _frame(msg: can.Message, channel: Channel, timestamp: float, is_rx: bool) -> InprocFrame:
    """The one frame every receiver gets for ``msg`` (``msg`` itself is left alone)."""
    data = msg.data
    return _freeze(can.Message(
        timestamp=timestamp, arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame, channel=channel, dlc=msg.dlc, is_fd=msg.is_fd,
        is_rx=is_rx, bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator), bytes(data) if data else b"")


Matcher = Callable[[can.Message], bool]


def compile_filters(filters: CanFilters | None) -> Matcher | None:
    """A predicate with python-can's filter semantics (None: every frame passes).

    A frame passes when some filter has ``arbitration_id & can_mask == can_id & can_mask``
    and, if the filter has ``extended``, ``is_extended_id == extended``.  Filters are grouped
    by (extended, mask), so the common case (exact IDs, one mask) is one set lookup.
    """
    if not filters:
        return None
    groups: dict[tuple[bool | None, int], set[int]] = {}
    for f in filters:
        ext = f.get("extended")
        mask = int(f["can_mask"])
        groups.setdefault((None if ext is None else bool(ext), mask), set()).add(
            int(f["can_id"]) & mask)
    table = tuple((ext, mask, frozenset(ids)) for (ext, mask), ids in groups.items())
    if len(table) == 1:
        ext0, mask0, ids0 = table[0]
        if ext0 is None:
            return lambda m: (m.arbitration_id & mask0) in ids0
        return lambda m: m.is_extended_id == ext0 and (m.arbitration_id & mask0) in ids0

    def match(m: can.Message) -> bool:
        arb = m.arbitration_id
        for ext, mask, ids in table:
            if (ext is None or ext == m.is_extended_id) and (arb & mask) in ids:
                return True
        return False

    return match


class _Channel:
    """The buses joined on one channel name; ``buses`` is replaced, never changed in place,
    so ``send()`` iterates it without a lock on membership."""

    __slots__ = ("buses", "lock", "name")

    def __init__(self, name: Channel) -> None:
        self.name = name
        self.lock = threading.Lock()  # one frame at a time: one global order on the channel
        self.buses: tuple[InprocBus, ...] = ()


class InprocBus(can.BusABC):
    """One node's connection to an in-process channel (see the module docstring).

    :param channel: any hashable name (default "inproc"); buses opened with the same name
        share a bus.
    :param can_filters: python-can acceptance filters, applied when a frame is delivered.
    :param receive_own_messages: also deliver this bus's own frames to it (``is_rx=False``).
    :param preserve_timestamps: keep the sender's timestamp (default) or stamp time.time().
    """

    #: a frame is in every receiver's queue when send() returns (dphil.run.lockstep uses it)
    delivers_in_send = True

    def __init__(self, channel: Channel | None = None, can_filters: CanFilters | None = None,
                 receive_own_messages: bool = False, preserve_timestamps: bool = True,
                 protocol: can.CanProtocol = can.CanProtocol.CAN_20, **kwargs: Any) -> None:
        if channel is None:
            channel = DEFAULT_CHANNEL
        self._queue: deque[InprocFrame] = deque()
        #: :attr:`pending` as a function, cheap enough to ask before every drain
        self.count_pending: Callable[[], int] = self._queue.__len__
        self._cond = threading.Condition(threading.Lock())
        self._waiting = 0  # receivers blocked in recv(); send() signals only if any
        self._match: Matcher | None = None
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        self.channel = channel
        self.channel_id = channel
        self.channel_info = f"in-process bus channel {channel}"
        self.receive_own_messages = bool(receive_own_messages)
        self.preserve_timestamps = bool(preserve_timestamps)
        self._can_protocol = protocol
        self.delivered = 0  # frames put in this bus's queue
        with _channels_lock:
            chan = _channels.get(channel)
            if chan is None:
                chan = _channels[channel] = _Channel(channel)
            with chan.lock:
                chan.buses = (*chan.buses, self)
        self._chan = chan

    # --- filters -------------------------------------------------------------------------

    def _apply_filters(self, filters: CanFilters | None) -> None:
        self._match = compile_filters(filters)

    # --- send ----------------------------------------------------------------------------

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver ``msg`` to every other bus of the channel whose filters take it (error
        frames to all), as one read-only frame; never blocks (queues are unbounded)."""
        if self._is_shutdown:
            raise can.CanOperationError("cannot send on a bus that is shut down")
        ts = msg.timestamp if self.preserve_timestamps else time.time()
        channel = self.channel
        frame = _frame(msg, channel, ts, True)
        err = frame.is_error_frame
        chan = self._chan
        with chan.lock:
            for bus in chan.buses:
                if bus is self:
                    continue
                match = bus._match
                if match is None or err or match(frame):
                    bus._queue.append(frame)
                    bus.delivered += 1
                    if bus._waiting:
                        bus._wake()
            if self.receive_own_messages:
                match = self._match
                if match is None or err or match(frame):
                    self._queue.append(_frame(msg, channel, ts, False))
                    self.delivered += 1
                    if self._waiting:
                        self._wake()

    def _wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    # --- receive -------------------------------------------------------------------------

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame for this bus, or None: at once if ``timeout`` is 0 (or less) and
        nothing is queued, else after waiting up to ``timeout`` (None: for ever).  A recv
        waiting when the bus is shut down returns None; a recv after that raises."""
        if self._is_shutdown:
            raise can.CanOperationError("cannot receive on a bus that is shut down")
        q = self._queue
        if q:
            try:
                return q.popleft()
            except IndexError:  # another thread took it
                pass
        if timeout is not None and timeout <= 0.0:
            return None
        return self._wait(timeout)

    def _wait(self, timeout: float | None) -> InprocFrame | None:
        q = self._queue
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            self._waiting += 1  # before looking at the queue: a sender that missed it sees us
            try:
                while True:
                    try:
                        return q.popleft()
                    except IndexError:
                        pass
                    if self._is_shutdown:
                        return None
                    if deadline is None:
                        self._cond.wait()
                    else:
                        left = deadline - time.monotonic()
                        if left <= 0.0:
                            return None
                        self._cond.wait(left)
            finally:
                self._waiting -= 1

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """For python-can's generic ``recv`` (not used: ``recv`` is overridden); filtered on
        delivery already."""
        return self.recv(timeout), True

    @property
    def pending(self) -> int:
        """Frames queued for this bus and not yet received."""
        return len(self._queue)

    # --- the rest of BusABC ----------------------------------------------------------------

    def flush_tx_buffer(self) -> None:
        """Nothing to flush: ``send()`` delivers at once."""

    def shutdown(self) -> None:
        """Leave the channel, discard what is queued, wake a waiting ``recv``."""
        if self._is_shutdown:
            return
        super().shutdown()
        chan = self._chan
        with _channels_lock:
            with chan.lock:
                chan.buses = tuple(b for b in chan.buses if b is not self)
            if not chan.buses and _channels.get(chan.name) is chan:
                del _channels[chan.name]
        self._queue.clear()
        self._wake()

    @staticmethod
    def _detect_available_configs() -> Sequence[AutoDetectedConfig]:
        with _channels_lock:
            names = list(_channels)
        return [{"interface": INTERFACE, "channel": name} for name in names]


def open_channels() -> dict[Channel, int]:
    """Channel name -> number of buses joined, for diagnostics and tests."""
    with _channels_lock:
        return {name: len(chan.buses) for name, chan in _channels.items()}


def register() -> None:
    """Make python-can know ``interface="inproc"`` (idempotent).

    python-can reads its backends once, at import, into ``can.interfaces.BACKENDS`` and the
    frozen set ``VALID_INTERFACES`` (copied into ``can`` and ``can.util``); an entry point in
    the ``can.interface`` group would do the same for an installed package.
    """
    import can.interfaces
    import can.util

    can.interfaces.BACKENDS.setdefault(INTERFACE, (__name__, "InprocBus"))
    name = "VALID_INTERFACES"
    for mod in (can.interfaces, can.util, can):
        valid = getattr(mod, name, None)
        if valid is not None and INTERFACE not in valid:
            setattr(mod, name, frozenset(valid | {INTERFACE}))


register()
