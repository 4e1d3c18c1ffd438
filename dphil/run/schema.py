"""The shape of summary.json, as TypedDicts: what :meth:`RunResult.summary` (``dphil
simulate``) and :meth:`HilResult.summary` (``dphil hil``) return and write.

Keys carry their units (``x_m``, ``tau_r_Nm``, ``tti_min_s``); a value that does not exist (no
interval on a channel sent once, no real-time factor for a zero wall time) is None, written as
JSON null.  The report, the sweep and the study read these keys, so they are typed here once.
"""

from __future__ import annotations

from typing import Any, NotRequired, TypedDict


class PositionErrors(TypedDict):
    """Per-axis errors (Table 2 MAE): x and y in m, heading in deg."""

    x_m: float
    y_m: float
    psi_deg: float


class ForceFigures(TypedDict):
    """Per-axis force figures (Table 2 MAI, MTV): surge and sway in N, yaw in N m."""

    tau_u_N: float
    tau_v_N: float
    tau_r_Nm: float


class StationKeeping(TypedDict):
    """Errors over the last ``window_s`` of a run (the station-keeping phase)."""

    window_s: float
    rms_position_m: float
    max_position_m: float
    rms_heading_deg: float
    max_heading_deg: float


class ChannelStats(TypedDict):
    """One thruster channel's triggered count TC and inter-transmission times (Table 3)."""

    name: str
    tc: int
    tti_min_s: float | None
    tti_max_s: float | None
    tti_mean_s: float | None


class Metrics(TypedDict):
    """Table 2's figures and the station-keeping errors."""

    mae: PositionErrors
    mai: ForceFigures
    mtv: ForceFigures
    station_keeping: StationKeeping


class RunEvent(TypedDict):
    """A node's event (fail-safe entered, thruster lost, ...) at a time of the run."""

    t_s: float
    node: str
    event: str


class Bounded(TypedDict):
    """Theorem 1's boundedness, as seen in the run: all traces finite, the estimates' range."""

    finite: bool
    lambda_hat_min: float
    lambda_hat_max: float
    w_hat_norm_max: float


class BusTotals(TypedDict):
    """Bus-load totals of a set of frames (all, operational, simulation-only)."""

    frames: int
    bits: int
    load_pct: float
    peak_load_pct: float | None
    peak: dict[str, Any]  # per window length: the busiest window (dphil.busload.results)


class BusChannel(TypedDict):
    """One CAN ID's share of the bus."""

    channel: str
    arbitration_id: str
    frames: int
    bits: int
    load_pct: float


class BusLoadSummary(TypedDict):
    """What the bus-load meter measured on the bus of a HIL run."""

    bitrate: float
    stuffing: str
    duration_s: float
    total: BusTotals
    operational: BusTotals
    sim_only: BusTotals
    channels: list[BusChannel]
    #: SocketCAN only: frames the monitor's socket lost (its receive queue was full), in no
    #: figure; None: the kernel cannot say
    rx_dropped: NotRequired[int | None]


class BusDescription(TypedDict):
    """Which bus a HIL run used."""

    interface: str
    channel: str
    source: str


class TimelineEntry(TypedDict):
    """An injection or a reaction, in time order (the faults section of the report)."""

    t_s: float
    node: str
    event: str
    arbitration_id: NotRequired[str]


class ReconcileRow(TypedDict):
    """Frames of one CAN ID from one sender to one receiver: sent, on the wire, decoded."""

    id: str
    channel: str
    sender: str
    receiver: str
    sent: int
    on_wire: int
    cut_rx: int
    decoded: int
    balanced: bool


class FaultSummary(TypedDict):
    """What was injected, what every receiver detected, and what did not balance."""

    specs: list[str]
    injected_totals: dict[str, int]
    injected: dict[str, Any]  # per role: dphil.canbus.faults report
    detected: dict[str, dict[str, int]]  # per message: DecodeStatus name -> count
    lost_by_counter: dict[str, int]
    rejected: int
    timeline: list[TimelineEntry]
    unbalanced: list[ReconcileRow]


class RunSummary(TypedDict):
    """summary.json of ``dphil simulate``; ``dphil hil`` adds the NotRequired keys."""

    scenario: str
    trigger: str
    period_s: float | None
    seed: int
    duration_s: float
    dt_s: float
    eta_d: list[float]  # the set point [x m, y m, heading deg] (the first, if it moves)
    wall_s: float
    realtime_factor: float | None
    metrics: Metrics
    channels: list[ChannelStats]
    total_transmissions: int
    frames: dict[str, int]
    events: list[RunEvent]
    bounded: Bounded
    #: where the trigger's delta is outside the paper's 0 < delta < 1 (eq. (24)); [] inside
    outside_paper_condition: list[str]
    interrupted: NotRequired[bool]
    bus: NotRequired[BusDescription]
    busload: NotRequired[BusLoadSummary]
    nodes: NotRequired[dict[str, Any]]  # per role: port and codec statistics, lateness
    realtime: NotRequired[dict[str, Any]]  # how the real-time pacing loop was scheduled
    faults: NotRequired[FaultSummary]
    report: NotRequired[str]  # the report page's file name, when one was written
    figures: NotRequired[list[str]]  # the figures' file names, when drawn
