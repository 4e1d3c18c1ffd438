"""The guest's speed, measured at boot, and the deadlines scaled to it (docs/vcan.md)."""

from __future__ import annotations

import dataclasses
import math
import subprocess
from collections.abc import Mapping
from pathlib import Path

from vcanguest.common import EXIT_TIMEOUT, EXIT_TOOL, MARK_READY, VcanGuestError, log

#: A little of what the vcan tests spend their time on (pure-Python work and imports of
#: modules read over 9p), timed by the same interpreter on the host and in the guest.  It
#: prints its own seconds and, given the host's in $DPHIL_VCAN_HOST_CALIB_S, the ratio.
CALIBRATION = """
import os, sys, time
t = time.perf_counter()
s = 0
for i in range(300000):
    s += i * i % 7
import email.mime.multipart, xml.dom.minidom, http.client, unittest, argparse, decimal
g = time.perf_counter() - t
h = float(os.environ.get("DPHIL_VCAN_HOST_CALIB_S") or g)
print(f"{g:.4f} {g / h:.2f}")
"""
#: Guest-to-host slowdown of CALIBRATION measured under TCG on an idle 2-core machine of
#: the reference kind (docs/vcan.md): the budget (--budget) is stated at this speed.
REFERENCE_SLOWDOWN = 28.0
SPEED_FILE = "speed"


def host_calibration(python: str, runs: int = 3) -> float:
    """Seconds :data:`CALIBRATION` takes on the host (the fastest of ``runs``)."""
    best = float("inf")
    for _ in range(runs):
        try:
            out = subprocess.run([python, "-c", CALIBRATION], capture_output=True, text=True,
                                 check=True, timeout=60).stdout.split()
            best = min(best, float(out[0]))
        except (OSError, subprocess.SubprocessError, ValueError, IndexError) as exc:
            raise VcanGuestError(f"the speed measurement failed on the host with {python}: "
                                 f"{exc}") from None
    if not (math.isfinite(best) and best > 0.0):
        raise VcanGuestError(f"the speed measurement on the host gave {best!r} s")
    return best


def run_deadline(budget_s: float, slowdown: float, fixed_timeout_s: float | None) -> float:
    """Seconds the command may run in the guest: ``--timeout`` if given, else the budget
    (stated at :data:`REFERENCE_SLOWDOWN`) scaled to the slowdown measured at boot."""
    if fixed_timeout_s is not None:
        return fixed_timeout_s
    return budget_s * max(1.0, slowdown / REFERENCE_SLOWDOWN)


def too_slow_message(slowdown: float, max_factor: float, budget_s: float) -> str | None:
    """Why the guest is too slow to run the command, or None if it is fast enough."""
    if slowdown <= REFERENCE_SLOWDOWN * max_factor:
        return None
    return (f"the guest runs Python {slowdown:.0f}x slower than the host (reference "
            f"{REFERENCE_SLOWDOWN:.0f}x, limit {REFERENCE_SLOWDOWN * max_factor:.0f}x): a "
            f"{budget_s:.0f}-s budget would take about "
            f"{budget_s * slowdown / REFERENCE_SLOWDOWN / 60:.0f} min; free CPU for the guest "
            "(another CPU-bound job?) or raise --max-slowdown")


@dataclasses.dataclass
class Limits:
    """When a guest run is given up: boot, the speed measurement, the command's deadline."""

    boot_timeout_s: float = 180.0
    budget_s: float = 300.0
    fixed_timeout_s: float | None = None
    max_slowdown: float = 4.0
    calibration_timeout_s: float = 120.0


class Watch:
    """Follows one qemu run through its stages and says when it must be killed, and why."""

    def __init__(self, limits: Limits, share: Path, accel: str, quiet: bool) -> None:
        self.limits = limits
        self.share = share
        self.accel = accel
        self.quiet = quiet
        self.slowdown: float | None = None
        self.deadline_s: float | None = None  # seconds after the speed was known
        self._speed_at: float | None = None

    def _read_speed(self, now: float) -> tuple[str, int] | None:
        try:
            words = (self.share / SPEED_FILE).read_text().split()
        except OSError:
            return None
        lim = self.limits
        self._speed_at = now
        try:
            self.slowdown = float(words[1]) if len(words) == 2 else 0.0
        except ValueError:
            self.slowdown = 0.0
        if not (math.isfinite(self.slowdown) and self.slowdown > 0.0):
            return (f"the guest could not measure its speed (it wrote {' '.join(words)!r}; "
                    "see the command's stderr and the console log)", EXIT_TOOL)
        self.deadline_s = run_deadline(lim.budget_s, self.slowdown, lim.fixed_timeout_s)
        log(f"guest speed: {self.slowdown:.1f}x slower than the host; the command may run "
            f"{self.deadline_s:.0f} s", self.quiet)
        too_slow = too_slow_message(self.slowdown, lim.max_slowdown, lim.budget_s)
        return None if too_slow is None else (too_slow, EXIT_TOOL)

    def check(self, elapsed: float, times: Mapping[str, float],
              t0: float) -> tuple[str, int] | None:
        """Why the run must stop now and the exit code to use, or None to go on."""
        lim = self.limits
        if MARK_READY not in times:
            if elapsed > lim.boot_timeout_s:
                return (f"boot timeout: vcan0 was not up after {lim.boot_timeout_s:.0f} s "
                        f"({self.accel})", EXIT_TIMEOUT)
            return None
        if self._speed_at is None:
            too_slow = self._read_speed(t0 + elapsed)
            if too_slow:
                return too_slow
            if self._speed_at is None and (t0 + elapsed - times[MARK_READY]
                                           > lim.calibration_timeout_s):
                return (f"the guest's speed measurement took over "
                        f"{lim.calibration_timeout_s:.0f} s: the guest is far too slow",
                        EXIT_TIMEOUT)
            return None
        assert self.deadline_s is not None
        if t0 + elapsed - self._speed_at > self.deadline_s:
            how = ("--timeout" if lim.fixed_timeout_s is not None else
                   f"budget {lim.budget_s:.0f} s at {self.slowdown:.1f}x")
            return (f"timeout: the command ran over {self.deadline_s:.0f} s ({how}) and was "
                    "killed (raise --budget or --timeout)", EXIT_TIMEOUT)
        return None
