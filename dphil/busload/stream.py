"""The running state of a bus-load analysis: everything the report needs, nothing per frame.

Why: a 24-hour log has hundreds of millions of frames; memory must not grow with them.  Frames
reach :class:`StreamState` in blocks in time order (the meter sorts what it buffers); each
block updates

* per CAN ID: frames, bits, bus time, inter-arrival figures, peak windows
  (:class:`~dphil.busload.groups.GroupStats`);
* per logical channel with more than one ID: inter-arrival figures and peak windows (a channel
  of one ID has the figures of that ID);
* the peak windows of all, operational and simulation-only traffic;
* the load timeline, in bins of the shortest window that double in width (adjacent pairs
  summed) whenever there would be more than 2 x :data:`MAX_TIMELINE_BINS`;
* a bounded sample of each channel's inter-arrival times (:mod:`~dphil.busload.samples`).

Peak windows need the frames of the last longest window: that tail is kept and goes in front of
the next block.  A frame older than the newest frame already in a block ("late": the meter
keeps a reorder margin, so this is rare) is counted in frames, bits, loads and the timeline,
not in inter-arrival times or peak windows, and counted in ``late_frames``.
"""

from __future__ import annotations

import copy

import numpy as np

from dphil.busload.groups import Block, GroupStats, flat_peak
from dphil.busload.samples import GapSamples

MAX_TIMELINE_BINS = 20_000
_SCOPES = 3  # total, operational, simulation only


class TimelineBins:
    """Bus time per bin of ``w0 * 2**level`` seconds from the first timestamp ``anchor``."""

    def __init__(self, w0: float) -> None:
        self.w0 = w0
        self.anchor: float | None = None
        self.level = 0
        self.total = np.zeros(0)
        self.oper = np.zeros(0)

    def add(self, ts: np.ndarray, u: np.ndarray, oper: np.ndarray | None) -> None:
        """Add frames (time order not needed; before the anchor: the first bin)."""
        if not len(ts):
            return
        if self.anchor is None:
            self.anchor = float(ts.min())
        fine = np.maximum((ts - self.anchor) / self.w0, 0.0)  # as ((t - t0) / w) of one pass
        top = float(fine.max())
        while top / (1 << self.level) >= 2 * MAX_TIMELINE_BINS:
            self._fold()
        idx = fine.astype(np.int64) >> self.level
        size = int(idx.max()) + 1
        if size > len(self.total):
            grown = max(size, min(2 * len(self.total), 2 * MAX_TIMELINE_BINS))
            self.total = np.concatenate([self.total, np.zeros(grown - len(self.total))])
            self.oper = np.concatenate([self.oper, np.zeros(grown - len(self.oper))])
        self.total += np.bincount(idx, weights=u, minlength=len(self.total))
        if oper is None:
            self.oper += np.bincount(idx, weights=u, minlength=len(self.oper))
        elif oper.any():
            self.oper += np.bincount(idx[oper], weights=u[oper], minlength=len(self.oper))

    def _fold(self) -> None:
        self.level += 1
        for name in ("total", "oper"):
            bins = getattr(self, name)
            if len(bins) % 2:
                bins = np.concatenate([bins, [0.0]])
            setattr(self, name, bins.reshape(-1, 2).sum(axis=1))

    def result(self, span: float) -> tuple[float, np.ndarray, np.ndarray]:
        """(bin width, total, operational) for a log of ``span`` seconds: the bins of the
        shortest window, or of the smallest power-of-two multiple that gives at most
        :data:`MAX_TIMELINE_BINS` bins; frames past the last bin go into it."""
        level = self.level
        while span / (self.w0 * (1 << level)) > MAX_TIMELINE_BINS:
            level += 1
        width = self.w0 * (1 << level)
        nbins = int(span // width) + 1
        step = 1 << (level - self.level)
        out = []
        for bins in (self.total, self.oper):
            if step > 1:
                bins = np.concatenate([bins, np.zeros((-len(bins)) % step)])
                bins = bins.reshape(-1, step).sum(axis=1)
            fixed = np.zeros(nbins)
            fixed[: min(nbins, len(bins))] = bins[:nbins]
            fixed[nbins - 1] += bins[nbins:].sum()
            out.append(fixed)
        return width, out[0], out[1]


class StreamState:
    """The running figures of one analysis; see the module docstring."""

    def __init__(self, windows: tuple[float, ...], samples: int) -> None:
        self.windows = windows
        self.w_max = max(windows)
        self.keys = GroupStats(len(windows))
        self.chans = GroupStats(len(windows))
        self.n_keys = 0  # the per-ID arrays have room for more (zeros beyond)
        self.key_frames = np.zeros(0, dtype=np.int64)
        self.key_bits = np.zeros(0, dtype=np.int64)
        self.key_saving = np.zeros(0)  # bus time saved by a faster data phase (CAN FD BRS)
        self.key_sim = np.zeros(0, dtype=bool)
        self.key_chan = np.zeros(0, dtype=np.int64)
        self.chan_multi = np.zeros(0, dtype=bool)  # channels with more than one ID
        self.any_sim = False
        self.best = np.full((_SCOPES, len(windows)), -1.0)
        self.best_start = np.full((_SCOPES, len(windows)), np.nan)
        self.t_min = np.inf
        self.t_max = -np.inf
        self.frontier = -np.inf  # newest timestamp accounted in a block
        self.late_frames = 0
        self.timeline = TimelineBins(windows[0])
        self.samples = GapSamples(samples)
        self._tail: tuple[np.ndarray, np.ndarray, np.ndarray] = (
            np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))

    @property
    def tail_frames(self) -> int:
        """Frames kept for the windows that reach into the next block."""
        return len(self._tail[0])

    # --- keys and channels ------------------------------------------------------------------

    def add_keys(self, channels: list[int] | np.ndarray, sims: list[bool] | np.ndarray,
                 firsts: list[int | None]) -> None:
        """New CAN IDs: their channels, simulation-only flags and, for an ID joining a channel
        that has IDs already, the channel's first ID (else None)."""
        k0, count = self.n_keys, len(channels)
        self.n_keys += count
        if self.n_keys > len(self.key_frames):  # capacity doubles: amortised O(1) per ID
            add = max(16, len(self.key_frames), self.n_keys - len(self.key_frames))
            self.key_frames = np.concatenate([self.key_frames, np.zeros(add, dtype=np.int64)])
            self.key_bits = np.concatenate([self.key_bits, np.zeros(add, dtype=np.int64)])
            self.key_saving = np.concatenate([self.key_saving, np.zeros(add)])
            self.key_sim = np.concatenate([self.key_sim, np.zeros(add, dtype=bool)])
            self.key_chan = np.concatenate([self.key_chan, np.zeros(add, dtype=np.int64)])
        sim = np.asarray(sims, dtype=bool)
        chan = np.asarray(channels, dtype=np.int64)
        self.key_sim[k0 : self.n_keys] = sim
        self.key_chan[k0 : self.n_keys] = chan
        self.any_sim = self.any_sim or bool(sim.any())
        size = int(chan.max()) + 1
        self.keys.grow(self.n_keys)
        self.chans.grow(size)
        self.samples.grow(size)
        if len(self.chan_multi) < size:
            add = max(16, len(self.chan_multi), size - len(self.chan_multi))
            self.chan_multi = np.concatenate([self.chan_multi, np.zeros(add, dtype=bool)])
        if firsts.count(None) == len(firsts):  # every new ID starts a channel of its own
            return
        for channel, first in zip(chan.tolist(), firsts, strict=True):
            if first is not None and not self.chan_multi[channel]:
                self.chan_multi[channel] = True  # until now the channel's figures were its ID's
                self.chans.copy_row(self.keys, first, channel)

    # --- frames -----------------------------------------------------------------------------

    def _sums(self, ts: np.ndarray, keys: np.ndarray, bits: np.ndarray,
              saving: np.ndarray | None) -> np.ndarray:
        """Frames, bits and bus time per ID, first and last timestamp; returns the busy times."""
        size = len(self.key_frames)  # the capacity: bincount gives that many
        self.key_frames += np.bincount(keys, minlength=size)
        self.key_bits += np.bincount(keys, weights=bits, minlength=size).astype(np.int64)
        self.t_min = min(self.t_min, float(ts.min()))
        self.t_max = max(self.t_max, float(ts.max()))
        if saving is None:
            u: np.ndarray = bits
        else:
            self.key_saving += np.bincount(keys, weights=saving, minlength=size)
            u = bits - saving
        self.timeline.add(ts, u, ~self.key_sim[keys] if self.any_sim else None)
        return u

    def add_late(self, ts: np.ndarray, keys: np.ndarray, bits: np.ndarray,
                 saving: np.ndarray | None) -> None:
        """Frames older than what was already accounted (see the module docstring)."""
        if len(ts):
            self._sums(ts, keys.astype(np.int64), bits.astype(np.int64), saving)
            self.late_frames += len(ts)

    def commit(self, ts: np.ndarray, keys: np.ndarray, bits: np.ndarray,
               saving: np.ndarray | None, final: bool) -> None:
        """Account frames in time order, none older than :attr:`frontier`; ``final``: no more
        frames follow, every window is complete."""
        if not len(ts) and not (final and self.tail_frames):
            return
        keys, bits = keys.astype(np.int64, copy=False), bits.astype(np.int64, copy=False)
        if len(ts):
            u = self._sums(ts, keys, bits, saving)
            self.frontier = max(self.frontier, float(ts[-1]))
        else:
            u = bits
        tail_ts, tail_keys, tail_u = self._tail
        if tail_u.dtype != u.dtype:
            tail_u, u = tail_u.astype(np.float64), u.astype(np.float64)
        block = Block(np.concatenate([tail_ts, ts]), np.concatenate([tail_u, u]),
                      len(tail_ts), self.windows, final)
        all_keys = np.concatenate([tail_keys, keys])
        self._account(block, all_keys)
        if final:
            self._tail = (np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=u.dtype))
            return
        longest = block.ends[self.windows.index(self.w_max)]
        cut = int(np.searchsorted(longest, block.n, side="left"))  # first incomplete window
        self._tail = (block.ts[cut:], all_keys[cut:], block.u[cut:])

    def _account(self, block: Block, keys: np.ndarray) -> None:
        gaps: list[np.ndarray] | None = [] if self.samples.enabled else None
        self.keys.update(block, keys, gaps_out=gaps)
        if gaps:
            self.samples.add(np.concatenate(gaps[0::2]), self.key_chan[np.concatenate(gaps[1::2])])
        chan = self.key_chan[keys]
        multi = np.flatnonzero(self.chan_multi[chan])
        if len(multi):
            self.chans.update(block, chan[multi], positions=multi)
        flat_peak(block, None, self.best[0], self.best_start[0])
        if not self.any_sim:
            self.best[1], self.best_start[1] = self.best[0], self.best_start[0]
            return
        sim = self.key_sim[keys]
        flat_peak(block, np.flatnonzero(~sim), self.best[1], self.best_start[1])
        flat_peak(block, np.flatnonzero(sim), self.best[2], self.best_start[2])

    def copy(self) -> StreamState:
        """An independent copy (a report finishes a copy; the original goes on)."""
        return copy.deepcopy(self)
