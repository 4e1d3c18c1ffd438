"""A python-can bus that cannot transmit: what an unarmed role gets on a bus that reaches
hardware.  Every frame a node tries to send (commands, heartbeats, SimAck, anything) is held
back and counted; reception is the inner bus's, unchanged.

Held back in software is not enough: a CAN controller in its normal mode takes part in the
bus by itself, acknowledging every frame it receives and sending error frames when it sees an
error (at a wrong bitrate, a burst of them that can take the whole bus down).  So the bus is
also opened with its controller listen-only where the interface has such a mode
(:data:`SILENT_OPEN`, from python-can's interface documentation), or a SocketCAN link must be
set listen-only (``ip link set can0 type can ... listen-only on``); where dphil knows no way,
an unarmed role is refused unless the user accepts an active controller (``--allow-acks``).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

#: python-can interfaces and the open arguments that make their CAN controller listen-only
#: (no acknowledge bit, no error frame, nothing sent); a plugin interface may add itself
SILENT_OPEN: dict[str, dict[str, Any]] = {
    "pcan": {"state": can.BusState.PASSIVE},
    "systec": {"state": can.BusState.PASSIVE},
    "kvaser": {"driver_mode": False},  # canlib's DRIVER_MODE_SILENT
    "vector": {"listen_only": True},
    "slcan": {"listen_only": True},
    "nixnet": {"listen_only": True},
    "seeedstudio": {"operation_mode": "silent"},
}
#: interfaces that are software only, without a CAN controller to silence
NO_CONTROLLER: set[str] = {"virtual", "inproc", "udp_multicast"}


class NotSilent(Exception):
    """dphil knows no way to open this bus with its controller listen-only."""


@dataclass(frozen=True)
class Silence:
    """How an unarmed role's bus is opened: the extra open arguments, and what that means."""

    how: str
    kwargs: dict[str, Any] = field(default_factory=dict)


def silence(interface: str, channel: str | None) -> Silence:
    """How to open ``interface`` so that its CAN controller sends nothing at all; NotSilent
    (saying what to do) where dphil knows no way."""
    if interface in NO_CONTROLLER:
        return Silence("a software bus, no CAN controller")
    if interface in SILENT_OPEN:
        kwargs = SILENT_OPEN[interface]
        args = ", ".join(f"{k}={v}" for k, v in kwargs.items())
        return Silence(f"its CAN controller opened listen-only ({args})", kwargs)
    if interface == "socketcan":
        mode = socketcan_mode(channel or "")
        if mode == "listen-only":
            return Silence(f"{channel} is set listen-only")
        if mode == "virtual":
            return Silence(f"{channel} is a virtual CAN link, no CAN controller")
        if mode == "missing":  # no such link, or not a CAN one: opening it fails, naming it
            return Silence(f"{channel}: no CAN link of that name")
        if not channel:
            raise NotSilent("no channel: SocketCAN would listen on every CAN link; give "
                            "-c/--channel")
        why = ("is not set listen-only" if mode == "active" else
               "cannot be checked (iproute2's `ip -details -json link` does not say it is a "
               "CAN controller set listen-only)")
        raise NotSilent(f"SocketCAN link {channel} {why}: its CAN controller would acknowledge "
                        f"frames and send error frames; set it with `ip link set {channel} down; "
                        f"ip link set {channel} type can bitrate B listen-only on; ip link set "
                        f"{channel} up`")
    raise NotSilent(f"python-can's {interface} interface has no listen-only mode that dphil "
                    "knows: its CAN controller would acknowledge frames and send error frames")


def _link_exists(channel: str) -> bool:
    return (Path("/sys/class/net") / channel).exists()


def socketcan_mode(channel: str) -> str:
    """SocketCAN link ``channel``: "listen-only" or "active" (a CAN controller, its ctrlmode
    from ``ip -details -json link``), "virtual" (vcan, vxcan: no controller), "missing" (no
    such link, or one that is not CAN: opening it fails), or "unknown" (no channel, which
    SocketCAN takes as every CAN link; no ``ip``; a CAN link of a kind it does not say, as
    slcan before Linux 6.0): refused."""
    if not channel:
        return "unknown"
    if not _link_exists(channel):
        return "missing"
    ip = shutil.which("ip")
    if ip is None:
        return "unknown"
    try:
        out = subprocess.run([ip, "-details", "-json", "link", "show", "dev", channel],
                             capture_output=True, text=True, timeout=10, check=True).stdout
        (link,) = json.loads(out)
        info = link.get("linkinfo") or {}
        link_type = link.get("link_type")
    except (OSError, subprocess.SubprocessError, ValueError, KeyError, TypeError,
            AttributeError):
        return "unknown"
    if link_type != "can":  # lo, eth0: opening it as SocketCAN fails, naming it
        return "missing"
    kind = info.get("info_kind")
    if kind in ("vcan", "vxcan"):
        return "virtual"
    if kind != "can":  # a CAN link that does not say what it is
        return "unknown"
    listen = "LISTEN-ONLY" in info.get("info_data", {}).get("ctrlmode", [])
    return "listen-only" if listen else "active"


class ListenOnlyBus(can.BusABC):
    """Wraps ``inner``: ``send`` never reaches it; ``recv`` and filters are passed through."""

    def __init__(self, inner: can.BusABC, controller: str = "", **kwargs: Any) -> None:
        self.inner = inner
        self.controller = controller  # how its CAN controller was opened (Silence.how)
        self.held_back = 0
        self.held_back_by_id: dict[int, int] = {}
        super().__init__(channel=getattr(inner, "channel", None) or "", can_filters=None,
                         **kwargs)
        self.channel_info = f"listen-only {getattr(inner, 'channel_info', inner)}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.held_back += 1
        arb = msg.arbitration_id
        self.held_back_by_id[arb] = self.held_back_by_id.get(arb, 0) + 1

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout), True  # the inner bus has applied its own filters

    def set_filters(self, filters: can.typechecking.CanFilters | None = None) -> None:
        self.inner.set_filters(filters)

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()

    def report(self) -> dict[str, Any]:
        """What was held back, for the role's report."""
        return {"listen_only": True, "controller": self.controller, "held_back": self.held_back,
                "held_back_by_id": {f"0x{k:03X}": v
                                    for k, v in sorted(self.held_back_by_id.items())}}
