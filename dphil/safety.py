"""What stands between dphil's controller and real thrusters: arming, limits, zero on exit.

On a bus that can reach hardware, nothing is transmitted until the user arms the controller;
every command passes pitch-magnitude and pitch-rate limits; on exit the pitch channels are
commanded to zero.  The python-can ``virtual`` interface and SocketCAN ``vcan*`` interfaces
cannot reach hardware and need no arming.
"""

from __future__ import annotations

from dataclasses import dataclass

from dphil.messages import CHANNELS, Command, Message


@dataclass(frozen=True)
class SafetyLimits:
    """Limits on outgoing pitch commands."""

    max_pitch: float = 1.0  # |p_s| <= max_pitch
    max_pitch_rate_per_s: float = 0.0  # |change of p_s| <= rate * time since last send; 0 = off

    def __post_init__(self) -> None:
        if not 0.0 <= self.max_pitch <= 1.0:
            raise ValueError("max_pitch must be in [0, 1]")
        if self.max_pitch_rate_per_s < 0.0:
            raise ValueError("max_pitch_rate_per_s must be >= 0")


def reaches_hardware(interface: str, channel: str | None) -> bool:
    """False only for buses that cannot reach a real thruster (virtual, vcan*)."""
    if interface == "virtual":
        return False
    return not (interface == "socketcan" and (channel or "").startswith("vcan"))


class CommandGate:
    """Applies the limits to outgoing commands and counts what it changed or held back."""

    def __init__(self, limits: SafetyLimits, armed: bool) -> None:
        self.limits = limits
        self.armed = armed
        self.last: dict[str, tuple[float, float]] = {}  # channel -> (t, value sent)
        self.clipped = 0
        self.rate_limited = 0
        self.held_back = 0

    def filter(self, t_s: float, messages: list[Message]) -> list[Message]:
        """The messages that may go out at ``t_s``, pitch commands limited."""
        if not self.armed:
            n = sum(isinstance(m, Command) for m in messages)
            self.held_back += n
            return [m for m in messages if not isinstance(m, Command)]
        out: list[Message] = []
        lim = self.limits
        for m in messages:
            if isinstance(m, Command) and m.channel.startswith("p"):
                v = max(-lim.max_pitch, min(lim.max_pitch, m.value))
                if v != m.value:
                    self.clipped += 1
                prev = self.last.get(m.channel)
                if lim.max_pitch_rate_per_s > 0.0 and prev is not None:
                    step = lim.max_pitch_rate_per_s * (t_s - prev[0])
                    limited = prev[1] + max(-step, min(step, v - prev[1]))
                    if limited != v:
                        self.rate_limited += 1
                    v = limited
                self.last[m.channel] = (t_s, v)
                m = Command(m.channel, v)
            out.append(m)
        return out

    def zero(self) -> list[Command]:
        """Zero pitch on every pitch channel (bearing left where it is)."""
        return [Command(ch, 0.0) for ch in CHANNELS if ch.startswith("p")]

    def report(self) -> dict[str, int | bool]:
        """Counts for the summary."""
        return {"armed": self.armed, "clipped": self.clipped, "rate_limited": self.rate_limited,
                "held_back": self.held_back}
