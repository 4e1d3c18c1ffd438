"""Bus-load accounting per CAN ID and logical channel: a python-can Listener and log analysis.

Why: self-triggered control is about sending fewer frames; this engine measures what actually
crossed the bus, bit-exactly (:mod:`dphil.canbus.framebits`), per CAN ID and per DBC channel,
from a live bus or from candump ``.log``, Vector ``.asc``, ``.blf`` and other python-can logs.

This module is the package's front: every name callers use is importable from here.  The
layers behind it, each importing only those after it:

* :mod:`~dphil.busload.readers`: the suffix -> reader registry and :func:`analyse_log`;
  :mod:`~dphil.busload.vectorised` (the candump reader: numpy over chunks of lines, their
  columns by :mod:`~dphil.busload.linecols`, classical and CAN FD bits by
  :mod:`~dphil.busload.vbits`), :mod:`~dphil.busload.candump` (the line parser, for every line
  the vectorised reader does not take), :mod:`~dphil.busload.blf` (BLF header checks);
* :mod:`~dphil.busload.accounting`: :class:`BusLoadMeter`, the Listener that accounts frames,
  with its ID registry (:mod:`~dphil.busload.keys`, chunks through
  :mod:`~dphil.busload.keytable`) and reorder buffer (:mod:`~dphil.busload.pending`);
* :mod:`~dphil.busload.figures`: every figure of the report (the rows per ID and channel built
  a column at a time by :mod:`~dphil.busload.rows`), from the running statistics of
  :mod:`~dphil.busload.stream` (per block: :mod:`~dphil.busload.groups`, over the runs of each
  group by :mod:`~dphil.busload.runs`; histogram samples: :mod:`~dphil.busload.samples`);
  nothing is kept per frame;
* :mod:`~dphil.busload.results` (the report's TypedDicts) and :mod:`~dphil.busload.names`.

Definitions used in every report:

* load % = bits on the wire / (nominal bitrate x time) x 100; the mean load uses the log's
  duration (last minus first timestamp); the peak load is the largest over all sliding windows
  of the stated length (a window can always be slid to start at a frame, so windows starting
  at each frame are enough);
* each frame's bits are counted at its timestamp; error frames are counted, not given bits;
* inter-arrival = difference of consecutive timestamps of one ID; jitter = standard deviation of
  the inter-arrival times (and max - min as ``jitter_pp_s``; a running figure, equal to numpy's
  ``std`` of all of them to about 1e-15 relative); for command channels TC is the frame count,
  TTI_min / TTI_max the smallest / largest inter-arrival time;
* the load timeline: bins of the shortest window from the first frame, or of the smallest
  power-of-two multiple of it that gives at most 20,000 bins.

Bad log lines are reported with file and line number, counted and skipped; a receiver never
raises out of :meth:`BusLoadMeter.on_message_received`.
"""

from __future__ import annotations

from dphil.busload.accounting import (
    DEFAULT_BITRATE,
    DEFAULT_WINDOWS,
    HISTOGRAM_SAMPLES,
    MAX_BAD_LINES_KEPT,
    BusLoadMeter,
    excerpt,
)
from dphil.busload.candump import read_candump_lines
from dphil.busload.figures import FD_MODEL, MAX_TIMELINE_BINS, interval_stats, stuffing_model, wkey
from dphil.busload.names import IdInfo, Names, raw_name
from dphil.busload.readers import (
    READERS,
    Reader,
    analyse_log,
    read_asc,
    read_blf,
    read_with_python_can,
    reader_for,
)
from dphil.busload.results import (
    BusLoadReport,
    ChannelRow,
    ComparisonRow,
    IdRow,
    IntervalStats,
    PeakWindow,
    ReportData,
    Timeline,
    Totals,
)
from dphil.busload.vectorised import read_candump

__all__ = [
    "DEFAULT_BITRATE",
    "DEFAULT_WINDOWS",
    "FD_MODEL",
    "HISTOGRAM_SAMPLES",
    "MAX_BAD_LINES_KEPT",
    "MAX_TIMELINE_BINS",
    "READERS",
    "BusLoadMeter",
    "BusLoadReport",
    "ChannelRow",
    "ComparisonRow",
    "IdInfo",
    "IdRow",
    "IntervalStats",
    "Names",
    "PeakWindow",
    "Reader",
    "ReportData",
    "Timeline",
    "Totals",
    "analyse_log",
    "excerpt",
    "interval_stats",
    "raw_name",
    "read_asc",
    "read_blf",
    "read_candump",
    "read_candump_lines",
    "read_with_python_can",
    "reader_for",
    "stuffing_model",
    "wkey",
]
