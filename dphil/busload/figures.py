"""The figures of a bus-load report, from the running statistics of an analysis (no frames).

Definitions (also in :mod:`dphil.busload.meter`): load % = bits / (bitrate x time) x 100 over
the log's duration (last minus first timestamp); the peak load is the largest over windows
[t_i, t_i + w) starting at each frame; inter-arrival = difference of consecutive timestamps of
one ID, jitter = their standard deviation.  How they are gathered without keeping frames:
:mod:`dphil.busload.stream`.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

from dphil.busload.results import ChannelRow, IdRow, IntervalStats, PeakWindow, Timeline, Totals
from dphil.busload.rows import (
    Columns,
    add_command_figures,
    id_rows,
    interval_columns,
    peak_dicts,
    pick,
    single_id_channels,
)
from dphil.busload.stream import MAX_TIMELINE_BINS
from dphil.canbus.framebits import Stuffing

if TYPE_CHECKING:
    from dphil.busload.groups import GroupStats
    from dphil.busload.keys import KeyRegistry
    from dphil.busload.stream import StreamState

__all__ = ["FD_MODEL", "FD_MODEL_BRS", "MAX_TIMELINE_BINS", "Figures", "interval_stats",
           "stuffing_model", "wkey"]

FD_MODEL = (
    "CAN FD: ISO 11898-1:2015 frame, header 22/41 bits, CRC field with fixed stuff bits (28 bits "
    "up to 16 bytes, 33 above), dynamic stuffing over header and data only; none/worst as the "
    "Linux kernel's can_frame_bits; all bits at the nominal bit time (BRS not time-weighted)"
)
FD_MODEL_BRS = (
    "CAN FD: ISO 11898-1:2015 frame, header 22/41 bits, CRC field with fixed stuff bits (28 bits "
    "up to 16 bytes, 33 above), dynamic stuffing over header and data only; frames with BRS: "
    "ESI, DLC, data, the CRC field and their stuff bits at the data bitrate, the rest at the "
    "nominal one (loads are bus time; bits are bits)"
)


def wkey(window: float) -> str:
    """The JSON key of a window length: ``0.1s``."""
    return f"{window:g}s"


def stuffing_model(mode: Stuffing) -> str:
    """The one-line statement of a stuffing mode in the report."""
    return {
        Stuffing.EXACT: "exact: real bit stream, CRC-15 and stuff bits (canbusload -e)",
        Stuffing.WORST: "worst case: 55+10n / 80+10n bits (can-utils canbusload default)",
        Stuffing.NONE: "no stuffing: 47+8n / 67+8n bits (Linux can_frame_bits, canbusload -i)",
    }[mode]


def interval_stats(gaps: np.ndarray) -> IntervalStats:
    """Min, mean, max, standard deviation and peak-to-peak of inter-arrival times."""
    if len(gaps) == 0:
        return {"min": None, "mean": None, "max": None, "jitter_s": None, "jitter_pp_s": None}
    lo, hi = float(gaps.min()), float(gaps.max())
    return {
        "min": lo,
        "mean": float(gaps.mean()),
        "max": hi,
        "jitter_s": float(gaps.std()),
        "jitter_pp_s": hi - lo,
    }


@contextmanager
def _no_cyclic_gc() -> Iterator[None]:
    """Pause the cyclic garbage collector: the rows are tens of thousands of new dicts without
    reference cycles, and collecting while they are made costs as much as making them."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


class Figures:
    """Every figure of the report from a finished :class:`~dphil.busload.stream.StreamState`."""

    def __init__(self, state: StreamState, reg: KeyRegistry, bitrate: float,
                 windows: tuple[float, ...]) -> None:
        self.state = state
        self.reg = reg  # the IDs: names, channels, key values
        self.bitrate = bitrate
        self.windows = windows
        self.n = int(state.key_frames.sum())
        self.duration = state.t_max - state.t_min if self.n >= 2 else 0.0
        self.start_s = state.t_min if self.n else None
        self.busy = state.key_bits - state.key_saving  # bus time per ID, nominal bit times
        self.exact_busy = not state.key_saving.any()

    # --- basic figures ----------------------------------------------------------------------

    def rate(self, frames: int) -> float | None:
        """Frames per second over the log's duration (None for a log without duration)."""
        return frames / self.duration if self.duration > 0 else None

    def load(self, nbits: float) -> float | None:
        """Mean load % of ``nbits`` (nominal bit times) over the log's duration."""
        if self.duration <= 0:
            return None
        return 100.0 * nbits / (self.bitrate * self.duration)

    def _busy(self, keys: list[int] | np.ndarray) -> float:
        if self.exact_busy:  # integers: the sum of ints, as a sum over the frames gives
            return float(int(self.state.key_bits[keys].sum()))
        return float(self.busy[keys].sum())

    def totals(self, scope: int) -> Totals:
        """All (0), operational (1) or simulation-only (2) traffic."""
        sim = self.state.key_sim
        sel = np.ones(len(sim), dtype=bool) if scope == 0 else (sim if scope == 2 else ~sim)
        frames = int(self.state.key_frames[sel].sum())
        peak: dict[str, PeakWindow] = {}
        for wi, w in enumerate(self.windows):
            best = float(self.state.best[scope, wi])
            if frames == 0 or best < 0:
                peak[wkey(w)] = {"load_pct": 0.0, "start_s": None, "bits": 0}
                continue
            peak[wkey(w)] = {
                "load_pct": 100.0 * best / (self.bitrate * w),
                "start_s": float(self.state.best_start[scope, wi]),
                "bits": round(best),  # nominal bit times (= bits unless CAN FD with BRS)
            }
        return {
            "frames": frames,
            "bits": int(self.state.key_bits[sel].sum()),
            "frames_per_s": self.rate(frames),
            "load_pct": self.load(self._busy(np.flatnonzero(sel))),
            "peak_load_pct": peak[wkey(self.windows[0])]["load_pct"],
            "peak": peak,
        }

    # --- per ID and per channel -------------------------------------------------------------

    def _columns(self, stats: GroupStats, rows: np.ndarray, frames: np.ndarray,
                 busy: np.ndarray) -> Columns:
        """The figures of groups ``rows`` of ``stats`` as lists (the same float operations as
        :meth:`rate`, :meth:`load`, :func:`interval_stats`, element by element)."""
        n = stats.gap_n[rows]
        with np.errstate(divide="ignore", invalid="ignore"):
            mean = stats.gap_sum[rows] / n
            jitter = np.sqrt(np.maximum(stats.gap_m2[rows], 0.0) / n)
        lo, hi = stats.gap_min[rows], stats.gap_max[rows]
        peak = 100.0 * stats.peak[rows] / (self.bitrate * np.array(self.windows))
        peaks, first = peak_dicts([wkey(w) for w in self.windows], peak)
        cols: Columns = {
            "rate": (frames / self.duration).tolist() if self.duration > 0 else [None] * len(rows),
            "load": ((100.0 * busy) / (self.bitrate * self.duration)).tolist()
            if self.duration > 0 else [None] * len(rows),
            "peak": peaks,
            "peak_first": first,
        }
        interval_columns(cols, n > 0, (lo, mean, hi, jitter, hi - lo))
        return cols

    def rows(self) -> tuple[list[IdRow], list[ChannelRow], dict[str, np.ndarray]]:
        """Rows per ID (sorted by ID), per channel (by lowest ID), inter-arrival samples per
        channel (every one, or an even thinning: :mod:`dphil.busload.samples`)."""
        with _no_cyclic_gc():
            return self._rows()

    def _rows(self) -> tuple[list[IdRow], list[ChannelRow], dict[str, np.ndarray]]:
        reg, state = self.reg, self.state
        values = reg.array()
        arb, ext = values & 0x7FFFFFFF, values >> 31
        by_id = np.lexsort((arb, ext))  # the keys of the ID rows: by (extended, ID)
        frames = state.key_frames[by_id]
        busy = state.key_bits[by_id].astype(np.float64) if self.exact_busy else self.busy[by_id]
        cols = self._columns(state.keys, by_id, frames, busy)
        hexes = pick(reg.id_hex, by_id)  # without a DBC names and channels are these too
        names = hexes if reg.name == reg.id_hex else pick(reg.name, by_id)
        cols.update(arb=arb[by_id].tolist(), ext=ext[by_id].astype(bool).tolist(),
                    frames=frames.tolist(), bits=state.key_bits[by_id].tolist(), id_hex=hexes,
                    name=names,
                    channel=names if reg.channel == reg.name else pick(reg.channel, by_id),
                    sim=pick(reg.sim, by_id) if any(reg.sim) else [False] * len(by_id))
        ids = id_rows(reg, by_id, cols)
        row_of = np.empty(len(by_id), dtype=np.intp)  # key -> its row
        row_of[by_id] = np.arange(len(by_id))
        channels = self._channel_rows(ids, cols, row_of, arb)
        intervals = {}
        if state.samples.enabled:
            intervals = {reg.channel[first]: state.samples.get(c)
                         for c, first in enumerate(reg.channel_first)}
        return ids, channels, intervals

    def _channel_rows(self, ids: list[IdRow], cols: Columns, row_of: np.ndarray,
                      arb: np.ndarray) -> list[ChannelRow]:
        """One row per logical channel, by lowest ID: a channel of one ID has that ID's
        figures, a channel of several its own running figures."""
        reg = self.reg
        lowest = np.full(len(reg.channel_first), np.iinfo(np.int64).max)
        np.minimum.at(lowest, self.state.key_chan[: len(arb)], arb)  # each channel's lowest ID
        by_chan = np.argsort(lowest, kind="stable")  # the channels of the rows
        firsts = np.asarray(reg.channel_first, dtype=np.intp)
        out = single_id_channels(cols, row_of[firsts[by_chan]])
        multi = np.flatnonzero(self.state.chan_multi[by_chan]).tolist()
        if multi:
            chans = by_chan[multi]
            members = [[ids[row_of[k]] for k in reg.members(c)] for c in chans.tolist()]
            frames = np.array([sum(row["frames"] for row in rows) for rows in members])
            busy = np.array([self._busy(reg.members(c)) for c in chans.tolist()])
            chan_cols = self._columns(self.state.chans, chans, frames, busy)
            for i, (j, rows) in enumerate(zip(multi, members, strict=True)):
                out[j] = self._many_ids_channel(rows, chan_cols, i)
        add_command_figures(reg, out, by_chan)
        return out

    def _many_ids_channel(self, rows: list[IdRow], cols: Columns, i: int) -> ChannelRow:
        """The row of a channel of several IDs (``rows``: theirs, in first-seen order)."""
        return {
            "channel": rows[0]["channel"],
            "ids": [row["arbitration_id"] for row in rows],
            "frames": sum(row["frames"] for row in rows),
            "bits": sum(row["bits"] for row in rows),
            "sim_only": all(row["sim_only"] for row in rows),
            "frames_per_s": cols["rate"][i],
            "load_pct": cols["load"][i],
            "peak": cols["peak"][i],
            "peak_load_pct": cols["peak_first"][i],
            "interval_s": cols["interval"][i],
        }

    # --- load over time ---------------------------------------------------------------------

    def timeline(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Load % in consecutive bins of the shortest window (coarser for very long logs)."""
        width, total, oper = self.state.timeline.result(self.state.t_max - self.state.t_min)
        scale = 100.0 / (self.bitrate * width)
        return np.arange(len(total)) * width, total * scale, oper * scale

    def timeline_json(self, t: np.ndarray, load: np.ndarray) -> Timeline:
        """The ``timeline`` of the JSON from :meth:`timeline`'s bins and total load."""
        return {
            "bin_s": float(t[1] - t[0]) if len(t) > 1 else self.windows[0],
            "load_pct": [round(float(x), 4) for x in load],
        }
