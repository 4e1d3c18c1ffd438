"""The receive queue of a listening socket: raised, and every frame the kernel drops counted
(dphil.canbus.rxqueue).  This kernel has no CAN, so a UDP socket stands in: the queue and its
drop counter (sk_drops) are the kernel's generic socket code, the same for AF_CAN."""

from __future__ import annotations

import socket
from types import SimpleNamespace
from typing import Any

import can
import pytest

from dphil.canbus.rxqueue import RxQueue


@pytest.fixture
def udp_pair() -> Any:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield rx, tx
    rx.close()
    tx.close()


def _drain(sock: socket.socket) -> int:
    sock.setblocking(False)
    n = 0
    while True:
        try:
            sock.recv(64)
        except BlockingIOError:
            return n
        n += 1


def test_every_datagram_is_received_or_counted_dropped(udp_pair: Any) -> None:
    rx_sock, tx = udp_pair
    rx_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # small, whatever the default
    queue = RxQueue.attach(SimpleNamespace(socket=rx_sock, channel_info="udp"), 4096)
    assert queue is not None
    assert queue.dropped() == 0
    for _ in range(2000):
        tx.sendto(b"\x00" * 16, rx_sock.getsockname())
    received = _drain(rx_sock)
    assert queue.dropped() > 0  # a small queue overflowed ...
    assert received + queue.dropped() == 2000  # ... and nothing went missing uncounted


def test_the_queue_is_raised_never_lowered(udp_pair: Any) -> None:
    rx_sock, _ = udp_pair
    before = rx_sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    queue = RxQueue.attach(SimpleNamespace(socket=rx_sock, channel_info="udp"), 1 << 20)
    assert queue is not None
    assert queue.rcvbuf_bytes == rx_sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    # root raises it past rmem_max; otherwise at least it does not shrink
    assert queue.rcvbuf_bytes >= before
    big = queue.rcvbuf_bytes
    assert RxQueue.attach(SimpleNamespace(socket=rx_sock, channel_info="udp"), 4096) is not None
    assert rx_sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) == big  # not lowered


def test_a_kernel_that_cannot_count_is_said(udp_pair: Any, monkeypatch: Any,
                                            caplog: Any) -> None:
    from dphil.canbus import rxqueue

    monkeypatch.setattr(rxqueue, "_drops", lambda sock: None)
    queue = RxQueue.attach(SimpleNamespace(socket=udp_pair[0], channel_info="udp"))
    assert queue is not None and queue.dropped() is None
    assert "cannot say how many frames" in caplog.text


def test_a_closed_socket_cannot_tell(udp_pair: Any) -> None:
    rx_sock, _ = udp_pair
    queue = RxQueue.attach(SimpleNamespace(socket=rx_sock, channel_info="udp"), 4096)
    assert queue is not None
    rx_sock.close()
    assert queue.dropped() is None


def test_a_bus_without_a_kernel_socket_has_no_queue() -> None:
    bus = can.Bus(interface="virtual", channel="rxqueue-test")
    try:
        assert RxQueue.attach(bus) is None
    finally:
        bus.shutdown()


def test_without_privileges_a_larger_queue_is_not_shrunk(udp_pair: Any, monkeypatch: Any) -> None:
    """SO_RCVBUFFORCE refused (not root): SO_RCVBUF, capped at rmem_max, is not used on a
    queue already larger than it could make it."""
    from dphil.canbus import rxqueue

    rx_sock, _ = udp_pair
    rx_sock.setsockopt(socket.SOL_SOCKET, rxqueue._SO_RCVBUFFORCE, 1 << 20)  # root, here
    before = rx_sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    monkeypatch.setattr(rxqueue, "_SO_RCVBUFFORCE", -1)  # an option the kernel refuses
    monkeypatch.setattr(rxqueue, "_rmem_max", lambda: 212992)
    queue = RxQueue.attach(SimpleNamespace(socket=rx_sock, channel_info="udp"), 4 << 20)
    assert queue is not None and queue.rcvbuf_bytes == before


def test_a_capped_monitor_queue_is_a_warning_once_nodes_only_info(udp_pair: Any, monkeypatch: Any,
                                                                   caplog: Any) -> None:
    from dphil.canbus import rxqueue

    monkeypatch.setattr(rxqueue, "_warned", [])
    monkeypatch.setattr(rxqueue, "_raise", lambda *a: None)  # as if rmem_max capped it
    rx_sock, _ = udp_pair
    rx_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    bus = SimpleNamespace(socket=rx_sock, channel_info="udp")
    with caplog.at_level("INFO", logger="dphil.canbus.rxqueue"):
        RxQueue.attach(bus, name="ecu1")
        RxQueue.attach(bus, name="bus monitor", sees_all=True)
        RxQueue.attach(bus, name="bus monitor", sees_all=True)
    levels = [(r.levelname, "bus monitor" in r.getMessage()) for r in caplog.records
              if "not the" in r.getMessage()]
    assert levels == [("INFO", False), ("WARNING", True), ("INFO", True)]


def test_wait_read_until_a_reader_took_every_datagram(udp_pair: Any) -> None:
    import threading

    rx_sock, tx = udp_pair
    queue = RxQueue.attach(SimpleNamespace(socket=rx_sock, channel_info="udp"))
    assert queue is not None and queue.queued_bytes() == 0
    for _ in range(50):
        tx.sendto(b"\x00" * 16, rx_sock.getsockname())
    assert queue.queued_bytes() > 0
    assert queue.wait_read(0.05) is False  # nobody reads: still queued when the time is up
    reader = threading.Thread(target=_drain, args=(rx_sock,))
    reader.start()
    assert queue.wait_read(5.0) is True
    reader.join()
    assert queue.queued_bytes() == 0
