"""The plant node: integrates the ship (eq. (1)) under the thrust the ECUs report plus wind and
waves, and publishes the measured position and heading.  In lockstep runs it is the time master."""

from __future__ import annotations

import math

from dphil.errors import NonFiniteState
from dphil.model.environment import Environment
from dphil.model.sensors import SensorModel, steps_between_fixes
from dphil.model.ship import Ship
from dphil.model.thrusters import column
from dphil.nodes.trace import TraceRows
from dphil.protocol.messages import (
    Heartbeat,
    Message,
    NmtState,
    NodeId,
    PositionMeasurement,
    ThrusterFeedback,
)
from dphil.protocol.node import Node
from dphil.scenario import Scenario


class PlantNode(Node):
    """Ship + environment; thrust from ThrusterFeedback, held between reports."""

    name = "plant"

    def __init__(self, sc: Scenario, env: Environment) -> None:
        super().__init__()
        self.sc = sc
        self.dt = sc.run.dt_s
        eta0 = (sc.run.eta0[0], sc.run.eta0[1], math.radians(sc.run.eta0[2]))
        nu0 = (sc.run.nu0[0], sc.run.nu0[1], math.radians(sc.run.nu0[2]))
        self.ship = Ship(sc.ship, eta0, nu0)
        sched = sc.schedule()
        self.env = env.with_events(sched, sc.ship)  # squalls, sea states, current ([[events]])
        # thruster_loss events: (k0, k1, i): thruster i produces no thrust on steps [k0, k1)
        self._outages = [(round(t0 / self.dt), round(t1 / self.dt), n - 1) for n in range(1, 7)
                         for t0, t1 in sched.outages(n)]
        self._off = [False] * 6
        self._next_edge = min((k0 for k0, _, _ in self._outages), default=1 << 62)
        self.thrusters = sc.thrusters
        self.thrust = [0.0] * 6
        self.bearing = [0.0] * 6
        self._cols = [column(t, 0.0) for t in sc.thrusters]
        self.tau = (0.0, 0.0, 0.0)
        self._tau: tuple[float, float, float] | None = None  # thrust_force() until news
        self._meas_every = max(1, round(sc.protocol.measurement_period_s / self.dt))
        self.sensors = SensorModel(sc.sensors, sc.run.seed) if sc.sensors.enabled else None
        if sc.sensors.enabled:  # DGNSS fix and gyro heading at the sensor's rate
            self._meas_every = steps_between_fixes(sc.sensors, self.dt)
        self._thrust_timeout = max(1, round(sc.watchdog.thrust_timeout_s / self.dt))
        self._fb_heard = [False] * 6
        self._fb_last_k = [0] * 6
        self._fb_news = True  # feedback arrived since the last check
        self._fb_deadline = -1  # until this step no thruster can fall silent
        self._last_k = -1  # the last step done (a run stopped early ends before n_steps - 1)
        self.silent = [False] * 6
        self.position_range_m = 1310.0  # what Pos_measurement carries (dbc/dphil.dbc: +-1310.72)
        self._out_of_range = False
        self._hb_every = max(1, round(sc.protocol.heartbeat_period_s / self.dt))
        self._heartbeat = Heartbeat(int(NodeId.PLANT), int(NmtState.OPERATIONAL))
        self._trace_n = 0
        self._states: TraceRows | None = None
        self._forces: TraceRows | None = None

    def start(self, n_steps: int) -> None:
        """Allocate the trace for a run of ``n_steps``."""
        self.allocate_trace(n_steps, {"eta": 3, "nu": 3, "tau": 3, "d_w": 3, "thrust_n": 6})
        tr = self.trace
        self._trace_n = len(tr["eta"]) if tr else 0
        # rows of step k: eta(k), nu(k); and of step k - 1: the forces integrated over it
        self._states = TraceRows([tr["eta"], tr["nu"]]) if tr else None
        self._forces = TraceRows([tr["tau"], tr["d_w"], tr["thrust_n"]]) if tr else None

    def _flush_trace(self) -> None:
        for rows in (self._states, self._forces):
            if rows is not None:
                rows.flush()

    def handle(self, msg: Message) -> None:
        if isinstance(msg, ThrusterFeedback):
            i = msg.thruster - 1
            if 0 <= i < 6 and not self._off[i]:
                self.thrust[i] = msg.thrust_n
                self._fb_heard[i] = True
                self._fb_news = True
                self._tau = None
                if self.thrusters[i].kind == "azimuth":
                    b = math.radians(msg.bearing_deg)
                    if b != self.bearing[i]:
                        self.bearing[i] = b
                        self._cols[i] = column(self.thrusters[i], b)

    def thrust_force(self) -> tuple[float, float, float]:
        """tau = T(beta) kappa u_p of eq. (4), from the reported thrusts."""
        if self._tau is None:  # computed again only when a report (or a timeout) changed it
            x = y = n = 0.0
            for (cx, cy, cn), f in zip(self._cols, self.thrust):
                x += cx * f
                y += cy * f
                n += cn * f
            self._tau = (x, y, n)
        return self._tau

    def _watch_thrusters(self, k: int) -> None:
        """A thruster whose ECU is silent for ``thrust_timeout_s`` produces no thrust (a dead
        ECU stops its thruster); its thrust returns with its next report.  (``step`` skips it
        while nothing was heard and no thruster can have fallen silent.)"""
        self._fb_news = False
        deadline = 1 << 62
        for i in range(6):
            if self._fb_heard[i]:
                self._fb_heard[i] = False
                self._fb_last_k[i] = k
                if self.silent[i]:
                    self.silent[i] = False
                    self.event(k, f"thruster {i + 1} reporting again")
            elif not self.silent[i] and k - self._fb_last_k[i] > self._thrust_timeout:
                self.silent[i] = True
                self.thrust[i] = 0.0
                self._tau = None
                self.event(k, f"thruster {i + 1} silent: no thrust")
            if not self.silent[i]:
                deadline = min(deadline, self._fb_last_k[i] + self._thrust_timeout)
        self._fb_deadline = deadline

    def _outage_edges(self, k: int) -> None:
        """thruster_loss events: a lost thruster produces no thrust over [t0_s, t1_s) (its
        reports, if any, are ignored); from t1_s its thrust returns with its next report."""
        off = [False] * 6
        nxt = 1 << 62
        for k0, k1, i in self._outages:
            off[i] = off[i] or k0 <= k < k1
            nxt = min([nxt, *(e for e in (k0, k1) if e > k)])
        for i in range(6):
            if off[i] != self._off[i]:
                self._off[i] = off[i]
                self.thrust[i] = 0.0
                self._tau = None
                self.event(k, f"thruster {i + 1} " + ("lost (event): no thrust" if off[i]
                                                      else "regained (event)"))
        self._next_edge = nxt

    def step(self, k: int) -> list[Message]:
        """Integrate [k-1, k] under what was reported during step k-1, then measure eta(k)."""
        n = self._trace_n
        self._last_k = k
        if self._fb_news or k > self._fb_deadline:
            self._watch_thrusters(k)
        ship = self.ship
        if k > 0:
            j = k - 1
            s = ship.state
            d = self.env.force(j, s[2], s[3], s[4], s[5])
            tau = self.thrust_force()
            try:
                ship.step((tau[0] + d[0], tau[1] + d[1], tau[2] + d[2]), self.dt)
            except (ValueError, OverflowError):  # cos(inf): it ran away inside the step
                ship.state = [math.nan] * 6
            if not math.isfinite(sum(ship.state)):  # NaN or inf: stop, naming what and when
                raise NonFiniteState(f"plant: the ship's state [x, y, psi, u, v, r] is not "
                                     f"finite at t = {k * self.dt:g} s (step {k}): "
                                     f"{[float(v) for v in ship.state]}")
            if j < n:
                assert self._forces is not None  # allocated with the trace
                self._forces.put(j, (*tau, *d, *self.thrust))
        if k >= self._next_edge:  # a thruster lost or regained from t_k on
            self._outage_edges(k)
        x, y, psi, u, v, r = ship.state
        if k < n:
            assert self._states is not None
            self._states.put(k, (x, y, psi, u, v, r))
        out: list[Message] = []
        if k % self._meas_every == 0:
            if self.sensors is not None:  # the fix, with the sensors' errors
                x, y, psi = self.sensors.measure(k * self.dt, x, y, psi)
            lim = self.position_range_m
            if abs(x) > lim or abs(y) > lim:  # the position reference saturates, as a real one
                if not self._out_of_range:
                    self.event(k, f"position ({x:.1f}, {y:.1f}) m beyond the +-{lim:g} m "
                                  "measurement range: saturated")
                self._out_of_range = True
                x, y = max(-lim, min(lim, x)), max(-lim, min(lim, y))
            out.append(PositionMeasurement(x, y, math.degrees(psi) % 360.0))
        if k % self._hb_every == 0:
            out.append(self._heartbeat)
        return out

    def finish(self, n_steps: int) -> None:
        """Record tau for the last step done (integrated by no further step): step
        n_steps - 1, or the step a stopped run ended with."""
        self._flush_trace()
        tr = self.trace
        last = min(n_steps - 1, self._last_k)
        if tr and last >= 0:
            ship = self.ship
            u, v, r = ship.nu
            tr["tau"][last] = self.thrust_force()
            tr["d_w"][last] = self.env.force(last, ship.state[2], u, v, r)
            tr["thrust_n"][last] = self.thrust

