"""A python-can bus that cannot transmit: what an unarmed role gets on a bus that reaches
hardware.  Every frame a node tries to send (commands, heartbeats, SimAck, anything) is held
back and counted; reception is the inner bus's, unchanged."""

from __future__ import annotations

from typing import Any

import can


class ListenOnlyBus(can.BusABC):
    """Wraps ``inner``: ``send`` never reaches it; ``recv`` and filters are passed through."""

    def __init__(self, inner: can.BusABC, **kwargs: Any) -> None:
        self.inner = inner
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
        return {"listen_only": True, "held_back": self.held_back,
                "held_back_by_id": {f"0x{k:03X}": v
                                    for k, v in sorted(self.held_back_by_id.items())}}
