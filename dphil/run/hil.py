"""``dphil hil``: the closed loop cut at the bus.  Controller, thruster ECUs and plant are bus
nodes (the same node objects as ``dphil simulate``), every frame is logged in candump format and
measured by the bus-load engine on the bus itself.

Transports: dphil's in-process bus ``inproc`` (dphil.canbus.inproc; the default: every node in
this process, one read-only frame fanned out per send, filters on delivery), python-can's
``virtual`` bus (also in this process, kept as the reference), or SocketCAN (vcan0, can0) in
this process or with each node its own OS process (``processes=True``, see
dphil.run.processes).  Time: lockstep (deterministic, as fast as possible) or real time (wall
clock; lateness of every send is reported).  In real time with every node in this process one
pacing loop steps them all (dphil.run.realtime.run_paced).
"""

from __future__ import annotations

__all__ = ["HilOptions", "HilResult", "Mode", "check_options", "fault_summary", "frames_from_log",
           "reconcile", "run_hil"]

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import can

from dphil.canbus import inproc  # registers interface "inproc" with python-can
from dphil.canbus.buslog import SIM_CHANNEL
from dphil.canbus.codec import Codec
from dphil.canbus.faults import FaultyBus, wrap_bus
from dphil.canbus.logformats import log_name
from dphil.canbus.port import BusInfo, BusPort, id_filters, open_bus
from dphil.canbus.rxqueue import RxQueue
from dphil.errors import SafetyError, UsageError
from dphil.nodes.controller import ControllerNode
from dphil.nodes.plant import PlantNode
from dphil.run.hilresult import (
    PRIVATE,
    HilOptions,
    HilResult,
    Mode,
    fault_summary,
    reconcile,
    warn_node_drops,
)
from dphil.run.lockstep import run_inprocess
from dphil.run.monitor import Monitor, _MonitorPort, frames_from_log
from dphil.run.realtime import lateness_stats, pacing, run_paced
from dphil.run.roles import ROLES, accepted_ids, make_node
from dphil.run.sim import Loop, RunResult, collect_events, collect_traces
from dphil.scenario import Scenario
from firmware_sim.ecu import ThrusterEcu


def _open(opts: HilOptions, channel: str, filters: list[dict[str, Any]] | None
          ) -> tuple[can.BusABC, BusInfo]:
    kwargs: dict[str, Any] = {}
    if opts.interface in ("socketcan", inproc.INTERFACE):
        kwargs["receive_own_messages"] = False  # inproc: filters applied on delivery
    else:
        # python-can filters a virtual bus in recv(), and recv(timeout=0) then returns None at
        # the first frame that does not match, leaving the rest queued: filter in the port
        filters = None
    return open_bus(opts.interface, channel, None, can_filters=filters, **kwargs)


def run_hil(sc: Scenario, opts: HilOptions, out: Path | None = None,
            progress: Any = None, seed: int | None = None) -> HilResult:
    """Run scenario ``sc`` over a bus; writes ``out/bus.log`` (or the ``opts.log_format``
    file) when ``out`` is given.  Ctrl-C
    (KeyboardInterrupt) during the run ends it early: the result covers the steps done (and
    KeyboardInterrupt is raised again if no step was done)."""
    check_options(sc, opts)
    if opts.processes:
        from dphil.run.processes import run_processes

        return run_processes(sc, opts, out, progress, seed)
    channel = opts.resolved_channel()
    n, dt = sc.run.n_steps, sc.run.dt_s
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    mon_bus, info = _open(opts, channel, None)
    rx = RxQueue.attach(mon_bus, name="bus monitor", sees_all=True)
    log_path = out / log_name(opts.log_format) if out else None
    # a private channel's random name is not in the log: the same run, the same bus.log
    logged = channel if opts.channel or opts.interface not in PRIVATE else SIM_CHANNEL
    monitor = Monitor(log_path, logged, opts.bitrate, opts.stuffing,
                      dt if opts.mode == "lockstep" else None)
    ports: list[BusPort] = []
    t_start = [0.0]
    try:
        clock = None if opts.mode == "lockstep" else (lambda: time.monotonic() - t_start[0])
        _node_ports(sc, opts, channel, seed, clock, ports)
        t0 = time.perf_counter()
        scheduling, interrupted = _drive(ports, opts, n, dt, _MonitorPort(mon_bus, monitor),
                                         progress, t_start)
        wall = time.perf_counter() - t0
    finally:
        for p in ports:
            p.count_rx_drops()
            p.bus.shutdown()
        if rx is not None:
            monitor.note_dropped(rx.dropped(), rx.rcvbuf_bytes)
        mon_bus.shutdown()
        monitor.stop()
    monitor.check_written()
    res = _run_result(sc, opts, ports, n, wall, seed)
    if interrupted:
        res = _steps_done(res)
        if res.n_steps == 0:  # stopped before the first step was done: nothing to report
            raise KeyboardInterrupt
    nodes = {p.node.name: _node_report(p, opts.mode) for p in ports}
    warn_node_drops(nodes)
    faults = {p.node.name: p.bus.report() for p in ports if isinstance(p.bus, FaultyBus)}
    return HilResult(res, monitor.meter.report().data, info, nodes, monitor.meter, faults,
                     scheduling, interrupted)


def check_spin(spin_s: float, dt_s: float, name: str) -> None:
    """A spin from 0 to half a step (a SCHED_FIFO loop that never sleeps is throttled by the
    kernel for 50 ms of every second); UsageError naming ``name`` otherwise."""
    import math

    if not (isinstance(spin_s, (int, float)) and math.isfinite(spin_s)
            and 0.0 <= spin_s <= dt_s / 2):
        shown = f"{spin_s * 1e3:g} ms" if isinstance(spin_s, (int, float)) else repr(spin_s)
        raise UsageError(f"{name} {shown}: must be from 0 to half a step ({dt_s * 1e3 / 2:g} ms "
                         f"of run.dt_s {dt_s:g} s); a loop that never sleeps is throttled by "
                         "the kernel")


def check_options(sc: Scenario, opts: HilOptions) -> None:
    """What run_hil refuses before anything is opened or written (SafetyError, UsageError):
    every node of dphil hil is simulated, so never on a bus that reaches hardware."""
    from dphil.nodes.safety import reaches_hardware

    if opts.spin_s is not None:
        check_spin(opts.spin_s, sc.run.dt_s, "HilOptions.spin_s")
    if reaches_hardware(opts.interface, opts.resolved_channel()):
        raise SafetyError(
            f"dphil hil simulates every node and would transmit commands, feedback and position "
            f"on {opts.interface} {opts.channel}, a bus that can reach real thrusters; use it on "
            f"virtual or vcan*, and attach single roles to real buses with `dphil controller "
            f"--arm`, `dphil ecu`, `dphil plant`")
    if opts.processes and opts.interface == inproc.INTERFACE:
        raise UsageError("one process per node needs --interface socketcan (the inproc "
                         "bus works within one process only)")


def _node_ports(sc: Scenario, opts: HilOptions, channel: str, seed: int | None,
                clock: Any, ports: list[BusPort]) -> None:
    """Every role's node on its own bus (with the scenario's faults), started, into ``ports``
    as each is opened (so that the caller shuts down what was opened, whatever stops this)."""
    run_seed = sc.run.seed if seed is None else seed
    for role in ROLES:
        codec = Codec.from_dbc()
        node = make_node(role, sc, opts.trigger, opts.period_s, seed)
        accept = accepted_ids(role, codec)
        bus, _ = _open(opts, channel, id_filters(accept))
        rx = RxQueue.attach(bus, name=role)  # SocketCAN: a large queue, its drops counted
        if sc.faults.active:  # the monitor's socket stays clean: it sees the wire
            bus = wrap_bus(bus, role, sc.faults.specs, sc.faults.seed_for(run_seed),
                           clock, codec=codec, track_sent=opts.mode == "lockstep",
                           error_frames=_error_frames(opts.interface))
        ports.append(BusPort(node, bus, codec, accept, rx=rx))
    for p in ports:
        p.node.start(sc.run.n_steps)


def _drive(ports: list[BusPort], opts: HilOptions, n: int, dt: float, monitor: BusPort,
           progress: Any, t_start: list[float]) -> tuple[dict[str, Any] | None, bool]:
    """Lockstep or real time; returns how real time was scheduled and whether Ctrl-C (or
    SIGTERM, as the CLI maps it) ended the run early."""
    if opts.mode == "lockstep":
        try:
            run_inprocess(ports, n, dt, monitor, progress, opts.timeout_s)
        except KeyboardInterrupt:  # keep what was run, say so
            return None, True
        return None, False
    stopped = False
    try:
        spin = opts.spin_for(dt)
        with pacing(len(ports), opts.sched_fifo, spin) as how:
            t_start[0] = time.monotonic() + 0.2
            try:
                run_paced(ports, n, dt, t_start[0], monitor, progress, spin_s=spin,
                          settle_s=0.05 if opts.interface == "socketcan" else 0.0)
            except KeyboardInterrupt:  # keep what was run and how it was scheduled, say so
                stopped = True
    except KeyboardInterrupt:  # while the pacing was being set up or put back
        return None, True
    return how.to_dict(), stopped


def _run_result(sc: Scenario, opts: HilOptions, ports: list[BusPort], n: int, wall: float,
                seed: int | None) -> RunResult:
    plant, controller = ports[0].node, ports[1].node
    assert isinstance(plant, PlantNode) and isinstance(controller, ControllerNode)
    loop = Loop(plant, controller, [p.node for p in ports[2:] if isinstance(p.node, ThrusterEcu)])
    for p in ports:  # every node, also after Ctrl-C: the rows a node still holds are written
        p.node.finish(n)
    return RunResult(sc, opts.trigger, sc.run.seed if seed is None else seed, n, wall,
                     collect_traces(loop), loop.controller.tx,
                     {p.node.name: p.stats.sent for p in ports}, opts.period_s,
                     collect_events([p.node for p in ports]))


def _steps_done(res: RunResult) -> RunResult:
    """An interrupted run cut to the steps the plant completed (its trace rows that are set)."""
    import numpy as np

    def rows_set(key: str) -> int:  # leading rows written (a node writes some a step late)
        arr = res.traces.get(key)
        if arr is None:
            return 0
        ok = np.isfinite(np.asarray(arr)).reshape(len(arr), -1).all(axis=1)
        return int(len(ok) if ok.all() else np.argmin(ok))

    done = min(rows_set(k) for k in ("plant.eta", "plant.tau", "controller.lambda_hat",
                                     "controller.w_norm"))
    return replace(res, n_steps=done, traces={k: v[:done] for k, v in res.traces.items()},
                   tx=[t for t in res.tx if t[0] < done],
                   events=[e for e in res.events if e[0] < done])


def _error_frames(interface: str) -> str:
    """Where a fault wrapper puts its error frames: on the wire where the bus carries them
    (inproc does, like virtual and vcan; FaultyBus detects the latter two itself)."""
    return "tx" if interface == inproc.INTERFACE else "auto"


def _node_report(port: BusPort, mode: str) -> dict[str, Any]:
    rep = port.report()
    if mode == "realtime":
        rep["lateness"] = lateness_stats(port.stats.lateness_s)
    return rep

