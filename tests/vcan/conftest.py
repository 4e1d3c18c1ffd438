"""Skip everything in tests/vcan unless a SocketCAN vcan interface can be opened.

On machines without CAN in the kernel (ours and CI's) these tests only run inside the QEMU
guest of ``python tools/vcan_guest.py`` (see ``.ci/vcan`` and docs/vcan.md).  The skip is an
autouse fixture of this directory, so nothing is registered for the rest of the suite.  If
$DPHIL_VCAN is set (the guest sets it) a missing interface fails instead: a broken guest
must not pass as "all skipped".
"""

from __future__ import annotations

import functools
import os
import socket
from pathlib import Path

import pytest


@functools.cache
def vcan_unavailable_reason() -> str | None:
    """Why the vcan interface cannot be used here, or None if a raw CAN socket binds to it."""
    iface = os.environ.get("DPHIL_VCAN", "vcan0")
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (AttributeError, OSError) as err:
        return f"no SocketCAN in this kernel ({err}); run via .ci/vcan"
    try:
        sock.bind((iface,))
    except OSError as err:
        return f"cannot bind a CAN socket to {iface} ({err})"
    finally:
        sock.close()
    return None


@pytest.fixture(autouse=True)
def _require_vcan() -> None:
    """Skip without vcan; but fail if $DPHIL_VCAN names one (as in the guest) that is absent."""
    reason = vcan_unavailable_reason()
    if reason is None:
        return
    if os.environ.get("DPHIL_VCAN"):
        pytest.fail(f"DPHIL_VCAN is set but: {reason}")
    pytest.skip(reason)


@pytest.fixture
def artefact_dir(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    """Where a test leaves files for the host: $DPHIL_VCAN_OUT/<test name>, else tmp_path."""
    base = os.environ.get("DPHIL_VCAN_OUT")
    if not base:
        return tmp_path
    path = Path(base) / request.node.name
    path.mkdir(parents=True, exist_ok=True)
    return path
