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

import numpy as np

from dphil.control.backstepping import Backstepping
from dphil.control.observer import NnObserver
from dphil.control.triggers import TransmissionPolicy
from dphil.model.ship import rotation, wrap_pi
from dphil.model.thrusters import Allocation, azimuth_polar, column, signed_sqrt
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
        eta0 = np.array([sc.run.eta0[0], sc.run.eta0[1], math.radians(sc.run.eta0[2])])
        eta_d = np.array([sc.run.eta_d[0], sc.run.eta_d[1], math.radians(sc.run.eta_d[2])])
        self.eta = eta0.copy()  # last measured eta
        self.have_measurement = False
        self.alloc = Allocation(sc.thrusters)
        self.observer = NnObserver(sc.observer, self.mass, eta0)
        self.law = Backstepping(sc.controller, self.mass, self.alloc, eta_d, eta0)
        self.policies = policies
        self.thrust_fb = np.zeros(6)  # reported thrust per thruster, N
        self.bearing_fb = np.zeros(6)  # reported bearing per thruster, rad
        self.held = np.zeros(7)  # value each thruster holds (v_p, v_p6 and bearing in rad)
        self.held_mag = np.zeros(7)
        self._prev_sig: np.ndarray | None = None
        self._rate = np.zeros(7)  # filtered |d(omega)/dt| per channel (channel metric)
        self._rate_a = math.exp(-self.dt / sc.trigger.omega_dot_filter_s)
        self.hb_every = max(1, round(sc.protocol.heartbeat_period_s / self.dt))
        self.tx: list[tuple[int, str, float]] = []  # (step, channel, value sent)
        wd = sc.watchdog
        self._fb_timeout = max(1, round(wd.feedback_timeout_s / self.dt))
        self._meas_timeout = max(1, round(wd.measurement_timeout_s / self.dt))
        self._fb_heard = [True] * 6
        self._fb_healthy = [True] * 6
        self._ecu_operational = [True] * 6  # as each ECU's NMT heartbeat last said
        self._fb_last_k = [0] * 6
        self.enabled = [True] * 6  # thrusters in the allocation
        self._meas_heard = False
        self._meas_last_k = 0
        self.stale = False
        self.stale_steps = 0

    def start(self, n_steps: int) -> None:
        """Allocate the trace for a run of ``n_steps``."""
        self.allocate_trace(n_steps, {"eta_hat": 3, "nu_hat": 3, "alpha2": 3, "omega": 7,
                                      "held": 7, "lambda_hat": 7, "w_norm": 3, "rate": 7})

    def handle(self, msg: Message) -> None:
        if isinstance(msg, PositionMeasurement):
            self.eta = np.array([msg.x_m, msg.y_m, math.radians(msg.psi_deg)])
            self.have_measurement = True
            self._meas_heard = True
        elif isinstance(msg, ThrusterFeedback):
            i = msg.thruster - 1
            if 0 <= i < 6:
                self.thrust_fb[i] = msg.thrust_n
                self.bearing_fb[i] = math.radians(msg.bearing_deg)
                self._fb_heard[i] = True
                self._fb_healthy[i] = not msg.status & (ThrusterStatus.FAILSAFE
                                                         | ThrusterStatus.FAULT)
        elif isinstance(msg, Heartbeat):
            i = msg.node - int(NodeId.ecu(1))
            if 0 <= i < 6:  # CANopen: only OPERATIONAL counts as alive
                self._ecu_operational[i] = msg.state == NmtState.OPERATIONAL

    def _watch_thrusters(self, k: int) -> None:
        """Degraded mode: drop a silent or unhealthy thruster, take it back when it returns."""
        changed = False
        for i in range(6):
            if self._fb_heard[i]:
                self._fb_heard[i] = False
                self._fb_last_k[i] = k
            silent = k - self._fb_last_k[i] > self._fb_timeout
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
        if changed:
            self.alloc.set_enabled(tuple(self.enabled))
            for pol in self.policies:
                pol.force()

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

    def tau_applied(self) -> np.ndarray:
        """tau = T(beta) thrust from the thrusters' feedback: what the observer of (12) uses."""
        tau = np.zeros(3)
        for t, f, b in zip(self.thrusters, self.thrust_fb, self.bearing_fb):
            cx, cy, cn = column(t, b)
            tau += (cx * f, cy * f, cn * f)
        return tau

    def channel_signals(self, omega: np.ndarray) -> tuple[np.ndarray, float]:
        """The 7 channel values: v_p of thrusters 1-5 and 6, bearing of 6; and |u6|."""
        sig = np.empty(7)
        sig[:5] = np.clip(omega[:5], -1.0, 1.0)
        u6, beta6 = azimuth_polar(float(omega[5]), float(omega[6]))  # eq. (9)
        u6 = min(u6, 1.0)
        sig[5] = u6
        sig[6] = beta6
        return sig, u6

    @staticmethod
    def _law_signals(omega: np.ndarray) -> np.ndarray:
        """The channel signals of the unsaturated control law (for d(omega)/dt)."""
        law = np.empty(7)
        law[:5] = omega[:5]
        law[5], law[6] = azimuth_polar(float(omega[5]), float(omega[6]))
        return law

    def step(self, k: int) -> list[Message]:
        out: list[Message] = []
        if k % self.hb_every == 0:
            out.append(Heartbeat(int(NodeId.CONTROLLER), int(NmtState.OPERATIONAL)))
        if not self.have_measurement:
            return out
        self._watch_thrusters(k)
        dt = self.dt
        obs = self.observer
        eta = self.eta if self._watch_measurement(k) else obs.eta_hat.copy()
        r = rotation(float(eta[2]))
        s_v = obs.nn.basis(obs.nu_hat)  # S_v(v-hat), eq. (11)
        f_nn = obs.nn_force(s_v)
        alpha2, v_e, omega = self.law.step(eta, r.T, obs.nu_hat, f_nn, dt)
        tau = self.tau_applied()
        obs.nn.update(s_v, v_e, dt)  # eq. (22)
        obs.step(eta, r, tau, f_nn, dt)  # eq. (12)

        sig, u6 = self.channel_signals(omega)
        # d(omega)/dt at t_k: first-order filtered backward difference of the control law
        # itself (before saturation, so a saturated channel still sees omega move)
        law = self._law_signals(omega)
        if self._prev_sig is None:
            raw = np.zeros(7)
        else:
            raw = (law - self._prev_sig) / dt
            raw[6] = wrap_pi(float(law[6] - self._prev_sig[6])) / dt * u6  # tangential
        self._prev_sig = law
        a = self._rate_a
        self._rate = a * self._rate + (1.0 - a) * np.abs(raw)

        t = k * dt
        for i, pol in enumerate(self.policies):
            if i == 6:  # bearing: error and magnitude as tangential force of the azimuth
                err = u6 * abs(wrap_pi(float(sig[6] - self.held[6])))
                mag = u6
            else:
                err = abs(float(sig[i]) - self.held[i])
                mag = self.held_mag[i]
            if pol.due(t, err, mag):
                value_mag = u6 if i == 6 else abs(float(sig[i]))
                pol.on_transmit(t, value_mag, float(self._rate[i]))
                self.held[i] = sig[i]
                self.held_mag[i] = value_mag
                # eq. (31): p = sgn(w) sqrt|w| on pitch channels; degrees on the bearing
                value = math.degrees(float(sig[6])) if i == 6 else signed_sqrt(float(sig[i]))
                out.append(Command(CHANNELS[i], value))
                self.tx.append((k, CHANNELS[i], value))

        tr = self.trace
        if tr and k < len(tr["omega"]):
            tr["eta_hat"][k] = obs.eta_hat
            tr["nu_hat"][k] = obs.nu_hat
            tr["alpha2"][k] = alpha2
            tr["omega"][k] = sig
            tr["held"][k] = self.held
            tr["lambda_hat"][k] = self.law.lam
            tr["w_norm"][k] = np.linalg.norm(obs.nn.w, axis=0)
            tr["rate"][k] = self._rate
        return out
