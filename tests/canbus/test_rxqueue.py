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
