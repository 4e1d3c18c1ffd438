"""Constants, the tool's error and the host-tool helpers of the vcan guest runner."""

from __future__ import annotations

import shlex
import shutil
import subprocess
import sys
from collections.abc import Sequence

#: Modules the guest needs, in the order found to work; the real order is taken from the
#: kernel's modules.dep so that renamed or new dependencies are handled.
GUEST_MODULES: tuple[str, ...] = (
    "virtio_ring",
    "virtio",
    "virtio_pci_legacy_dev",
    "virtio_pci_modern_dev",
    "virtio_pci",
    "9pnet",
    "9pnet_virtio",
    "netfs",
    "fscache",
    "9p",
    "can",
    "can-raw",
    "can-dev",
    "vcan",
)


#: Host environment variables handed to the command in the guest (if set on the host).
PASSED_ENV: tuple[str, ...] = (
    "PATH",
    "VIRTUAL_ENV",
    "HOME",
    "PYTHONPATH",
    "LANG",
    "LC_ALL",
    "LC_CTYPE",
    "TZ",
    "TERM",
    "CI",
    "PYTHONHASHSEED",
    "PYTEST_ADDOPTS",
)


APT_PACKAGES = "qemu-system-x86 busybox-static cpio kmod"


SETUP_HINT = f"install with: apt-get install -y {APT_PACKAGES} (or run .ci/vcan-setup)"


EXIT_TOOL = 125


EXIT_TIMEOUT = 124


MARK_INIT = "DPHIL-VCAN-INIT"


MARK_READY = "DPHIL-VCAN-READY"


MARK_DONE = "DPHIL-VCAN-DONE"


MARK_ERROR = "DPHIL-VCAN-ERROR:"


NINEP_OPTS = "trans=virtio,version=9p2000.L,msize=262144"


CONSOLE_TAIL_LINES = 40


class VcanGuestError(Exception):
    """A failure of the tool itself (not of the command); carries the exit code to use."""

    def __init__(self, message: str, code: int = EXIT_TOOL) -> None:
        super().__init__(message)
        self.code = code


def log(msg: str, quiet: bool = False) -> None:
    """Progress line on stderr (the command's own output goes to stdout/stderr as is)."""
    if not quiet:
        print(f"vcan-guest: {msg}", file=sys.stderr, flush=True)


def need_tool(name: str, package: str) -> str:
    """Path of a host tool, or a clear error naming the Debian package that has it."""
    found = shutil.which(name)
    if found is None:
        raise VcanGuestError(f"{name} not found on PATH (Debian package {package}); {SETUP_HINT}")
    return found


def run_tool(cmd: Sequence[str], what: str, **kw: object) -> subprocess.CompletedProcess[str]:
    """Run a host tool, turning a failure into a :class:`VcanGuestError` with its output."""
    proc = subprocess.run(list(cmd), capture_output=True, text=True, check=False, **kw)  # type: ignore[call-overload]
    if proc.returncode != 0:
        out = (proc.stdout + proc.stderr).strip()
        raise VcanGuestError(f"{what} failed ({shlex.join(cmd)}, exit {proc.returncode}):\n{out}")
    return proc
