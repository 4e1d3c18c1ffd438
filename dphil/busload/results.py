"""The shapes of a bus-load report: TypedDicts for the JSON parts, the report with its arrays.

Why: ``busload.json`` is read by scripts and by :mod:`dphil.run.hilresult`; its keys are written
down here once (the JSON text is these dicts, unchanged), so the builders in
:mod:`dphil.busload.figures` and the renderers in :mod:`dphil.busload.report` are type-checked
against one schema.  :attr:`BusLoadReport.data` stays a plain ``dict`` because reports are also
rebuilt from JSON that was read back (``dphil report``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NotRequired, TypedDict

import numpy as np


class PeakWindow(TypedDict):
    """The busiest window of one length: load, where it starts, bits in it."""

    load_pct: float
    start_s: float | None
    bits: int


class IntervalStats(TypedDict):
    """Inter-arrival times of one ID or channel (None with fewer than two frames)."""

    min: float | None
    mean: float | None
    max: float | None
    jitter_s: float | None
    jitter_pp_s: float | None


class Totals(TypedDict):
    """``total``, ``operational`` and ``sim_only``: frames, bits, loads, peak per window."""

    frames: int
    bits: int
    frames_per_s: float | None
    load_pct: float | None
    peak_load_pct: float | None
    peak: dict[str, PeakWindow]


class IdRow(TypedDict):
    """One row of ``ids``: one CAN ID; command channels also get TC and TTI."""

    arbitration_id: int
    id_hex: str
    extended: bool
    name: str
    channel: str
    sim_only: bool
    frames: int
    bits: int
    frames_per_s: float | None
    load_pct: float | None
    peak: dict[str, float]
    interval_s: IntervalStats
    peak_load_pct: float
    TC: NotRequired[int]
    TTI_min_s: NotRequired[float | None]
    TTI_max_s: NotRequired[float | None]


class ChannelRow(TypedDict):
    """One row of ``channels``: the IDs of one logical channel together."""

    channel: str
    ids: list[int]
    frames: int
    bits: int
    sim_only: bool
    frames_per_s: NotRequired[float | None]
    load_pct: NotRequired[float | None]
    peak: NotRequired[dict[str, float]]
    peak_load_pct: NotRequired[float]
    interval_s: NotRequired[IntervalStats]
    TC: NotRequired[int]
    TTI_min_s: NotRequired[float | None]
    TTI_max_s: NotRequired[float | None]


class Timeline(TypedDict):
    """Load per consecutive bin (the shortest window, coarser for very long logs)."""

    bin_s: float
    load_pct: list[float]


class ReportData(TypedDict):
    """The whole of ``busload.json`` (``timeline`` only when there was a frame)."""

    bitrate: float
    data_bitrate: float | None
    stuffing: str
    stuffing_model: str
    fd_model: str
    windows_s: list[float]
    sources: list[str]
    start_s: float | None
    duration_s: float
    total: Totals
    operational: Totals
    sim_only: Totals
    error_frames: int
    bad_lines: int
    bad_line_examples: list[str]
    listener_errors: int
    listener_error_examples: list[str]
    ids: list[IdRow]
    channels: list[ChannelRow]
    #: only when some frames came too far out of time order (live; a log is read again)
    late_frames: NotRequired[int]
    #: only live on a kernel socket (SocketCAN): the frames the kernel dropped because its
    #: receive queue was full, in none of the figures; None: the kernel cannot say
    rx_dropped: NotRequired[int | None]
    timeline: NotRequired[Timeline]


class ComparisonRow(TypedDict):
    """One channel (or ``[total]`` / ``[operational]``) of run A against run B."""

    channel: str
    frames_a: int
    frames_b: int
    frames_ratio: float | None
    load_pct_a: float | None
    load_pct_b: float | None
    load_ratio: float | None


@dataclass
class BusLoadReport:
    """The result of an analysis: JSON-ready ``data`` (a ``ReportData``) and arrays for plots."""

    data: dict[str, Any]
    #: channel -> a sample of its inter-arrival times, for the histograms (empty unless the meter
    #: was asked to keep them: ``interval_samples``; see :mod:`dphil.busload.samples`)
    intervals: dict[str, np.ndarray] = field(default_factory=dict)
    timeline_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    timeline_load: np.ndarray = field(default_factory=lambda: np.zeros(0))
    timeline_operational: np.ndarray = field(default_factory=lambda: np.zeros(0))
