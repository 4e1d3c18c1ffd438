"""One qemu run: the serial console, the command's output, the stages and the deadline."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from vcanguest.common import MARK_DONE, MARK_ERROR, MARK_INIT, MARK_READY, VcanGuestError
from vcanguest.guest import console_tail
from vcanguest.speed import Limits, Watch


class Console:
    """Reads the guest's serial console (qemu's stdout) into a log file and spots markers."""

    def __init__(self, stream: object, log_path: Path) -> None:
        self.log_path = log_path
        self.times: dict[str, float] = {}
        self.error: str | None = None
        self._stream = stream
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        with open(self.log_path, "ab") as logf:
            for raw in iter(self._stream.readline, b""):  # type: ignore[attr-defined]
                logf.write(raw)
                logf.flush()
                line = raw.decode(errors="replace")
                for mark in (MARK_INIT, MARK_READY, MARK_DONE):
                    if line.startswith(mark):
                        self.times.setdefault(mark, time.monotonic())
                if line.startswith(MARK_ERROR) and self.error is None:
                    self.error = line[len(MARK_ERROR) :].strip()

    def join(self, timeout: float = 5.0) -> None:
        self._thread.join(timeout)

    def tail(self) -> str:
        try:
            return console_tail(self.log_path.read_text(errors="replace"))
        except OSError:
            return "(no console log)"


class Tail:
    """Forwards what the guest appends to a file in the results share to a host stream."""

    def __init__(self, path: Path, out: object) -> None:
        self.path = path
        self.out = out
        self.offset = 0

    def pump(self) -> None:
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self.offset)
                data = fh.read()
        except FileNotFoundError:
            return
        if data:
            self.offset += len(data)
            self.out.write(data)  # type: ignore[attr-defined]
            self.out.flush()  # type: ignore[attr-defined]


@dataclasses.dataclass
class BootResult:
    """What one qemu run ended with."""

    probe_failed: bool = False
    returncode: int | None = None
    timings: dict[str, float] = dataclasses.field(default_factory=dict)


def kvm_usable() -> bool:
    """Whether /dev/kvm exists and is accessible (it may still hang: see the probe)."""
    return os.access("/dev/kvm", os.R_OK | os.W_OK)


def _kvm_probe_file(cache: Path) -> Path:
    return cache / f"kvm-broken-{os.uname().release}"


def boot(
    cmd: Sequence[str],
    *,
    share: Path,
    console_log: Path,
    accel: str,
    probe_timeout: float | None,
    limits: Limits,
    quiet: bool,
) -> BootResult:
    """Run qemu once, streaming the command's output; kill it when ``limits`` say so."""
    t0 = time.monotonic()
    proc = subprocess.Popen(
        list(cmd), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    console = Console(proc.stdout, console_log)
    tails = [
        Tail(share / "stdout", sys.stdout.buffer),
        Tail(share / "stderr", sys.stderr.buffer),
    ]
    result = BootResult()
    watch = Watch(limits, share, accel, quiet)

    def kill() -> None:
        proc.kill()
        proc.wait()
        console.join()

    try:
        while proc.poll() is None:
            time.sleep(0.2)
            for tail in tails:
                tail.pump()
            elapsed = time.monotonic() - t0
            probing = probe_timeout is not None and MARK_INIT not in console.times
            if probing and elapsed > probe_timeout:  # type: ignore[operator]
                kill()
                result.probe_failed = True
                return result
            stop = watch.check(elapsed, console.times, t0)
            if stop is not None:
                kill()
                raise VcanGuestError(
                    f"{stop[0]}; console log {console_log}, its tail:\n{console.tail()}",
                    stop[1])
    except BaseException:
        if proc.poll() is None:
            kill()
        raise
    console.join()
    for tail in tails:
        tail.pump()
    if probe_timeout is not None and MARK_INIT not in console.times:
        result.probe_failed = True  # e.g. qemu could not use KVM at all
        return result
    return _finish(result, console, console_log, share, proc.returncode, t0, watch)


def _finish(result: BootResult, console: Console, console_log: Path, share: Path,
            qemu_rc: int | None, t0: float, watch: Watch) -> BootResult:
    """The timings and the command's exit code of a guest run that ended by itself."""
    t_end = time.monotonic()
    times = console.times
    result.timings = {"total": t_end - t0}
    if watch.slowdown is not None:
        result.timings["slowdown"] = watch.slowdown
    if MARK_READY in times:
        result.timings["boot"] = times[MARK_READY] - t0
        result.timings["command"] = times.get(MARK_DONE, t_end) - times[MARK_READY]
    if console.error:
        raise VcanGuestError(
            f"guest setup failed: {console.error}; console log {console_log}, its tail:\n"
            f"{console.tail()}"
        )
    rc_file = share / "rc"
    try:
        result.returncode = int(rc_file.read_text().strip())
    except (OSError, ValueError):
        raise VcanGuestError(
            f"the guest stopped (qemu exit {qemu_rc}) without reporting the command's "
            f"exit code; console log {console_log}, its tail:\n{console.tail()}"
        ) from None
    return result
