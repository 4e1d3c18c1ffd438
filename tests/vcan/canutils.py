"""Helpers around can-utils (candump, canbusload) for tests that run on a real vcan0.

They give the project an independent SocketCAN peer: candump logs what really went over the
bus, canbusload counts frames and bits the way the Linux tools do.  Start them with
:func:`start_candump` / :func:`run_canbusload`; both wait until the tool's socket is bound
so that no frame sent afterwards is missed.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

#: Default receive buffer for the tools (candump -r); the kernel default (~212 kB, a few
#: hundred CAN frames) overflows silently when a reader falls behind a burst.
RCVBUF = 4 * 1024 * 1024

#: Frame that :meth:`Candump.stop` sends to know that candump has logged everything before
#: it (29-bit id; left out of the frames that stop() returns).
SENTINEL_ID = 0x1FFFFFF0
SENTINEL_DATA = b"dphilEND"
_CAN_EFF_FLAG = 0x80000000

_CANDUMP_LINE = re.compile(
    r"^\((?P<ts>\d+\.\d+)\)\s+(?P<iface>\S+)\s+(?P<id>[0-9A-Fa-f]+)#(?P<rest>\S*)$"
)
_BUSLOAD_LINE = re.compile(
    r"^\s*(?P<iface>[^\s@]+)@(?P<bitrate>\d+)\s+(?P<ints>(?:\d+\s+)+)(?P<pct>\d+)%"
)


def interface() -> str:
    """The SocketCAN interface under test: $DPHIL_VCAN (set by the guest) or vcan0."""
    return os.environ.get("DPHIL_VCAN", "vcan0")


def require_tool(name: str) -> str:
    """Path of a can-utils program, or a clear error naming the Debian package."""
    path = shutil.which(name)
    if path is None:
        raise FileNotFoundError(f"{name} not found: apt-get install can-utils")
    return path


def _alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def _fd_target(pid: int, fd: str) -> str:
    """Where one of ``pid``'s descriptors points; '' if it closed meanwhile (at start-up the
    dynamic loader opens and closes files, so a listed fd may be gone when read)."""
    try:
        return os.readlink(f"/proc/{pid}/fd/{fd}")
    except OSError:
        return ""


def wait_listening(pid: int, timeout: float = 30.0) -> None:
    """Block until process ``pid`` has a socket and sleeps in select/poll (so it is bound).

    The can-utils tools create and bind their sockets before entering their select loop,
    so once they wait there no later frame can be missed.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not _alive(pid):
            raise RuntimeError(f"process {pid} ended before it was listening")
        try:
            has_socket = any(_fd_target(pid, fd).startswith("socket:")
                             for fd in os.listdir(f"/proc/{pid}/fd"))
            wchan = Path(f"/proc/{pid}/wchan").read_text()
        except OSError:  # the process changes under us (starting up, or just ended): look again
            has_socket, wchan = False, ""
        if has_socket and ("select" in wchan or "poll" in wchan):
            return
        time.sleep(0.02)
    raise TimeoutError(f"process {pid} did not start listening within {timeout} s")


# --------------------------------------------------------------------------- candump


@dataclasses.dataclass(frozen=True)
class LoggedFrame:
    """One line of ``candump -L``: ``(1700000000.123456) vcan0 123#DEADBEEF``."""

    timestamp: float
    interface: str
    arbitration_id: int
    is_extended_id: bool
    is_remote_frame: bool
    data: bytes


def parse_candump_line(line: str) -> LoggedFrame | None:
    """Parse one ``candump -L`` line (classic CAN; 8-digit ids are 29-bit); else None."""
    m = _CANDUMP_LINE.match(line.strip())
    if m is None:
        return None
    ident, rest = m["id"], m["rest"]
    remote = rest.startswith("R")
    data = b"" if remote else bytes.fromhex(rest)
    return LoggedFrame(
        timestamp=float(m["ts"]),
        interface=m["iface"],
        arbitration_id=int(ident, 16),
        is_extended_id=len(ident) == 8,
        is_remote_frame=remote,
        data=data,
    )


def send_raw(iface: str, arb_id: int, data: bytes, extended: bool = False) -> None:
    """Send one classic CAN frame with a plain AF_CAN socket (no python-can needed)."""
    can_id = arb_id | (_CAN_EFF_FLAG if extended else 0)
    frame = struct.pack("=IB3x8s", can_id, len(data), data.ljust(8, b"\0"))
    with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as sock:
        sock.bind((iface,))
        sock.send(frame)


def _is_sentinel(frame: LoggedFrame) -> bool:
    return frame.is_extended_id and frame.arbitration_id == SENTINEL_ID


@dataclasses.dataclass
class Candump:
    """A running ``candump -L`` writing to ``path``; :meth:`stop` ends it and parses the log."""

    proc: subprocess.Popen[bytes]
    path: Path
    iface: str

    def stop(self, timeout: float = 60.0) -> list[LoggedFrame]:
        """Wait until candump has logged all traffic so far, end it, return the frames.

        candump drops what is still queued on its socket when it gets SIGTERM, so first a
        sentinel frame is sent (again every 0.2 s) until it shows up in the line-buffered
        log: everything sent before it has then been written.
        """
        deadline = time.monotonic() + timeout
        seen = False
        while self.proc.poll() is None and time.monotonic() < deadline:
            send_raw(self.iface, SENTINEL_ID, SENTINEL_DATA, extended=True)
            end = time.monotonic() + 0.2
            while time.monotonic() < end:
                if _sentinel_logged(self.path):
                    seen = True
                    break
                time.sleep(0.02)
            if seen:
                break
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if not seen:
            raise TimeoutError(f"candump did not log the sentinel frame within {timeout} s")
        return [f for f in read_candump_log(self.path) if not _is_sentinel(f)]

    def __enter__(self) -> Candump:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def _sentinel_logged(path: Path) -> bool:
    marker = f"{SENTINEL_ID:08X}#{SENTINEL_DATA.hex().upper()}"
    return marker in path.read_text(errors="replace")


def read_candump_log(path: Path) -> list[LoggedFrame]:
    """Frames of a ``candump -L`` log; raises if candump reported dropped frames (-d)."""
    frames = []
    for line in path.read_text().splitlines():
        if line.startswith("DROPCOUNT"):
            raise AssertionError(f"candump lost frames: {line}")
        frame = parse_candump_line(line)
        if frame is not None:
            frames.append(frame)
    return frames


def start_candump(path: Path, iface: str | None = None, rcvbuf: int = RCVBUF) -> Candump:
    """Start ``candump -L -d -r RCVBUF IFACE > path`` and wait until it listens.

    The log is line-buffered (stdbuf -oL) so that :meth:`Candump.stop` can see its sentinel.
    """
    candump = require_tool("candump")
    stdbuf = shutil.which("stdbuf")
    name = iface or interface()
    out = open(path, "wb")  # noqa: SIM115 - handed to the child, closed below
    try:
        proc = subprocess.Popen(
            [*([stdbuf, "-oL"] if stdbuf else []), candump, "-L", "-d", "-r", str(rcvbuf), name],
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    finally:
        out.close()
    try:
        wait_listening(proc.pid)
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    return Candump(proc, path, name)


# --------------------------------------------------------------------------- canbusload


@dataclasses.dataclass(frozen=True)
class BusLoad:
    """One per-interface line of canbusload, covering one interval of about a second."""

    interface: str
    bitrate: int
    frames: int
    bits_total: int
    bits_payload: int
    load_percent: int


def parse_canbusload(text: str) -> list[BusLoad]:
    """Parse canbusload's output into its per-interface lines, in order.

    canbusload (can-utils) prints, once a second (SIGALRM), one line per interface::

        " %*s@%-*d %5d %7d %6d %3d%%"  ->  " vcan0@250000   805   74491  36656  29%"

    i.e. ``IFACE@BITRATE FRAMES BITS_TOTAL BITS_PAYLOAD LOAD%`` (optionally followed by a
    ``|XXX...|`` bar graph with -b), then an empty line; counters reset after each print.
    BITS_TOTAL includes the stuff bits as chosen by -i (none), default (worst case) or -e
    (exact); BITS_PAYLOAD is 8 x DLC; LOAD% is ``BITS_TOTAL * 100 // BITRATE`` (integer,
    may exceed 100).  A ``-t`` header line (``canbusload 2024-01-01 12:00:00 (exact
    bitstuffing)``) and newer versions' extra integer columns are tolerated: the first three
    integers are taken as frames, total bits and payload bits.
    """
    rows = []
    for line in text.splitlines():
        m = _BUSLOAD_LINE.match(line)
        if m is None:
            continue
        ints = [int(v) for v in m["ints"].split()]
        if len(ints) < 3:
            continue
        rows.append(
            BusLoad(
                interface=m["iface"],
                bitrate=int(m["bitrate"]),
                frames=ints[0],
                bits_total=ints[1],
                bits_payload=ints[2],
                load_percent=int(m["pct"]),
            )
        )
    return rows


@dataclasses.dataclass(frozen=True)
class BusLoadRun:
    """What one canbusload run printed, raw and parsed."""

    text: str
    rows: list[BusLoad]

    def for_interface(self, iface: str | None = None) -> list[BusLoad]:
        """The interval lines of one interface (default: the interface under test)."""
        name = iface or interface()
        return [r for r in self.rows if r.interface == name]

    def totals(self, iface: str | None = None) -> tuple[int, int, int]:
        """(frames, total bits, payload bits) summed over all printed intervals."""
        rows = self.for_interface(iface)
        return (
            sum(r.frames for r in rows),
            sum(r.bits_total for r in rows),
            sum(r.bits_payload for r in rows),
        )


def run_canbusload(
    seconds: float,
    during: Callable[[], object] | None = None,
    interfaces: Iterable[str] | None = None,
    bitrate: int = 250_000,
    mode: str = "-e",
) -> BusLoadRun:
    """Run ``canbusload MODE IFACE@BITRATE...`` for ``seconds`` and return its output.

    If ``during`` is given it is called once canbusload listens, and the run lasts until it
    has returned plus ``seconds``.  Keep ``seconds`` above 1: canbusload prints and resets
    its counters once a second and loses the interval in progress when it is stopped.
    ``mode`` is ``-e`` (exact stuff bits), ``-i`` (none) or ``""`` (worst case).
    """
    tool = require_tool("canbusload")
    specs = [f"{i}@{bitrate}" for i in (interfaces or [interface()])]
    proc = subprocess.Popen(
        [tool, *([mode] if mode else []), *specs],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    chunks: list[bytes] = []
    stdout = proc.stdout
    assert stdout is not None
    reader = threading.Thread(target=lambda: chunks.append(stdout.read()), daemon=True)
    reader.start()
    try:
        wait_listening(proc.pid)
        if during is not None:
            during()
        time.sleep(seconds)
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        reader.join(10)
    text = b"".join(chunks).decode(errors="replace")
    return BusLoadRun(text, parse_canbusload(text))
