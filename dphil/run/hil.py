"""``dphil hil``: the closed loop cut at the bus.  Controller, thruster ECUs and plant are bus
nodes (the same node objects as ``dphil simulate``), every frame is logged in candump format and
measured by the bus-load engine on the bus itself.

Transports: python-can ``virtual`` with every node in this process (the default; works on every
machine), or SocketCAN (vcan0, can0) in this process or with each node its own OS process
(``processes=True``, see dphil.run.processes).  Time: lockstep (deterministic, as fast as
possible) or real time (wall clock; lateness of every send is reported).
"""

from __future__ import annotations

import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Literal

import can

from dphil.busload.meter import BusLoadMeter, Names
from dphil.canbus.codec import Codec
from dphil.canbus.faults import FaultyBus, wrap_bus
from dphil.canbus.port import BusInfo, BusPort, PortStats, id_filters, open_bus
from dphil.control.triggers import PolicyName
from dphil.protocol.messages import Heartbeat, NodeId, PositionMeasurement, SimSync
from dphil.resources import dbc_path
from dphil.run.lockstep import run_inprocess
from dphil.run.realtime import lateness_stats, run_realtime
from dphil.run.roles import ROLES, accepted_ids, make_node
from dphil.run.sim import Loop, RunResult, collect_events, collect_traces
from dphil.scenario import Scenario

Mode = Literal["lockstep", "realtime"]


@dataclass
class HilOptions:
    """How a HIL run is wired."""

    interface: str = "virtual"
    channel: str | None = None  # None: a private virtual channel / vcan0 for socketcan
    bitrate: int = 250_000  # nominal bitrate for the bus-load figures (vcan has none)
    mode: Mode = "lockstep"
    processes: bool = False
    trigger: PolicyName = "self"
    period_s: float | None = None
    stuffing: str = "exact"
    timeout_s: float = 30.0  # lockstep: longest wait for a frame before a node gives up
    python: str | None = None  # interpreter for node processes (default: this one)
    launch: Literal["fork", "exec"] = "fork"  # fork this process (imports done) or exec python
    start_margin_s: float = 3.0  # realtime with processes: step 0 this long after the start
    extra_env: dict[str, str] = field(default_factory=dict)

    def resolved_channel(self) -> str:
        """The channel to use: given, or a fresh private virtual channel, or vcan0."""
        if self.channel:
            return self.channel
        return f"dphil-{uuid.uuid4().hex[:8]}" if self.interface == "virtual" else "vcan0"


@dataclass
class HilResult:
    """A finished HIL run: the simulation-style result plus what the bus saw."""

    run: RunResult
    busload: dict[str, Any]
    bus: BusInfo
    nodes: dict[str, Any]  # per role: port and codec statistics, lateness
    meter: BusLoadMeter
    injected: dict[str, Any] = field(default_factory=dict)  # per role: what the faults did

    def summary(self) -> dict[str, Any]:
        """The simulate schema plus the bus-load totals and per-node statistics."""
        s = self.run.summary()
        b = self.busload
        s["bus"] = {"interface": self.bus.interface, "channel": self.bus.channel,
                    "source": self.bus.source}
        s["busload"] = {
            "bitrate": b["bitrate"],
            "stuffing": b["stuffing"],
            "duration_s": b["duration_s"],
            "total": _totals(b["total"]),
            "operational": _totals(b["operational"]),
            "sim_only": _totals(b["sim_only"]),
            "channels": [
                {k: r[k] for k in ("channel", "arbitration_id", "frames", "bits", "load_pct")}
                for r in b["ids"]
            ],
        }
        s["nodes"] = self.nodes
        s["faults"] = fault_summary(self)
        return s


def fault_summary(res: HilResult) -> dict[str, Any]:
    """summary.json "faults": what was injected, what every receiver detected (E2E statuses
    and counter-gap losses per message), and one timeline of injections and reactions."""
    detected: dict[str, dict[str, int]] = {}
    lost: dict[str, int] = {}
    for node in res.nodes.values():
        dec = node.get("decode", {})
        for name, per in dec.get("messages", {}).items():
            into = detected.setdefault(name, {})
            for status, n in per.items():
                into[status] = into.get(status, 0) + n
        for name, n in dec.get("lost", {}).items():
            lost[name] = lost.get(name, 0) + n
    totals: dict[str, int] = {}
    timeline: list[dict[str, Any]] = []
    for role, rep in res.injected.items():
        for key, n in rep.get("totals", {}).items():
            totals[key] = totals.get(key, 0) + n
        for t, kind, ch, arb in rep.get("events", []):
            timeline.append({"t_s": t, "node": role, "event": f"injected {kind} on {ch}",
                             "arbitration_id": arb})
    dt = res.run.scenario.run.dt_s
    timeline += [{"t_s": k * dt, "node": node, "event": text}
                 for k, node, text in res.run.events]
    timeline.sort(key=lambda e: (e["t_s"], e["node"]))
    return {
        "specs": list(res.run.scenario.faults.specs),
        "injected_totals": dict(sorted(totals.items())),
        "injected": res.injected,
        "detected": dict(sorted(detected.items())),
        "lost_by_counter": dict(sorted(lost.items())),
        "rejected": sum(n for per in detected.values() for st, n in per.items()
                        if st not in ("OK", "OK_SOME_LOST")),
        "timeline": timeline,
        "unbalanced": [r for r in reconcile(res) if not r["balanced"]],
    }


def reconcile(res: HilResult) -> list[dict[str, Any]]:
    """Frame counts per CAN ID and receiver: sent - dropped - cut + duplicated - cut at the
    receiver must equal what the receiver decoded (in any status).  Nothing vanishes unseen."""
    codec = Codec.from_dbc()
    rows = []
    senders = {role: {int(k, 16): v for k, v in rep["port"]["sent_by_id"].items()}
               for role, rep in res.nodes.items()}
    for role, sent_ids in senders.items():
        inj = res.injected.get(role, {}).get("channels", {})
        for arb, sent in sorted(sent_ids.items()):
            ch = codec.channel_of(arb) or f"0x{arb:03X}"
            name = codec.name_of(arb) or ch
            done = inj.get(ch, {})
            on_wire = (sent - done.get("dropped", 0) - done.get("cut_tx", 0)
                       + done.get("duplicated", 0))
            for rx in ROLES:
                if rx == role or arb not in accepted_ids(rx, codec):
                    continue
                cut_rx = res.injected.get(rx, {}).get("channels", {}).get(ch, {}).get(
                    "cut_rx", 0)
                decoded = sum(res.nodes[rx]["decode"]["messages"].get(name, {}).values())
                rows.append({"id": f"0x{arb:03X}", "channel": ch, "sender": role,
                             "receiver": rx, "sent": sent, "on_wire": on_wire,
                             "cut_rx": cut_rx, "decoded": decoded,
                             "balanced": on_wire - cut_rx == decoded})
    return rows


def _totals(t: dict[str, Any]) -> dict[str, Any]:
    peak = max((v["load_pct"] for v in t["peak"].values()), default=None)
    return {"frames": t["frames"], "bits": t["bits"], "load_pct": t["load_pct"],
            "peak_load_pct": peak, "peak": t["peak"]}


class Monitor(can.Listener):
    """Logs every frame on the bus (candump format) and feeds the bus-load meter.

    In lockstep runs (``dt_s`` given) frames are stamped with sim time, taken from the plant's
    SimSync frames, so that the log and the load figures are on the simulated time axis
    whatever the wall-clock speed: a frame sent in step k gets t_k.  The plant sends its
    step-k frames just before SimSync(k); they are held until that sync arrives.
    """

    def __init__(self, log_path: Path | None, channel: str, bitrate: int, stuffing: str,
                 dt_s: float | None = None) -> None:
        self.meter = BusLoadMeter(bitrate=bitrate, stuffing=stuffing,
                                  names=Names.from_dbc(dbc_path()))
        self.writer = can.CanutilsLogWriter(log_path, channel=channel) if log_path else None
        self.frames = 0
        self.dt = dt_s
        codec = Codec.from_dbc()
        self._sync_id = codec.ids_of(SimSync)[0]
        self._plant_ids = set(codec.ids_of(PositionMeasurement)) | set(
            codec.ids_of(Heartbeat, int(NodeId.PLANT)))
        self._step = 0
        self._held: list[can.Message] = []

    def on_message_received(self, msg: can.Message) -> None:
        if self.dt is None:
            self._emit(msg)
            return
        arb = msg.arbitration_id
        if arb == self._sync_id and len(msg.data) >= 4 and not msg.is_error_frame:
            self._step = int.from_bytes(bytes(msg.data[:4]), "little")
            held, self._held = self._held, []
            for m in (*held, msg):
                m.timestamp = self._step * self.dt
                self._emit(m)
        elif arb in self._plant_ids:
            self._held.append(msg)
        else:
            msg.timestamp = self._step * self.dt
            self._emit(msg)

    def _emit(self, msg: can.Message) -> None:
        self.frames += 1
        self.meter.on_message_received(msg)
        if self.writer is not None:
            self.writer.on_message_received(msg)

    def on_error(self, exc: Exception) -> None:  # never let the notifier thread die
        self.meter.on_error(exc)

    def stop(self) -> None:
        for m in self._held:  # plant frames after the last sync: the step after it
            if self.dt is not None:
                m.timestamp = (self._step + 1) * self.dt
            self._emit(m)
        self._held = []
        if self.writer is not None:
            self.writer.stop()


class _MonitorPort(BusPort):
    """The monitor's socket as a port without a node: every frame goes to the monitor."""

    def __init__(self, bus: can.BusABC, monitor: Monitor) -> None:
        self.bus = bus
        self.monitor = monitor
        self.node = SimpleNamespace(name="monitor")  # type: ignore[assignment]
        self.accept = None
        self.received = 0
        self.sent_ids = []
        self.stats = PortStats()

    def dispatch(self, frame: can.Message) -> None:
        self.received += 1
        self.monitor.on_message_received(frame)


def _open(opts: HilOptions, channel: str, filters: list[dict[str, Any]] | None
          ) -> tuple[can.BusABC, BusInfo]:
    kwargs: dict[str, Any] = {}
    if opts.interface == "socketcan":
        kwargs["receive_own_messages"] = False
    else:
        # python-can filters a virtual bus in recv(), and recv(timeout=0) then returns None at
        # the first frame that does not match, leaving the rest queued: filter in the port
        filters = None
    return open_bus(opts.interface, channel, None, can_filters=filters, **kwargs)


def run_hil(sc: Scenario, opts: HilOptions, out: Path | None = None,
            progress: Any = None, seed: int | None = None) -> HilResult:
    """Run scenario ``sc`` over a bus; writes ``out/bus.log`` when ``out`` is given."""
    from dphil.nodes.safety import reaches_hardware

    if reaches_hardware(opts.interface, opts.resolved_channel()):
        raise ValueError(
            f"dphil hil simulates every node and would transmit commands, feedback and position "
            f"on {opts.interface} {opts.channel}, a bus that can reach real thrusters; use it on "
            f"virtual or vcan*, and attach single roles to real buses with `dphil controller "
            f"--arm`, `dphil ecu`, `dphil plant`")
    if opts.processes:
        from dphil.run.processes import run_processes

        return run_processes(sc, opts, out, progress, seed)
    channel = opts.resolved_channel()
    n = sc.run.n_steps
    dt = sc.run.dt_s
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    mon_bus, info = _open(opts, channel, None)
    monitor = Monitor(out / "bus.log" if out else None, channel, opts.bitrate, opts.stuffing,
                      dt if opts.mode == "lockstep" else None)
    ports: list[BusPort] = []
    try:
        run_seed = sc.run.seed if seed is None else seed
        t_start = [0.0]
        clock = None if opts.mode == "lockstep" else (lambda: time.monotonic() - t_start[0])
        for role in ROLES:
            codec = Codec.from_dbc()
            node = make_node(role, sc, opts.trigger, opts.period_s, seed)
            accept = accepted_ids(role, codec)
            bus, _ = _open(opts, channel, id_filters(accept))
            if sc.faults.active:  # the monitor's socket stays clean: it sees the wire
                bus = wrap_bus(bus, role, sc.faults.specs, sc.faults.seed_for(run_seed),
                               clock, codec=codec, track_sent=opts.mode == "lockstep")
            ports.append(BusPort(node, bus, codec, accept))
        for p in ports:
            p.node.start(n)  # type: ignore[attr-defined]
        t0 = time.perf_counter()
        if opts.mode == "lockstep":
            run_inprocess(ports, n, dt, _MonitorPort(mon_bus, monitor), progress,
                          opts.timeout_s)
        else:
            t_start[0] = time.monotonic() + 0.2
            _run_realtime_threads(ports, mon_bus, monitor, n, dt, progress, t_start[0])
        wall = time.perf_counter() - t0
    finally:
        for p in ports:
            p.bus.shutdown()
        mon_bus.shutdown()
        monitor.stop()
    loop = Loop(ports[0].node, ports[1].node, [p.node for p in ports[2:]])  # type: ignore[arg-type]
    loop.plant.finish(n)
    res = RunResult(sc, opts.trigger, sc.run.seed if seed is None else seed, n, wall,
                    collect_traces(loop), loop.controller.tx,
                    {p.node.name: p.stats.sent for p in ports}, opts.period_s,
                    collect_events([p.node for p in ports]))
    nodes = {p.node.name: _node_report(p, opts.mode) for p in ports}
    faults = {p.node.name: p.bus.report() for p in ports if isinstance(p.bus, FaultyBus)}
    return HilResult(res, monitor.meter.report().data, info, nodes, monitor.meter, faults)


def _node_report(port: BusPort, mode: str) -> dict[str, Any]:
    rep = port.report()
    if mode == "realtime":
        rep["lateness"] = lateness_stats(port.stats.lateness_s)
    return rep


def _run_realtime_threads(ports: list[BusPort], mon_bus: can.BusABC, monitor: Monitor,
                          n: int, dt: float, progress: Any, t0: float) -> None:
    """Every node in its own thread on the wall clock; the monitor on a notifier thread."""
    notifier = can.Notifier(mon_bus, [monitor], timeout=0.05)
    stop = threading.Event()
    errors: list[BaseException] = []

    def body(port: BusPort) -> None:
        try:
            run_realtime(port, n, dt, t0, stop)
        except BaseException as exc:  # report, and stop the others
            errors.append(exc)
            stop.set()

    threads = [threading.Thread(target=body, args=(p,), name=p.node.name, daemon=True)
               for p in ports]
    for th in threads:
        th.start()
    try:
        every = max(1, n // 200)
        while any(th.is_alive() for th in threads):
            time.sleep(0.1)
            if progress is not None:
                k = min(n - 1, int((time.monotonic() - t0) / dt))
                if k % every < 10:
                    progress(max(0, k), n, sum(p.stats.sent for p in ports))
    except KeyboardInterrupt:
        stop.set()
        raise
    finally:
        if any(th.is_alive() for th in threads) and not errors:
            stop.set()  # interrupted: ask every node thread to stop before the buses go
        for th in threads:
            th.join(timeout=5.0)
        time.sleep(0.05)
        notifier.stop()
    if errors:
        raise RuntimeError(f"a node failed: {errors[0]!r}") from errors[0]


def frames_from_log(path: Path, ids: set[int] | None = None) -> list[tuple[float, int, bytes]]:
    """(timestamp, CAN ID, payload) of the frames in a candump log, optionally only ``ids``."""
    return [
        (msg.timestamp, msg.arbitration_id, bytes(msg.data))
        for msg in can.CanutilsLogReader(str(path))
        if ids is None or msg.arbitration_id in ids
    ]
