"""The figures of a bus-load report, computed from the accounted frames (pure numpy, no state).

Definitions (also in :mod:`dphil.busload.meter`): load % = bits / (bitrate x time) x 100 over
the log's duration (last minus first timestamp); the peak load is the largest over windows
[t_i, t_i + w) starting at each frame (two pointers over the sorted timestamps); inter-arrival =
difference of consecutive timestamps of one ID, jitter = their standard deviation.
"""

from __future__ import annotations

import numpy as np

from dphil.busload.names import IdInfo, raw_name
from dphil.busload.results import ChannelRow, IdRow, IntervalStats, PeakWindow, Timeline, Totals
from dphil.canbus.framebits import Stuffing
from dphil.protocol.messages import CHANNELS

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
MAX_TIMELINE_BINS = 20_000

#: (arbitration ID, extended, what the DBC says) of each accounted key, in first-seen order
KeyInfo = tuple[int, bool, IdInfo]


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


class Figures:
    """The frames of one analysis, sorted by time, and every figure computed from them."""

    def __init__(
        self,
        ts: np.ndarray,
        bits: np.ndarray,
        keys: np.ndarray,
        infos: list[KeyInfo],
        bitrate: float,
        windows: tuple[float, ...],
        busy: np.ndarray | None = None,
    ) -> None:
        order = np.argsort(ts, kind="stable")
        self.ts, self.bits, self.keys = ts[order], bits[order], keys[order]
        #: each frame's time on the bus in nominal bit times (its bits, but for CAN FD frames
        #: whose data phase runs at the data bitrate); loads and peaks are computed from it
        self.busy = self.bits if busy is None else busy[order]
        self.n = len(ts)
        self.duration = float(self.ts[-1] - self.ts[0]) if self.n >= 2 else 0.0
        self.start_s = float(self.ts[0]) if self.n else None
        self.infos = infos
        self.bitrate = bitrate
        self.windows = windows
        sim_mask = np.array([i[2].sim_only for i in infos], dtype=bool)
        self.is_sim = sim_mask[self.keys] if self.n else np.zeros(0, dtype=bool)

    # --- basic figures ----------------------------------------------------------------------

    def rate(self, frames: int) -> float | None:
        """Frames per second over the log's duration (None for a log without duration)."""
        return frames / self.duration if self.duration > 0 else None

    def load(self, nbits: float) -> float | None:
        """Mean load % of ``nbits`` (nominal bit times) over the log's duration."""
        if self.duration <= 0:
            return None
        return 100.0 * nbits / (self.bitrate * self.duration)

    def peak(self, t: np.ndarray, b: np.ndarray, window: float) -> PeakWindow:
        """Largest load over windows [t_i, t_i + window) starting at each frame."""
        if len(t) == 0:
            return {"load_pct": 0.0, "start_s": None, "bits": 0}
        cum = np.concatenate(([0], np.cumsum(b)))
        ends = np.searchsorted(t, t + window, side="left")
        in_window = cum[ends] - cum[: len(t)]
        i = int(np.argmax(in_window))
        best = float(in_window[i])
        return {
            "load_pct": 100.0 * best / (self.bitrate * window),
            "start_s": float(t[i]),
            "bits": round(best),  # nominal bit times (= bits unless CAN FD with BRS)
        }

    def peaks(self, t: np.ndarray, b: np.ndarray) -> dict[str, float]:
        """Peak load % per window length."""
        return {wkey(w): self.peak(t, b, w)["load_pct"] for w in self.windows}

    def totals(self, sel: np.ndarray | None) -> Totals:
        """Frames, bits, loads and peaks of all frames or of the frames selected by a mask."""
        t = self.ts if sel is None else self.ts[sel]
        b = self.bits if sel is None else self.bits[sel]
        u = self.busy if sel is None else self.busy[sel]
        peak = {wkey(w): self.peak(t, u, w) for w in self.windows}
        return {
            "frames": len(t),
            "bits": int(b.sum()),
            "frames_per_s": self.rate(len(t)),
            "load_pct": self.load(float(u.sum())),
            "peak_load_pct": peak[wkey(self.windows[0])]["load_pct"],
            "peak": peak,
        }

    # --- per ID and per channel -------------------------------------------------------------

    def rows(self) -> tuple[list[IdRow], list[ChannelRow], dict[str, np.ndarray]]:
        """Rows per ID (sorted by ID), per channel (by lowest ID), inter-arrivals per channel."""
        ids, intervals = self._id_rows()
        channels = self._channel_rows(ids)
        ids.sort(key=lambda r: (r["extended"], r["arbitration_id"]))
        return ids, channels, intervals

    def _id_rows(self) -> tuple[list[IdRow], dict[str, np.ndarray]]:
        """One row per accounted key, in first-seen order, and the gaps per channel."""
        grouped = np.argsort(self.keys, kind="stable")
        bounds = np.searchsorted(self.keys[grouped], np.arange(len(self.infos) + 1))
        rows: list[IdRow] = []
        intervals: dict[str, np.ndarray] = {}
        for k, (arb, ext, info) in enumerate(self.infos):
            sel = grouped[bounds[k] : bounds[k + 1]]
            t, b, u = self.ts[sel], self.bits[sel], self.busy[sel]
            gaps = np.diff(t)
            rows.append(self._id_row(arb, ext, info, t, b, u, gaps))
            before = intervals.get(info.channel)
            intervals[info.channel] = gaps if before is None else np.concatenate([before, gaps])
        return rows, intervals

    def _id_row(
        self, arb: int, ext: bool, info: IdInfo, t: np.ndarray, b: np.ndarray, u: np.ndarray,
        gaps: np.ndarray,
    ) -> IdRow:
        peak = self.peaks(t, u)
        row: IdRow = {
            "arbitration_id": arb,
            "id_hex": raw_name(arb, ext),
            "extended": ext,
            "name": info.name,
            "channel": info.channel,
            "sim_only": info.sim_only,
            "frames": len(t),
            "bits": int(b.sum()),
            "frames_per_s": self.rate(len(t)),
            "load_pct": self.load(float(u.sum())),
            "peak": peak,
            "interval_s": interval_stats(gaps),
            "peak_load_pct": peak[wkey(self.windows[0])],
        }
        if info.channel in CHANNELS:
            row["TC"] = len(t)
            row["TTI_min_s"] = row["interval_s"]["min"]
            row["TTI_max_s"] = row["interval_s"]["max"]
        return row

    def _channel_rows(self, ids: list[IdRow]) -> list[ChannelRow]:
        """The ID rows (in first-seen order, as ``self.infos``) summed per logical channel."""
        per_channel: dict[str, ChannelRow] = {}
        members: dict[str, list[int]] = {}
        for k, row in enumerate(ids):
            name = row["channel"]
            ch = per_channel.setdefault(
                name, {"channel": name, "ids": [], "frames": 0, "bits": 0, "sim_only": True}
            )
            ch["ids"].append(row["arbitration_id"])
            ch["frames"] += row["frames"]
            ch["bits"] += row["bits"]
            ch["sim_only"] = ch["sim_only"] and row["sim_only"]
            members.setdefault(name, []).append(k)
        for name, ch in per_channel.items():
            mask = np.isin(self.keys, members[name])
            t = self.ts[mask]
            ch["frames_per_s"] = self.rate(ch["frames"])
            ch["load_pct"] = self.load(float(self.busy[mask].sum()))
            ch["peak"] = self.peaks(t, self.busy[mask])
            ch["peak_load_pct"] = ch["peak"][wkey(self.windows[0])]
            ch["interval_s"] = interval_stats(np.diff(t))
            if name in CHANNELS:
                ch["TC"] = ch["frames"]
                ch["TTI_min_s"] = ch["interval_s"]["min"]
                ch["TTI_max_s"] = ch["interval_s"]["max"]
        return sorted(per_channel.values(), key=lambda c: min(c["ids"]) if c["ids"] else 0)

    # --- load over time ---------------------------------------------------------------------

    def timeline(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Load % in consecutive bins of the shortest window (coarser for very long logs)."""
        ts, bits, operational = self.ts, self.busy, ~self.is_sim
        span = float(ts[-1] - ts[0])
        width = self.windows[0]
        if span / width > MAX_TIMELINE_BINS:
            width = span / MAX_TIMELINE_BINS
        nbins = int(span // width) + 1
        idx = np.minimum(((ts - ts[0]) / width).astype(np.int64), nbins - 1)
        total = np.bincount(idx, weights=bits, minlength=nbins)
        oper = np.bincount(idx[operational], weights=bits[operational], minlength=nbins)
        scale = 100.0 / (self.bitrate * width)
        return np.arange(nbins) * width, total * scale, oper * scale

    def timeline_json(self, t: np.ndarray, load: np.ndarray) -> Timeline:
        """The ``timeline`` of the JSON from :meth:`timeline`'s bins and total load."""
        return {
            "bin_s": float(t[1] - t[0]) if len(t) > 1 else self.windows[0],
            "load_pct": [round(float(x), 4) for x in load],
        }
