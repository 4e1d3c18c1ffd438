"""What a HIL run is given (:class:`HilOptions`) and what it gives back (:class:`HilResult`):
the simulation-style result plus what the bus saw, the fault summary and the reconciliation of
every frame sent against every frame decoded."""

from __future__ import annotations

import logging
import uuid
from dataclasses import dataclass, field
from typing import Any, Literal

from dphil.busload.meter import BusLoadMeter
from dphil.canbus.codec import Codec
from dphil.canbus.port import BusInfo
from dphil.control.triggers import PolicyName
from dphil.run.realtime import SPIN_S
from dphil.run.roles import ROLES, accepted_ids
from dphil.run.schema import (
    BusChannel,
    BusTotals,
    FaultSummary,
    ReconcileRow,
    RunSummary,
    TimelineEntry,
)
from dphil.run.sim import RunResult

Mode = Literal["lockstep", "realtime"]
log = logging.getLogger(__name__)


@dataclass
class HilOptions:
    """How a HIL run is wired."""

    #: "inproc" (dphil.canbus.inproc, every node in this process; the default), "virtual"
    #: (python-can's VirtualBus, in this process) or "socketcan"
    interface: str = "inproc"
    channel: str | None = None  # None: a private inproc/virtual channel, vcan0 for socketcan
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
    #: realtime, one process: try SCHED_FIFO for the pacing thread (kept only if permitted)
    sched_fifo: bool = True
    #: realtime, one process: busy-wait this long before each deadline instead of sleeping
    #: (a longer spin lowers the lateness a late wake-up causes and costs that share of a core);
    #: None: realtime.SPIN_S, at most half a step
    spin_s: float | None = None
    #: the bus log's format (dphil.canbus.logformats.LOG_FORMATS): DIR/bus.log, bus.asc, ...
    log_format: str = "candump"
    #: --processes: how long every node process may take to say it is listening (None: the
    #: longer of 60 s and timeout_s)
    ready_timeout_s: float | None = None

    def spin_for(self, dt_s: float) -> float:
        """The spin of a run with steps of ``dt_s``."""
        return min(SPIN_S, dt_s / 2) if self.spin_s is None else self.spin_s

    def ready_wait_s(self) -> float:
        """The readiness wait of node processes."""
        return max(60.0, self.timeout_s) if self.ready_timeout_s is None else self.ready_timeout_s

    def resolved_channel(self) -> str:
        """The channel to use: given, or a fresh private in-process channel, or vcan0."""
        if self.channel:
            return self.channel
        if self.interface in PRIVATE:
            return f"dphil-{uuid.uuid4().hex[:8]}"
        return "vcan0"


#: interfaces on which a run without --channel gets a fresh private channel of its own
PRIVATE = ("inproc", "virtual")


@dataclass
class HilResult:
    """A finished HIL run: the simulation-style result plus what the bus saw."""

    run: RunResult
    busload: dict[str, Any]
    bus: BusInfo
    nodes: dict[str, Any]  # per role: port and codec statistics, lateness
    meter: BusLoadMeter
    injected: dict[str, Any] = field(default_factory=dict)  # per role: what the faults did
    #: real time in one process: how the pacing loop was scheduled (realtime.Pacing.to_dict)
    realtime: dict[str, Any] | None = None
    #: stopped by Ctrl-C or SIGTERM: the results cover the steps done (``run.n_steps``)
    interrupted: bool = False

    def summary(self) -> RunSummary:
        """The simulate schema plus the bus-load totals and per-node statistics."""
        s = self.run.summary()
        if self.interrupted:
            s["interrupted"] = True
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
            "channels": [BusChannel(channel=r["channel"], arbitration_id=r["arbitration_id"],
                                    frames=r["frames"], bits=r["bits"], load_pct=r["load_pct"])
                         for r in b["ids"]],
        }
        if "rx_dropped" in b:  # what the monitor's socket lost (SocketCAN): in no figure above
            s["busload"]["rx_dropped"] = b["rx_dropped"]
        s["nodes"] = self.nodes
        if self.realtime is not None:
            s["realtime"] = self.realtime
        s["faults"] = fault_summary(self)
        return s


def fault_summary(res: HilResult) -> FaultSummary:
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
    timeline: list[TimelineEntry] = []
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


def reconcile(res: HilResult) -> list[ReconcileRow]:
    """Frame counts per CAN ID and receiver: sent - dropped - cut + duplicated - cut at the
    receiver must equal what the receiver decoded (in any status).  Nothing vanishes unseen."""
    codec = Codec.from_dbc()
    rows: list[ReconcileRow] = []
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


def _totals(t: dict[str, Any]) -> BusTotals:
    peak = max((v["load_pct"] for v in t["peak"].values()), default=None)
    return {"frames": t["frames"], "bits": t["bits"], "load_pct": t["load_pct"],
            "peak_load_pct": peak, "peak": t["peak"]}


def warn_node_drops(nodes: dict[str, Any]) -> None:
    """A warning for each node whose socket lost frames in its receive queue (SocketCAN; the
    counts are each node's ``port.rx_dropped`` in summary.json)."""
    for role, rep in nodes.items():
        dropped = rep.get("port", {}).get("rx_dropped")
        if dropped:
            log.warning("the %s's socket dropped %d received frames (its receive queue was "
                        "full): that node never saw them", role, dropped)
