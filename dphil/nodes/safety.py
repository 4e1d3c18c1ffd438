"""What stands between dphil's controller and real thrusters: arming, limits, zero on exit.

On a bus that can reach hardware, nothing is transmitted until the user arms the controller;
every command passes pitch-magnitude and pitch-rate limits (a non-finite value is replaced by
zero; a mapping's narrower ``range`` clips too); a rate-limited channel is ramped with
intermediate commands, so that while the controller runs the thruster never sees a larger step
than the limit allows, however long the self-triggered hold.  On exit the pitch channels are
commanded to zero at once, not ramped: zero is the safe state, a ramp of seconds could be cut
short by a kill (SIGKILL, a power loss) with pitch left on, and the thruster's own pitch servo
limits the rate of the actual pitch (docs/safety.md, H1 and H4).  The python-can ``virtual``
interface and SocketCAN ``vcan*`` interfaces cannot reach hardware and need no arming (a vcan
bridged to a real bus with cangw would; don't).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dphil.protocol.messages import CHANNELS, Command, Message
from dphil.protocol.node import Node

#: how often a rate-limited channel gets an intermediate command while ramping
RAMP_PERIOD_S = 0.1


@dataclass(frozen=True)
class SafetyLimits:
    """Limits on outgoing pitch commands."""

    max_pitch: float = 1.0  # |p_s| <= max_pitch
    max_pitch_rate_per_s: float = 0.0  # |change of p_s| <= rate * time since last send; 0 = off

    def __post_init__(self) -> None:
        if not 0.0 <= self.max_pitch <= 1.0:  # NaN fails too
            raise ValueError(f"--max-pitch {self.max_pitch!r}: must be in [0, 1]")
        if not (math.isfinite(self.max_pitch_rate_per_s) and self.max_pitch_rate_per_s >= 0.0):
            raise ValueError(f"--max-pitch-rate {self.max_pitch_rate_per_s!r}: must be a "
                             "finite number >= 0 per second (0 = off)")


def reaches_hardware(interface: str, channel: str | None) -> bool:
    """False only for buses that cannot reach a real thruster (virtual, vcan*)."""
    if interface in ("virtual", "inproc"):  # python-can virtual, dphil.canbus.inproc
        return False
    return not (interface == "socketcan" and (channel or "").startswith("vcan"))


class CommandGate:
    """Applies the limits to outgoing commands and counts what it changed or held back.

    Pitch starts from zero: the first command of a channel is rate-limited against 0 at the
    time of the first send.  While a channel is short of its target because of the rate limit,
    :meth:`ramp` gives the next intermediate command.
    """

    def __init__(self, limits: SafetyLimits, armed: bool,
                 bounds: dict[str, tuple[float, float]] | None = None) -> None:
        self.limits = limits
        self.armed = armed
        m = limits.max_pitch  # per channel: --max-pitch, within what the wire can carry
        self.bounds = {ch: (max(-m, lo), min(m, hi)) for ch, (lo, hi) in (bounds or {}).items()}
        self._default = (-m, m)
        self.last: dict[str, tuple[float, float]] = {}  # channel -> (t, value sent)
        self.target: dict[str, float] = {}  # channel -> value the controller asked for
        self.t0: float | None = None
        self.clipped = 0
        self.rate_limited = 0
        self.non_finite = 0
        self.held_back = 0
        self.ramp_commands = 0

    def _limit(self, t_s: float, channel: str, value: float) -> float:
        lim = self.limits
        if not math.isfinite(value):
            self.non_finite += 1
            value = 0.0
        lo, hi = self.bounds.get(channel, self._default)
        v = max(lo, min(hi, value))
        if v != value:
            self.clipped += 1
        self.target[channel] = v
        if lim.max_pitch_rate_per_s > 0.0:
            t_prev, v_prev = self.last.get(channel, (self.t0 if self.t0 is not None else t_s,
                                                     0.0))
            step = lim.max_pitch_rate_per_s * max(0.0, t_s - t_prev)
            limited = v_prev + max(-step, min(step, v - v_prev))
            if limited != v:
                self.rate_limited += 1
            v = limited
        self.last[channel] = (t_s, v)
        return v

    def filter(self, t_s: float, messages: list[Message]) -> list[Message]:
        """The messages that may go out at ``t_s``, pitch commands limited."""
        if self.t0 is None:
            self.t0 = t_s
        if not self.armed:
            n = sum(isinstance(m, Command) for m in messages)
            self.held_back += n
            return [m for m in messages if not isinstance(m, Command)]
        out: list[Message] = []
        for m in messages:
            if isinstance(m, Command) and m.channel.startswith("p"):
                m = Command(m.channel, self._limit(t_s, m.channel, m.value))
            out.append(m)
        return out

    def ramp(self, t_s: float) -> list[Command]:
        """Intermediate commands for channels still short of their target (rate limit)."""
        if not self.armed or self.limits.max_pitch_rate_per_s <= 0.0:
            return []
        out = []
        for ch, target in self.target.items():
            t_prev, v_prev = self.last[ch]
            if v_prev != target and t_s - t_prev >= RAMP_PERIOD_S - 1e-9:
                out.append(Command(ch, target))  # filter() limits it to the next step
        self.ramp_commands += len(out)
        return out

    def zero(self) -> list[Command]:
        """Zero pitch on every pitch channel (bearing left where it is)."""
        return [Command(ch, 0.0) for ch in CHANNELS if ch.startswith("p")]

    def report(self) -> dict[str, int | bool]:
        """Counts for the summary."""
        return {"armed": self.armed, "clipped": self.clipped, "rate_limited": self.rate_limited,
                "non_finite": self.non_finite, "held_back": self.held_back,
                "ramp_commands": self.ramp_commands}


class GatedController:
    """The controller node with the gate's ramp commands added to its output each step (a
    wrapper, not a Node subclass, so that trace, tx and events stay the inner node's)."""

    def __init__(self, inner: Node, gate: CommandGate, dt_s: float,
                 clock: object = None) -> None:
        self.inner = inner
        self.gate = gate
        self.dt = dt_s
        self.clock = clock  # callable giving the time the port stamps frames with, or None
        self.name = inner.name

    def __getattr__(self, name: str) -> object:  # trace, tx, events, start, ... of the inner
        return getattr(self.inner, name)

    def handle(self, msg: Message) -> None:
        self.inner.handle(msg)

    def step(self, k: int) -> list[Message]:
        out = self.inner.step(k)
        t = self.clock() if callable(self.clock) else k * self.dt
        sent = {m.channel for m in out if isinstance(m, Command)}
        return out + [c for c in self.gate.ramp(t) if c.channel not in sent]
