"""One thruster ECU: last received pitch ratio p_s (and bearing, for the azimuth), hysteresis
(eq. (5), solved exactly per step by dphil.model.hysteresis), optional pitch-servo and slew rate
limits, thrust kappa * u_p, feedback on change or at least every ``feedback_period_s``.

Watchdog: if neither a heartbeat nor a command of the controller arrives within
``controller_timeout_s``, the ECU goes to failsafe: it holds the last pitch for
``failsafe_hold_s``, then ramps the pitch ratio to zero at ``failsafe_ramp_per_s``, and reports
FAILSAFE in its status; the ramp drives the actual pitch (the servo) to neutral, so thrust goes
to zero whatever the hysteresis' memory; it leaves failsafe as soon as the controller is heard
again.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from dphil.model.hysteresis import jump
from dphil.model.ship import wrap_pi
from dphil.model.thrusters import ThrusterParams, signed_sqrt
from dphil.protocol.messages import (
    Command,
    Heartbeat,
    Message,
    NmtCommand,
    NmtCommandSpecifier,
    NmtState,
    NodeId,
    ThrusterFeedback,
    ThrusterStatus,
)
from dphil.protocol.node import Node
from dphil.scenario import ProtocolParams, WatchdogParams

#: NMT command specifier -> the state it puts a slave in (CiA 301)
_NMT_TRANSITIONS: dict[int, NmtState] = {
    NmtCommandSpecifier.START: NmtState.OPERATIONAL,
    NmtCommandSpecifier.STOP: NmtState.STOPPED,
    NmtCommandSpecifier.ENTER_PRE_OPERATIONAL: NmtState.PRE_OPERATIONAL,
    NmtCommandSpecifier.RESET_NODE: NmtState.PRE_OPERATIONAL,
    NmtCommandSpecifier.RESET_COMMUNICATION: NmtState.PRE_OPERATIONAL,
}


def _first_step_beyond(timeout_s: float, dt_s: float) -> int:
    """The smallest m >= 1 with m * dt_s > timeout_s, as the watchdog computes the age."""
    m = max(1, int(timeout_s / dt_s) - 1)
    while m > 1 and (m - 1) * dt_s > timeout_s:
        m -= 1
    while m * dt_s <= timeout_s:
        m += 1
    return m


def _state_name(state: int) -> str:
    try:
        return NmtState(state).name
    except ValueError:
        return f"0x{state:02X}"


class ThrusterEcu(Node):
    """The ECU of thruster ``number`` (1..6)."""

    def __init__(self, number: int, params: ThrusterParams, protocol: ProtocolParams,
                 dt_s: float, watchdog: WatchdogParams | None = None,
                 outages_s: Sequence[tuple[float, float]] = ()) -> None:
        super().__init__()
        self.number = number
        self.name = f"ecu{number}"
        self.p = params
        self.dt = dt_s
        self.pitch_channel = f"p{number}"
        self.bearing_channel = f"beta{number}" if params.kind == "azimuth" else None
        self.p_target = 0.0  # last received p_s
        self.p_cmd = 0.0  # servo position (follows p_target within the rate limit)
        self.v = 0.0  # v_p = |p_cmd| p_cmd
        self.u = 0.0  # u_p, the hysteresis output
        self.bearing_target = 0.0  # rad
        self.bearing = 0.0  # rad
        self.status = ThrusterStatus.READY
        self.protocol = protocol
        self._last_fb: tuple[float, float, int] | None = None
        self._last_fb_k = -(10**9)
        self._fb_every = max(1, round(protocol.feedback_period_s / dt_s))
        self._hb_every = max(1, round(protocol.heartbeat_period_s / dt_s))
        self.node_id = int(NodeId.ecu(number))
        self.watchdog = watchdog or WatchdogParams()
        self._heard = True  # the controller counts as heard at start-up
        self.controller_state = int(NmtState.OPERATIONAL)  # as its heartbeats last said
        # this ECU's own NMT state (CANopen slave; it starts itself: OPERATIONAL at power-on)
        self.nmt_state = int(NmtState.OPERATIONAL)
        self._bootup_pending = False
        self._state_changed = False
        self._nmt_event: str | None = None
        self._last_heard_k = 0
        self.failsafe_since: int | None = None
        self.off = False  # lost (a thruster_loss event): no thrust, no frames, deaf
        # steps before this one change nothing unless a message arrives (see _settle)
        self._idle_until = 0
        self._touched = True
        self._thrust = 0.0
        self._quiet_from = -1  # the first of the quiet steps whose trace rows are not written
        self._quiet_to = -1  # and the step after the last of them
        self._timeout_k = _first_step_beyond(self.watchdog.controller_timeout_s, dt_s)
        self.set_outages(outages_s)

    def set_outages(self, windows_s: Sequence[tuple[float, float]]) -> None:
        """thruster_loss events: the windows [t0 s, t1 s) in which this thruster stops with its
        ECU; at t1 the ECU restarts (power-on state, boot-up heartbeat)."""
        self._outages = tuple((round(t0 / self.dt), round(t1 / self.dt))
                              for t0, t1 in sorted(windows_s))
        self._next_edge = min((k0 for k0, _ in self._outages), default=1 << 62)
        self._idle_until = 0

    def _outage_edge(self, k: int) -> None:
        """Stop (lost) or restart (regained) at step k; either way from the power-on state."""
        off = any(k0 <= k < k1 for k0, k1 in self._outages)
        self._next_edge = min((e for w in self._outages for e in w if e > k), default=1 << 62)
        if off == self.off:
            return
        self.off = off
        self.p_target = self.p_cmd = self.v = self.u = 0.0
        self.bearing_target = self.bearing
        self.failsafe_since = None
        self._heard, self._last_heard_k, self._last_fb = True, k, None
        if off:
            self.event(k, "thruster lost (event): ECU off, no thrust")
            return
        self.nmt_state = self.controller_state = int(NmtState.OPERATIONAL)  # it starts itself
        self._bootup_pending = True
        self.event(k, "thruster regained (event): ECU restarted")

    def start(self, n_steps: int) -> None:
        """Allocate the trace for a run of ``n_steps``."""
        self.allocate_trace(n_steps, {"v_p": 1, "u_p": 1, "thrust_n": 1, "bearing": 1})
        self._quiet_from = -1

    def handle(self, msg: Message) -> None:
        self._touched = True
        if self.off:
            return
        if isinstance(msg, NmtCommand):
            if msg.node in (0, self.node_id):
                self._nmt(msg.command)
            return
        if isinstance(msg, Heartbeat):
            if msg.node == int(NodeId.CONTROLLER):
                self._controller_heartbeat(msg.state)
            return
        if self.controller_state != NmtState.OPERATIONAL or \
                self.nmt_state != NmtState.OPERATIONAL:
            return  # a stopped controller commands nothing; a stopped ECU applies nothing
        if isinstance(msg, Command):
            if msg.channel == self.pitch_channel:
                self.p_target = min(1.0, max(-1.0, msg.value))
                self._heard = True
            elif msg.channel == self.bearing_channel:
                self.bearing_target = math.radians(msg.value)
                self._heard = True

    def _nmt(self, command: int) -> None:
        """NMT slave (CiA 301): start, stop, pre-operational; a reset sends the boot-up
        heartbeat and enters PRE-OPERATIONAL (an NMT master must start the node again)."""
        new = _NMT_TRANSITIONS.get(int(command))
        if new is None:
            return  # not an NMT command this slave knows: ignored, as CiA 301 says
        if command in (NmtCommandSpecifier.RESET_NODE, NmtCommandSpecifier.RESET_COMMUNICATION):
            self._bootup_pending = True
        if int(new) != self.nmt_state or self._bootup_pending:
            self._nmt_event = f"NMT {NmtCommandSpecifier(command).name}: now {new.name}"
        self.nmt_state = int(new)

    def _controller_heartbeat(self, state: int) -> None:
        """CANopen heartbeat consumer: only OPERATIONAL counts as alive; a controller that
        reports STOPPED or PRE-OPERATIONAL is as good as silent, so the watchdog's timeout
        takes the ECU to failsafe."""
        if state != self.controller_state:
            self.controller_state = state
            self._state_changed = True
        if state == NmtState.OPERATIONAL:
            self._heard = True

    def _watchdog(self, k: int) -> None:
        """Failsafe when the controller is lost: hold, then ramp the pitch to zero."""
        wd = self.watchdog
        if self._nmt_event is not None:
            self.event(k, self._nmt_event)
            self._nmt_event = None
        if self.nmt_state != NmtState.OPERATIONAL:
            self._ramp_to_neutral(k, "not OPERATIONAL")  # stopped: no command, pitch neutral
            self._last_heard_k = k
            return
        if self._state_changed:
            self._state_changed = False
            self.event(k, f"controller NMT state {_state_name(self.controller_state)}")
        if self._heard:
            self._heard = False
            self._last_heard_k = k
            if self.failsafe_since is not None:
                self.failsafe_since = None
                self.event(k, "controller heard again: failsafe left")
            return
        age_s = (k - self._last_heard_k) * self.dt
        if self.failsafe_since is None:
            if age_s > wd.controller_timeout_s:
                self.failsafe_since = k
                self.event(k, f"controller lost ({age_s:.2f} s silent): failsafe, holding "
                              f"pitch {self.p_target:+.3f}")
            return
        if (k - self.failsafe_since) * self.dt >= wd.failsafe_hold_s:
            self._ramp_to_neutral(k, "failsafe")

    def _ramp_to_neutral(self, k: int, why: str) -> None:
        """Drive the pitch servo itself to neutral at the failsafe ramp rate: the actual pitch
        p_h (and so the thrust) ramps to zero, not just the command, which the backlash-like
        hysteresis of eq. (5) would leave with a residual u_p."""
        if self.p_target == 0.0 and self.u == 0.0:
            return
        step = self.watchdog.failsafe_ramp_per_s * self.dt
        self.p_target = math.copysign(max(0.0, abs(self.p_target) - step), self.p_target)
        p_h = signed_sqrt(self.u)
        p_h = math.copysign(max(0.0, abs(p_h) - step), p_h)
        self.u = abs(p_h) * p_h
        if self.p_target == 0.0 and self.u == 0.0:
            self.p_cmd = self.v = 0.0  # servo at neutral, hysteresis state reset with it
            self.event(k, f"{why}: pitch ramped to zero")

    @property
    def thrust_n(self) -> float:
        """Thrust kappa_i u_p, limited to the thruster's capacity."""
        return self.p.kappa_n * min(1.0, max(-1.0, self.u))

    def _servo(self) -> None:
        """Move the pitch servo and the azimuth toward their targets; hysteresis on the way."""
        p = self.p
        target = self.p_target
        if p.pitch_rate_per_s > 0.0:
            step = p.pitch_rate_per_s * self.dt
            target = self.p_cmd + max(-step, min(step, target - self.p_cmd))
        if target != self.p_cmd:
            v_new = abs(target) * target
            self.u = jump(self.u, self.v, v_new, p.xi, p.zeta, p.k_p)  # eq. (5) along the move
            self.v = v_new
            self.p_cmd = target
        if self.bearing_channel is not None:
            err = wrap_pi(self.bearing_target - self.bearing)
            if p.bearing_rate_deg_s > 0.0:
                step = math.radians(p.bearing_rate_deg_s) * self.dt
                err = max(-step, min(step, err))
            self.bearing = wrap_pi(self.bearing + err)

    def step(self, k: int) -> list[Message]:
        if k < self._idle_until and not self._touched:  # nothing can change (see _settle)
            if self._quiet_from < 0:
                self._quiet_from = k
            self._quiet_to = k + 1
            return []
        if self._quiet_from >= 0:
            self._write_quiet()
        out = self._step(k)
        self._settle(k)
        return out

    def _write_quiet(self) -> None:
        """The trace rows of the quiet steps since the last step done in full: the values that
        step left, which no quiet step changes (one slice per column, not a write per step)."""
        a, b = self._quiet_from, self._quiet_to
        tr = self.trace
        if tr:
            b = min(b, len(tr["v_p"]))
            if a < b:
                tr["v_p"][a:b] = self.v
                tr["u_p"][a:b] = self.u
                tr["thrust_n"][a:b] = self._thrust
                tr["bearing"][a:b] = self.bearing
        self._quiet_from = -1  # after the writes: a stop in between leaves them to finish()

    def finish(self, n_steps: int) -> None:
        """Write the rows of the quiet steps at the end (also of a run stopped early)."""
        if self._quiet_from >= 0:
            self._write_quiet()

    def _settle(self, k: int) -> None:
        """After step k: the steps before ``_idle_until`` change nothing and send nothing if
        no message arrives meanwhile: the servo is at its targets (a bearing already wrapped),
        the ECU and its watchdog are in their quiet states, and until then no heartbeat, no
        periodic feedback, no watchdog timeout and no outage edge is due.  ``step`` then only
        writes the trace (the values of this step)."""
        self._touched = False
        if (self.off or self.failsafe_since is not None or self._heard
                or self.nmt_state != NmtState.OPERATIONAL or self._bootup_pending
                or self._nmt_event is not None or self._state_changed
                or self.p_target != self.p_cmd
                or (self.bearing_channel is not None
                    and (self.bearing_target != self.bearing
                         or wrap_pi(self.bearing) != self.bearing))):
            self._idle_until = 0
            return
        heartbeat = (k // self._hb_every + 1) * self._hb_every
        self._idle_until = min(self._next_edge, heartbeat, self._last_fb_k + self._fb_every,
                               self._last_heard_k + self._timeout_k)

    def _step(self, k: int) -> list[Message]:
        if k >= self._next_edge:
            self._outage_edge(k)
        if self.off:
            tr = self.trace
            if tr and k < len(tr["v_p"]):
                tr["v_p"][k] = tr["u_p"][k] = tr["thrust_n"][k] = 0.0
                tr["bearing"][k] = self.bearing
            return []
        out: list[Message] = []
        self._watchdog(k)
        self._servo()
        thrust = self._thrust = self.thrust_n
        status = ThrusterStatus.READY
        if abs(self.u) > 1.0:
            status |= ThrusterStatus.SATURATED
        if self.failsafe_since is not None:
            status |= ThrusterStatus.FAILSAFE
        self.status = status
        bearing_deg = math.degrees(self.bearing)
        last = self._last_fb
        operational = self.nmt_state == NmtState.OPERATIONAL  # PDOs only when OPERATIONAL
        if operational and (
            last is None
            or abs(thrust - last[0]) > self.protocol.feedback_deadband_n
            or abs(bearing_deg - last[1]) > 0.01
            or int(status) != last[2]
            or k - self._last_fb_k >= self._fb_every
        ):
            pitch = max(-1.0, min(1.0, signed_sqrt(self.u)))
            out.append(ThrusterFeedback(self.number, pitch, thrust, bearing_deg, int(status)))
            self._last_fb = (thrust, bearing_deg, int(status))
            self._last_fb_k = k
        if self._bootup_pending:  # after a reset: the boot-up message, then the heartbeats
            self._bootup_pending = False
            out.append(Heartbeat(self.node_id, int(NmtState.BOOTUP)))
        elif k % self._hb_every == 0:
            out.append(Heartbeat(self.node_id, self.nmt_state))
        tr = self.trace
        if tr and k < len(tr["v_p"]):
            tr["v_p"][k] = self.v
            tr["u_p"][k] = self.u
            tr["thrust_n"][k] = thrust
            tr["bearing"][k] = self.bearing
        return out
