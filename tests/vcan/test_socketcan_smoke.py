"""Smoke tests of real SocketCAN on vcan0: python-can across processes, candump, canbusload.

They prove that the pieces the project's bus tests build on work inside the QEMU guest:
no frame is lost between two OS processes, candump (an independent peer) logs exactly what
was sent, and canbusload's counts match the traffic.  Frames are read by a concurrent
receive thread from sockets with an enlarged SO_RCVBUF: a socket whose reader falls behind
a burst overflows its receive queue and the kernel drops frames silently.
"""

from __future__ import annotations

import multiprocessing
import socket
import struct
import threading
import time
from multiprocessing.connection import Connection
from pathlib import Path

import can
import pytest

from . import canutils

pytestmark = pytest.mark.vcan

N_FRAMES = 1000
ID_PARENT = 0x102
ID_CHILD = 0x101
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)


def payload(arb_id: int, seq: int) -> bytes:
    """8 data bytes that tell sender and sequence number apart (and vary the bit pattern)."""
    return struct.pack(">HHI", arb_id, seq, (seq * 2654435761) & 0xFFFFFFFF)


def open_bus() -> can.BusABC:
    """A socketcan bus on the test interface with a receive buffer big enough for a burst."""
    bus = can.Bus(interface="socketcan", channel=canutils.interface())
    sock: socket.socket = bus.socket  # type: ignore[attr-defined]
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, canutils.RCVBUF)
    except OSError:  # not root: capped at net.core.rmem_max
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, canutils.RCVBUF)
    return bus


def send_all(bus: can.BusABC, arb_id: int, count: int) -> None:
    """Send ``count`` numbered frames; retry briefly on ENOBUFS (full socket send queue)."""
    for seq in range(count):
        msg = can.Message(arbitration_id=arb_id, data=payload(arb_id, seq), is_extended_id=False)
        for attempt in range(1000):
            try:
                bus.send(msg, timeout=1.0)
                break
            except can.CanOperationError:
                if attempt == 999:
                    raise
                time.sleep(0.001)


class Receiver(threading.Thread):
    """Collects the data of frames with one id until ``count`` arrived or it is stopped."""

    def __init__(self, bus: can.BusABC, arb_id: int, count: int) -> None:
        super().__init__(daemon=True)
        self.bus, self.arb_id, self.count = bus, arb_id, count
        self.data: list[bytes] = []
        self.stopping = threading.Event()

    def run(self) -> None:
        while len(self.data) < self.count and not self.stopping.is_set():
            msg = self.bus.recv(timeout=0.2)
            if msg is not None and msg.arbitration_id == self.arb_id:
                self.data.append(bytes(msg.data))


def peer(conn: Connection, count: int) -> None:
    """The second OS process: receive the parent's frames while sending our own."""
    bus = open_bus()
    try:
        rx = Receiver(bus, ID_PARENT, count)
        rx.start()
        conn.send("ready")
        if conn.recv() != "go":
            return
        send_all(bus, ID_CHILD, count)
        rx.join(timeout=120)
        rx.stopping.set()
        conn.send(rx.data)
    finally:
        bus.shutdown()


def expected(arb_id: int, count: int) -> list[bytes]:
    return [payload(arb_id, seq) for seq in range(count)]


def test_two_processes_exchange_frames_and_candump_logs_them(artefact_dir: Path) -> None:
    """1000 frames each way between two processes, none lost; candump logs all 2000."""
    log_path = artefact_dir / "candump.log"
    ctx = multiprocessing.get_context("fork")
    parent_conn, child_conn = ctx.Pipe()
    t0 = time.monotonic()
    with canutils.start_candump(log_path) as dump:
        # Fork before this process has threads or sockets; start both receivers before
        # anybody sends.
        child = ctx.Process(target=peer, args=(child_conn, N_FRAMES), daemon=True)
        child.start()
        try:
            assert parent_conn.poll(120), "peer process did not get ready"
            assert parent_conn.recv() == "ready"
            bus = open_bus()
            try:
                rx = Receiver(bus, ID_CHILD, N_FRAMES)
                rx.start()
                parent_conn.send("go")
                send_all(bus, ID_PARENT, N_FRAMES)
                rx.join(timeout=120)
                rx.stopping.set()
            finally:
                bus.shutdown()
            assert parent_conn.poll(120), "peer process did not report"
            child_got: list[bytes] = parent_conn.recv()
            child.join(30)
        finally:
            if child.is_alive():
                child.kill()
        logged = dump.stop()
    elapsed = time.monotonic() - t0
    (artefact_dir / "timing.txt").write_text(f"exchange of 2x{N_FRAMES} frames: {elapsed:.2f} s\n")

    assert child.exitcode == 0
    assert rx.data == expected(ID_CHILD, N_FRAMES), f"parent got {len(rx.data)} frames"
    assert child_got == expected(ID_PARENT, N_FRAMES), f"child got {len(child_got)} frames"

    iface = canutils.interface()
    assert all(f.interface == iface and not f.is_extended_id for f in logged)
    for arb_id in (ID_PARENT, ID_CHILD):
        in_log = [f.data for f in logged if f.arbitration_id == arb_id]
        assert in_log == expected(arb_id, N_FRAMES), f"candump logged {len(in_log)} of {arb_id:#x}"
    assert len(logged) == 2 * N_FRAMES
    # Kernel receive timestamps: not globally sorted with 2 vCPUs (each CPU stamps its own
    # sends), but they must all lie within the test's duration.
    stamps = [f.timestamp for f in logged]
    assert max(stamps) - min(stamps) <= elapsed


def test_canbusload_counts_the_traffic(artefact_dir: Path) -> None:
    """canbusload's frame and payload-bit counts equal what was sent; load% = bits/bitrate."""
    count, bitrate = 300, 250_000
    bus = open_bus()
    try:
        run = canutils.run_canbusload(
            1.6, during=lambda: send_all(bus, 0x123, count), bitrate=bitrate
        )
    finally:
        bus.shutdown()
    (artefact_dir / "canbusload.txt").write_text(run.text)

    rows = run.for_interface()
    assert rows, f"no canbusload lines parsed from:\n{run.text}"
    frames, bits_total, bits_payload = run.totals()
    assert frames == count
    assert bits_payload == count * 8 * 8
    # A classic 11-bit frame with 8 data bytes is 111 bits on the wire without stuff bits
    # (47 bits of overhead incl. interframe space); exact stuffing adds at most ~24 more.
    assert count * 111 <= bits_total <= count * 140
    for row in rows:
        assert row.bitrate == bitrate
        assert row.load_percent == row.bits_total * 100 // bitrate


def test_a_full_receive_queue_is_counted_not_silent() -> None:
    """dphil.canbus.rxqueue on AF_CAN: of a burst into a small queue read only afterwards,
    every frame was either received or counted as dropped by the kernel."""
    from dphil.canbus.rxqueue import RxQueue

    reader = can.Bus(interface="socketcan", channel=canutils.interface())
    sender = open_bus()
    try:
        sock: socket.socket = reader.socket  # type: ignore[attr-defined]
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # small, whatever the default
        queue = RxQueue.attach(reader, 4096)
        assert queue is not None and queue.dropped() == 0
        send_all(sender, ID_PARENT, N_FRAMES)
        received = 0
        while (msg := reader.recv(timeout=0.5)) is not None:
            received += msg.arbitration_id == ID_PARENT
        assert queue.dropped() > 0
        assert received + queue.dropped() == N_FRAMES
    finally:
        sender.shutdown()
        reader.shutdown()
