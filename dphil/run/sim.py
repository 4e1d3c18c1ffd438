"""The closed loop in one process: builds the nodes of a scenario, steps them in lockstep order
and collects their traces, transmissions and metrics.

Step order within step k (the same in every lockstep run, in-process or on a bus):
plant (integrates [k-1, k], measures eta(k)) -> controller (observer, law, triggers, commands)
-> ECUs 1..6 (apply commands, hysteresis, feedback).  What a node sends in step k is handled by
the others at once, so a command sent at t_k acts on the ship from t_k.

Traces: by default :func:`simulate` streams every node's per-step trace to disk while it runs
(:class:`TraceSpool`, one ``.npy`` file per ``node.column``), so a run holds a few thousand
steps of traces in memory however long it is; ``RunResult.traces`` then reads a column from
its file when asked (:class:`TraceFiles`).
"""

from __future__ import annotations

import gc
import shutil
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dphil.control.triggers import PolicyName, paper_condition, policy_name
from dphil.nodes.controller import ControllerNode
from dphil.nodes.plant import PlantNode
from dphil.protocol.messages import CHANNELS, ROLES, Message
from dphil.protocol.node import Node
from dphil.run import metrics
from dphil.run.schema import RunSummary
from dphil.run.spool import TraceSpool
from dphil.run.transport import DirectTransport, Transport
from dphil.scenario import Scenario
from firmware_sim.ecu import ThrusterEcu

Progress = Callable[[int, int, int], None]  # (step, n_steps, frames sent)


@dataclass
class Loop:
    """The nodes of one run, in lockstep order."""

    plant: PlantNode
    controller: ControllerNode
    ecus: list[ThrusterEcu]

    @property
    def nodes(self) -> list[Node]:
        """All nodes in step order."""
        return [self.plant, self.controller, *self.ecus]


def build_loop(sc: Scenario, policy: PolicyName, period_s: float | None = None,
               seed: int | None = None) -> Loop:
    """Nodes of scenario ``sc`` with transmission policy ``policy`` on every channel."""
    from dphil.run.roles import make_node

    plant = make_node("plant", sc, seed=seed)
    controller = make_node("controller", sc, policy, period_s)
    ecus = [make_node(f"ecu{i}", sc) for i in range(1, 7)]
    assert isinstance(plant, PlantNode) and isinstance(controller, ControllerNode)
    return Loop(plant, controller, [e for e in ecus if isinstance(e, ThrusterEcu)])


@dataclass
class RunResult:
    """Everything a run produced."""

    scenario: Scenario
    trigger: str
    seed: int
    n_steps: int
    wall_s: float
    traces: Mapping[str, np.ndarray]  # dict in memory, or TraceFiles on disk
    tx: list[tuple[int, str, float]]  # controller transmissions: (step, channel, value)
    frames: dict[str, int] = field(default_factory=dict)  # messages published, per sender
    period_s: float | None = None
    events: list[tuple[int, str, str]] = field(default_factory=list)  # (step, node, what)

    @property
    def time_s(self) -> np.ndarray:
        """Sim time of each step."""
        return np.arange(self.n_steps) * self.scenario.run.dt_s

    def moving_eta_d(self) -> np.ndarray | None:
        """The set point of each step, (n, 3): x m, y m, heading deg, when the scenario moves it
        (``setpoints`` events, as the controller follows them); None when it is constant."""
        sched = self.scenario.schedule()
        return sched.eta_d_series(self.time_s) if sched.has_moves else None

    def channel_times(self) -> dict[str, list[float]]:
        """Transmission instants per channel."""
        dt = self.scenario.run.dt_s
        out: dict[str, list[float]] = {c: [] for c in CHANNELS}
        for k, ch, _ in self.tx:
            out[ch].append(k * dt)
        return out

    def summary(self) -> RunSummary:
        """The summary.json content (its schema: :class:`dphil.run.schema.RunSummary`).

        Reads one trace column at a time (and lets it go), so on disk traces a summary needs
        a few columns' worth of memory."""
        sc = self.scenario
        dt = sc.run.dt_s
        tr = self.traces
        moving = self.moving_eta_d()  # errors against the set point of each step
        e = metrics.errors(tr["plant.eta"], sc.run.eta_d if moving is None else moving)
        del moving
        mae = metrics.mae(e)
        station = metrics.station_keeping(e, dt, min(100.0, self.n_steps * dt))
        del e
        tau = tr["plant.tau"]
        mai, mtv = metrics.mai(tau), metrics.mtv(tau)
        del tau
        times = self.channel_times()
        channels = [metrics.channel_stats(c, times[c]) for c in CHANNELS]
        lam = tr["controller.lambda_hat"]
        lam_min, lam_max = float(lam.min()), float(lam.max())
        del lam
        wn_max = float(tr["controller.w_norm"].max())
        finite = all(bool(np.all(np.isfinite(tr[key]))) for key in tr)
        return {
            "scenario": sc.name,
            "trigger": self.trigger,
            "period_s": self.period_s,
            "seed": self.seed,
            "duration_s": self.n_steps * dt,
            "dt_s": dt,
            "eta_d": [float(x) for x in sc.run.eta_d],
            "wall_s": self.wall_s,
            "realtime_factor": (self.n_steps * dt) / self.wall_s if self.wall_s > 0 else None,
            "metrics": {
                "mae": mae,
                "mai": mai,
                "mtv": mtv,
                "station_keeping": station,
            },
            "channels": channels,
            "total_transmissions": int(sum(c["tc"] for c in channels)),
            "frames": dict(self.frames),
            "events": [{"t_s": k * dt, "node": node, "event": text}
                       for k, node, text in sorted(self.events)],
            "bounded": {
                "finite": finite,
                "lambda_hat_min": lam_min,
                "lambda_hat_max": lam_max,
                "w_hat_norm_max": wn_max,
            },
            "outside_paper_condition": paper_condition(policy_name(self.trigger), sc.trigger),
        }


def run_loop(loop: Loop, sc: Scenario, transport: Transport, n_steps: int,
             progress: Progress | None = None, spool: TraceSpool | None = None) -> None:
    """Step every node of ``loop`` in lockstep order for ``n_steps`` steps (traces on
    ``spool``'s files if given, else in memory)."""
    nodes = loop.nodes
    for node in nodes:
        if spool is None:
            node.start(n_steps)
        else:
            spool.start(node)
    publish = transport.publish
    steps = [(node, node.step) for node in nodes]
    every = max(1, n_steps // 200)
    turn = spool.next_turn if spool is not None else -1
    for k in range(n_steps):
        if k == turn and spool is not None:
            spool.turn(k)
            turn = spool.next_turn
        for node, step in steps:
            out = step(k)
            if out:
                publish(k, node, out)
        if progress is not None and k % every == 0:
            progress(k, n_steps, getattr(transport, "sent", 0))
    for node in loop.nodes:
        node.finish(n_steps)


def collect_traces(loop: Loop) -> dict[str, np.ndarray]:
    """All node traces, keyed ``node.column``."""
    out: dict[str, np.ndarray] = {}
    for node in loop.nodes:
        for key, arr in node.trace.items():
            out[f"{node.name}.{key}"] = arr
    return out


def collect_events(nodes: list[Node]) -> list[tuple[int, str, str]]:
    """Every node's detections and reactions, in time order."""
    return sorted((k, node.name, text) for node in nodes for k, text in node.events)


def matched_period(total_tx: int, n_channels: int, duration_s: float, dt_s: float) -> float:
    """The periodic rate that spends ``total_tx`` frames over ``n_channels`` channels."""
    per_channel = max(1.0, total_tx / n_channels)
    period = duration_s / per_channel
    return max(dt_s, round(period / dt_s) * dt_s)


def acceptance(codec: Any) -> Callable[[Node, type], bool]:
    """``accepts(node, message_class)`` for a :class:`DirectTransport`: the message classes of
    the CAN IDs the node's role reads on a bus (dphil.run.roles.accepted_ids)."""
    from dphil.run.roles import accepted_ids

    cache: dict[tuple[str, type], bool] = {}

    def accepts(node: Node, cls: type) -> bool:
        key = (node.name, cls)
        if key not in cache:  # a node that is none of the roles hears everything
            cache[key] = (node.name not in ROLES
                          or bool(accepted_ids(node.name, codec) & set(codec.ids_of(cls))))
        return cache[key]

    return accepts


def simulate(sc: Scenario, trigger: PolicyName = "self", duration_s: float | None = None,
             seed: int | None = None, progress: Progress | None = None,
             quantize: Callable[[Message], Message] | None = None,
             period_s: float | None = None,
             tap: Callable[[int, str, Message], None] | None = None,
             trace_dir: str | Path | None = None, stream_traces: bool = True) -> RunResult:
    """Run scenario ``sc`` in one process with transmission policy ``trigger``.

    ``periodic-matched`` first runs the self-triggered scheme to find its frame count, unless
    ``period_s`` is given.  Every message passes through ``quantize`` (default: the DBC codec's), so
    that receivers see exactly the values a CAN frame carries, as in a bus run.

    Traces are streamed to ``.npy`` files in ``trace_dir`` (default: a temporary directory,
    removed with the result's traces) while the run goes on; ``stream_traces=False`` keeps
    them in memory instead (the same numbers).
    """
    seed = sc.run.seed if seed is None else seed
    if duration_s is not None:
        from dataclasses import replace

        sc = replace(sc, run=replace(sc.run, duration_s=duration_s))
    if trigger == "periodic-matched" and period_s is None:
        ref_dir = None if trace_dir is None else Path(trace_dir) / "matched-reference"
        ref = simulate(sc, "self", seed=seed, quantize=quantize, stream_traces=stream_traces,
                       trace_dir=ref_dir)
        period_s = matched_period(len(ref.tx), len(CHANNELS), sc.run.duration_s, sc.run.dt_s)
        del ref
        if ref_dir is not None:
            shutil.rmtree(ref_dir, ignore_errors=True)
    loop = build_loop(sc, trigger, period_s, seed)
    from dphil.canbus.codec import Codec

    codec = Codec.from_dbc()
    if quantize is None:
        quantize = codec.quantize  # receivers see exactly what a frame carries
    transport = DirectTransport(loop.nodes, quantize=quantize, tap=tap,
                                accepts=acceptance(codec))
    n = sc.run.n_steps
    spool = TraceSpool(n, trace_dir) if stream_traces else None
    # the loop makes and drops many small tuples: keep the cyclic GC from walking every
    # long-lived object (numpy, cantools, the scenario) again and again meanwhile
    frozen = gc.get_freeze_count() == 0
    if frozen:
        gc.freeze()
    t0 = time.perf_counter()
    try:
        run_loop(loop, sc, transport, n, progress, spool)
    except BaseException:
        if spool is not None:
            spool.discard()
        raise
    finally:
        wall = time.perf_counter() - t0
        if frozen:
            gc.unfreeze()
    traces: Mapping[str, np.ndarray] = collect_traces(loop) if spool is None else spool.close()
    return RunResult(sc, trigger, seed, n, wall, traces, loop.controller.tx,
                     transport.counts,
                     period_s if trigger in ("periodic", "periodic-matched") else None,
                     collect_events(loop.nodes))
