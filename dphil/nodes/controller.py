"""The DP controller node: NN observer, backstepping law, allocation and one transmission
policy per channel; it sends a channel's command only when that channel's policy says so.

Watchdogs: a thruster whose feedback stays away for ``feedback_timeout_s`` (ECU dead, feedback
lost) or that reports FAILSAFE or FAULT is taken out of the allocation (degraded mode, as for a
DP class 2 single failure) and every channel is re-sent at once; it is taken back when its
feedback returns healthy.  A position measurement older than ``measurement_timeout_s`` is stale:
the observer then runs on its own prediction (dead reckoning) until a fresh one arrives.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from dphil.control.backstepping import Backstepping
from dphil.control.dp_filter import DpFilter
from dphil.control.observer import NnObserver
from dphil.control.triggers import TransmissionPolicy
from dphil.errors import NonFiniteState
from dphil.model.sensors import steps_between_fixes
from dphil.model.ship import wrap_pi
from dphil.model.thrusters import Allocation, azimuth_polar, column, signed_sqrt
from dphil.nodes.trace import TraceRows
from dphil.protocol.messages import (
    CHANNELS,
    Command,
    Heartbeat,
    Message,
    NmtState,
    NodeId,
    PositionMeasurement,
    ThrusterFeedback,
    ThrusterStatus,
)
from dphil.protocol.node import Node
from dphil.scenario import Scenario


class ControllerNode(Node):
    """Observer (12) + control law (16)-(21), (31)-(33) + policies (23)-(24) per channel."""

    name = "controller"

    def __init__(self, sc: Scenario, policies: list[TransmissionPolicy]) -> None:
        super().__init__()
        self.sc = sc
        self.dt = sc.run.dt_s
        self.thrusters = sc.thrusters
        self.mass = sc.ship.mass_matrix()
        eta0 = (sc.run.eta0[0], sc.run.eta0[1], math.radians(sc.run.eta0[2]))
        eta_d = (sc.run.eta_d[0], sc.run.eta_d[1], math.radians(sc.run.eta_d[2]))
        self.eta: tuple[float, float, float] = eta0  # last measured eta
        self.have_measurement = False
        self.alloc = Allocation(sc.thrusters)
        self.observer = NnObserver(sc.observer, self.mass, eta0)
        self.law = Backstepping(sc.controller, self.mass, self.alloc, eta_d, eta0)
        sched = sc.schedule()  # setpoints events: eta_d follows the operator's moves
        self._eta_d_at = sched.eta_d if sched.has_moves else None
        self.policies = policies
        self.thrust_fb = [0.0] * 6  # reported thrust per thruster, N
        self.bearing_fb = [0.0] * 6  # reported bearing per thruster, rad
        self._cols = [column(t, 0.0) for t in sc.thrusters]  # T(beta) at the reported bearing
        self._tau: tuple[float, float, float] | None = None  # tau_applied() until news
        self.held = [0.0] * 7  # value each thruster holds (v_p, v_p6 and bearing in rad)
        self.held_mag = [0.0] * 7
        self._prev_law: tuple[float, ...] | None = None
        self._rate = [0.0] * 7  # filtered |d(omega)/dt| per channel (channel metric)
        self._rate_a = math.exp(-self.dt / sc.trigger.omega_dot_filter_s)
        self._wake = -math.inf  # no channel can be due before this sim time
        self._nn_k = -2  # the last step that updated the NN weights
        #: step k's values for catch_up() (the updates to step k + 1), until it has run
        self._deferred: tuple[Any, ...] | None = None
        self._nn_ahead: tuple[Any, ...] | None = None  # _nn_terms for the next step
        self._trace_n = 0  # steps in the trace (0: none)
        self._rows = TraceRows([])
        self._held_row = tuple(self.held)  # held, as of the last transmission
        self.hb_every = max(1, round(sc.protocol.heartbeat_period_s / self.dt))
        self._heartbeat = Heartbeat(int(NodeId.CONTROLLER), int(NmtState.OPERATIONAL))
        self.tx: list[tuple[int, str, float]] = []  # (step, channel, value sent)
        wd = sc.watchdog
        self._fb_timeout = max(1, round(wd.feedback_timeout_s / self.dt))
        self._meas_timeout = max(1, round(wd.measurement_timeout_s / self.dt))
        self._fb_heard = [True] * 6
        self._fb_healthy = [True] * 6
        self._ecu_operational = [True] * 6  # as each ECU's NMT heartbeat last said
        self._fb_last_k = [0] * 6
        self._fb_news = True  # feedback or an ECU heartbeat arrived since the last check
        self._fb_deadline = -1  # until this step no thruster can fall silent
        self.enabled = [True] * 6  # thrusters in the allocation
        self._meas_heard = False
        self._meas_last_k = 0
        self.stale = False
        self.stale_steps = 0
        self.dp_filter: DpFilter | None = None  # DP measurement filter ahead of eq. (12)
        if sc.dp_filter.enabled:
            every = (steps_between_fixes(sc.sensors, self.dt) if sc.sensors.enabled
                     else max(1, round(sc.protocol.measurement_period_s / self.dt)))
            self.dp_filter = DpFilter(sc.dp_filter, self.mass, sc.ship.linear_damping(),
                                      every * self.dt)

    def start(self, n_steps: int) -> None:
        """Allocate the trace for a run of ``n_steps``."""
        self.allocate_trace(n_steps, {"eta_hat": 3, "nu_hat": 3, "alpha2": 3, "omega": 7,
                                      "held": 7, "lambda_hat": 7, "w_norm": 3, "rate": 7})
        tr = self.trace
        self._trace_n = len(tr["omega"]) if tr else 0
        if tr:
            self._rows = TraceRows([tr[c] for c in ("eta_hat", "nu_hat", "alpha2", "omega",
                                                    "held", "lambda_hat", "rate")],
                                   lagged=tr["w_norm"])

    def handle(self, msg: Message) -> None:
        if isinstance(msg, PositionMeasurement):
            self.eta = (msg.x_m, msg.y_m, math.radians(msg.psi_deg))
            self.have_measurement = True
            self._meas_heard = True
        elif isinstance(msg, ThrusterFeedback):
            i = msg.thruster - 1
            if 0 <= i < 6:
                self.thrust_fb[i] = msg.thrust_n
                self._tau = None
                b = math.radians(msg.bearing_deg)
                if b != self.bearing_fb[i]:
                    self.bearing_fb[i] = b
                    self._cols[i] = column(self.thrusters[i], b)
                self._fb_heard[i] = True
                self._fb_healthy[i] = not msg.status & (ThrusterStatus.FAILSAFE
                                                         | ThrusterStatus.FAULT)
                self._fb_news = True
        elif isinstance(msg, Heartbeat):
            i = msg.node - int(NodeId.ecu(1))
            if 0 <= i < 6:  # CANopen: only OPERATIONAL counts as alive
                self._ecu_operational[i] = msg.state == NmtState.OPERATIONAL
                self._fb_news = True

    def _watch_thrusters(self, k: int) -> None:
        """Degraded mode: drop a silent or unhealthy thruster, take it back when it returns.
        (``step`` skips it while nothing was heard and no thruster can have fallen silent.)"""
        self._fb_news = False
        changed = False
        deadline = 1 << 62
        for i in range(6):
            if self._fb_heard[i]:
                self._fb_heard[i] = False
                self._fb_last_k[i] = k
            silent = k - self._fb_last_k[i] > self._fb_timeout
            if not silent:
                deadline = min(deadline, self._fb_last_k[i] + self._fb_timeout)
            ok = not silent and self._fb_healthy[i] and self._ecu_operational[i]
            if ok != self.enabled[i]:
                self.enabled[i] = ok
                changed = True
                if ok:
                    self.event(k, f"thruster {i + 1} back: re-allocated over "
                                  f"{sum(self.enabled)} thrusters")
                else:
                    why = ("no feedback" if silent else "failsafe/fault status"
                           if not self._fb_healthy[i] else "NMT state not OPERATIONAL")
                    self.event(k, f"thruster {i + 1} lost ({why}): re-allocated over "
                                  f"{sum(self.enabled)} thrusters")
                    self.thrust_fb[i] = 0.0  # its last report no longer acts on the ship
                    self._tau = None
        self._fb_deadline = deadline
        if changed:
            self.alloc.set_enabled(tuple(self.enabled))
            for pol in self.policies:
                pol.force()
            self._wake = -math.inf

    def _watch_measurement(self, k: int) -> bool:
        """True if the measurement is fresh; a stale one is replaced by the observer's own."""
        if self._meas_heard:
            self._meas_heard = False
            self._meas_last_k = k
        stale = k - self._meas_last_k > self._meas_timeout
        if stale != self.stale:
            self.stale = stale
            self.event(k, "position measurement stale: dead reckoning" if stale
                       else "position measurement fresh again")
        self.stale_steps += stale
        return not stale

    def tau_applied(self) -> tuple[float, float, float]:
        """tau = T(beta) thrust from the thrusters' feedback: what the observer of (12) uses."""
        if self._tau is None:  # computed again only when a report changed it
            x = y = n = 0.0
            for (cx, cy, cn), f in zip(self._cols, self.thrust_fb):
                x += cx * f
                y += cy * f
                n += cn * f
            self._tau = (x, y, n)
        return self._tau

    @staticmethod
    def channel_signals(omega: Sequence[float]) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The 7 channel values (v_p of thrusters 1-5 and 6, bearing of 6), and the same of the
        unsaturated control law (for d(omega)/dt)."""
        u6, beta6 = azimuth_polar(omega[5], omega[6])  # eq. (9)
        o0, o1, o2, o3, o4 = omega[:5]
        sig = (min(max(o0, -1.0), 1.0), min(max(o1, -1.0), 1.0), min(max(o2, -1.0), 1.0),
               min(max(o3, -1.0), 1.0), min(max(o4, -1.0), 1.0), min(u6, 1.0), beta6)
        return sig, (o0, o1, o2, o3, o4, u6, beta6)

    def step(self, k: int) -> list[Message]:
        """Step k up to its commands (eq. (23)); the updates for step k + 1 are left to
        :meth:`catch_up`."""
        self.catch_up()
        out: list[Message] = []
        if k % self.hb_every == 0:
            out.append(self._heartbeat)
        if not self.have_measurement:
            return out
        if self._fb_news or k > self._fb_deadline:
            self._watch_thrusters(k)
        dt = self.dt
        obs = self.observer
        dpf = self.dp_filter
        eta = self._position(k)
        c, s = math.cos(eta[2]), math.sin(eta[2])  # R(psi)
        nu_hat = obs.nu_hat if dpf is None or not dpf.p.feed_velocity else dpf.nu_hat
        terms, self._nn_ahead = self._nn_ahead, None
        if terms is None or terms[0] is not nu_hat:  # not computed ahead for this v-hat
            terms = self._nn_terms(nu_hat)
        _, s_v, w_norm, f_nn = terms
        if self._eta_d_at is not None:  # the set point of the moves at t_k ([[events]])
            x_d, y_d, psi_d = self._eta_d_at(k * dt)
            self.law.eta_d = (x_d, y_d, math.radians(psi_d))
        alpha2, v_e, omega = self.law.step(eta, (c, s), nu_hat, f_nn, dt)
        if not math.isfinite(sum(omega)):  # NaN or inf: stop, naming what and when
            raise NonFiniteState(f"controller: the control law's omega (p1..p6, beta6 "
                                 f"components) is not finite at t = {k * dt:g} s (step {k}): "
                                 f"{[float(w) for w in omega]}")
        sig, law = self.channel_signals(omega)
        rate = self._update_rate(law, sig[5], dt)

        # what only step k + 1 needs waits for catch_up() (after the sends, in real time); set
        # before the trigger records its transmissions, so that a stop inside it still leaves
        # this step's trace row to finish()
        self._deferred = (k, s_v, v_e, eta, c, s, self.tau_applied(), f_nn, alpha2, sig, rate,
                          w_norm)
        t = k * dt
        if t >= self._wake:
            self._trigger(k, t, sig, out)
        return out

    def catch_up(self) -> None:
        """The rest of the last step: the NN and observer updates to step k + 1 (eq. (22),
        (12)), the DP filter's prediction and the trace row; each from that step's values."""
        d = self._deferred
        if d is None:
            return
        self._deferred = None
        k, s_v, v_e, eta, c, s, tau, f_nn, alpha2, sig, rate, w_norm = d
        dt = self.dt
        self.observer.nn.update(s_v, v_e, dt)  # eq. (22)
        self.observer.step(eta, c, s, tau, f_nn, dt)  # eq. (12)
        dpf = self.dp_filter
        if dpf is not None:
            dpf.predict(tau, dt)  # (PO1)-(PO4) to the next step
        if k < self._trace_n:
            self._trace_row(k, alpha2, sig, rate, w_norm)
        self._nn_k = k
        if dpf is None or not dpf.p.feed_velocity:  # else v-hat waits for the measurement
            self._nn_ahead = self._nn_terms(self.observer.nu_hat)  # the next step's network

    def _nn_terms(self, nu_hat: tuple[float, float, float]) -> tuple[Any, ...]:
        """(v-hat, S_v(v-hat), |W-hat|, the NN force) for a step at ``nu_hat``."""
        nn = self.observer.nn
        s_v = nn.basis(nu_hat)  # S_v(v-hat), eq. (11)
        wts, w_norm = nn.products()  # W-hat^T S (eq. (10)); |W-hat| after the last update
        return nu_hat, s_v, w_norm, self.observer.nn_force_of(wts)  # eq. (13)

    def _position(self, k: int) -> tuple[float, float, float]:
        """eta for step k: the measurement (the observer's estimate while it is stale), or,
        with the DP filter, the filter's low-frequency eta (it predicts through a stale one)."""
        dpf = self.dp_filter
        if dpf is None:
            return self.eta if self._watch_measurement(k) else self.observer.eta_hat
        if self._meas_heard:
            dpf.correct(self.eta)
        self._watch_measurement(k)
        return dpf.eta_hat

    def _update_rate(self, law: tuple[float, ...], u6: float, dt: float) -> list[float]:
        """d(omega)/dt at t_k: first-order filtered backward difference of the control law
        itself (before saturation, so a saturated channel still sees omega move)."""
        a = self._rate_a
        b = 1.0 - a
        r0, r1, r2, r3, r4, r5, r6 = self._rate
        prev = self._prev_law
        if prev is None:
            rate = [a * r0, a * r1, a * r2, a * r3, a * r4, a * r5, a * r6]
        else:
            q0, q1, q2, q3, q4, q5, q6 = prev
            l0, l1, l2, l3, l4, l5, l6 = law
            rate = [a * r0 + b * abs((l0 - q0) / dt), a * r1 + b * abs((l1 - q1) / dt),
                    a * r2 + b * abs((l2 - q2) / dt), a * r3 + b * abs((l3 - q3) / dt),
                    a * r4 + b * abs((l4 - q4) / dt), a * r5 + b * abs((l5 - q5) / dt),
                    a * r6 + b * abs(wrap_pi(l6 - q6) / dt * u6)]  # tangential
        self._rate = rate
        self._prev_law = law
        return rate

    def _trace_row(self, k: int, alpha2: Sequence[float], sig: tuple[float, ...],
                   rate: list[float], w_norm: Sequence[float]) -> None:
        """Row k of the trace, collected in blocks."""
        rows, obs = self._rows, self.observer
        follows = self._nn_k == k - 1
        if not follows or len(rows.rows) >= rows.block:
            rows.flush()
        # |W-hat| after this step's update is known with the next step's products: each
        # row carries the previous step's (if it had one); the last row gets its own below
        rows.add(k, (*obs.eta_hat, *obs.nu_hat, *alpha2, *sig, *self._held_row,
                     *self.law.lam, *rate, *w_norm), follows)
        if k == self._trace_n - 1:
            rows.flush()
            self.trace["w_norm"][k] = obs.nn.norms()

    def _trigger(self, k: int, t: float, sig: tuple[float, ...], out: list[Message]) -> None:
        """Ask each channel's policy at t_k and send the channels that are due (eq. (23))."""
        held, held_mag, u6 = self.held, self.held_mag, sig[5]
        for i, pol in enumerate(self.policies):
            if i == 6:  # bearing: error and magnitude as tangential force of the azimuth
                err = u6 * abs(wrap_pi(sig[6] - held[6]))
                mag = u6
            else:
                err = abs(sig[i] - held[i])
                mag = held_mag[i]
            if pol.due(t, err, mag):
                value_mag = u6 if i == 6 else abs(sig[i])
                pol.on_transmit(t, value_mag, self._rate[i])
                held[i] = sig[i]
                held_mag[i] = value_mag
                # eq. (31): p = sgn(w) sqrt|w| on pitch channels; degrees on the bearing
                value = math.degrees(sig[6]) if i == 6 else signed_sqrt(sig[i])
                out.append(Command(CHANNELS[i], value))
                self.tx.append((k, CHANNELS[i], value))
        self._held_row = tuple(held)
        self._wake = min(pol.wake_s() for pol in self.policies)

    def finish(self, n_steps: int) -> None:
        """Write the trace rows still collected (a run that stops before its last step)."""
        self.catch_up()
        self._rows.flush()
