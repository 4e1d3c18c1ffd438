"""Running statistics of many groups at once (CAN IDs, channels), one block of frames at a time.

Why: a report per CAN ID must not cost a pass over all frames per ID (quadratic in distinct
IDs), nor keep every frame.  A block (frames in time order, the tail of the previous block
before it) is sorted by group once (:func:`sort_groups`); then every group's inter-arrival
times and sliding windows come out of a few array operations over the whole block, and go into
the running figures of the groups present, or of all groups at once with whole-array operations
when most are present (20,000 IDs of which a block holds nearly all: :mod:`~dphil.busload.runs`):

* inter-arrival times: consecutive frames of a group, the first one against the group's last
  timestamp of earlier blocks; count, sum, min, max and the sum of squared deviations are
  merged into the running figures (Chan et al.'s pairwise update), so the jitter is the
  standard deviation of all inter-arrival times without keeping them;
* peak windows [t_i, t_i + w) starting at each frame: the global search ``t_j < t_i + w``
  (exactly the comparison of a search over one group's timestamps) gives the rank ``r_i`` of
  the window's end in the block; a frame j of the same group is in the window iff its rank is
  below ``r_i``, found by one search over (group, rank) pairs.  Only windows that end inside
  the block are complete; the others are evaluated again with the next block (the same value:
  the maximum does not mind).
"""

from __future__ import annotations

import copy

import numpy as np

from dphil.busload.runs import Runs


class Block:
    """One block: timestamps in order, each frame's group, busy bit times, and where the frames
    not seen before start (those before are the previous block's tail, already counted)."""

    __slots__ = ("cuts", "ends", "fresh", "n", "ts", "u")

    def __init__(self, ts: np.ndarray, u: np.ndarray, fresh: int, windows: tuple[float, ...],
                 final: bool) -> None:
        self.ts, self.u, self.fresh, self.n = ts, u, fresh, len(ts)
        #: per window: rank of each window's end (first frame at or after t_i + w)
        self.ends = [np.searchsorted(ts, ts + w, side="left") for w in windows]
        #: per window: the windows that end inside the block are those of the frames before
        #: this one (the ends only grow; all of them in the last block)
        self.cuts = [self.n if final else int(np.searchsorted(e, self.n, side="left"))
                     for e in self.ends]


class GroupStats:
    """Inter-arrival figures and peak windows of groups 0..size-1 (grown as groups appear)."""

    def __init__(self, nwin: int) -> None:
        self.nwin = nwin
        self.size = 0  # groups so far (the arrays have room for more)
        self.last_ts = np.zeros(0)
        self.gap_n = np.zeros(0, dtype=np.int64)
        self.gap_sum = np.zeros(0)
        self.gap_m2 = np.zeros(0)
        self.gap_min = np.zeros(0)
        self.gap_max = np.zeros(0)
        self.peak = np.zeros((0, nwin))  # busiest window per group, in busy bit times

    def grow(self, size: int) -> None:
        """Make room for groups up to ``size`` - 1 (capacity doubles, or grows to a quarter
        more than asked for: amortised O(1))."""
        self.size = max(self.size, size)
        have = len(self.last_ts)
        if size <= have:
            return
        add = max(size + size // 4, 2 * have, 16) - have
        self.last_ts = np.concatenate([self.last_ts, np.full(add, np.nan)])
        self.gap_n = np.concatenate([self.gap_n, np.zeros(add, dtype=np.int64)])
        self.gap_sum = np.concatenate([self.gap_sum, np.zeros(add)])
        self.gap_m2 = np.concatenate([self.gap_m2, np.zeros(add)])
        self.gap_min = np.concatenate([self.gap_min, np.full(add, np.inf)])
        self.gap_max = np.concatenate([self.gap_max, np.full(add, -np.inf)])
        self.peak = np.concatenate([self.peak, np.zeros((add, self.nwin))])

    def copy_row(self, src: GroupStats, i: int, j: int) -> None:
        """Group ``j`` starts as ``src``'s group ``i`` (a channel that had one ID until now)."""
        for name in ("last_ts", "gap_n", "gap_sum", "gap_m2", "gap_min", "gap_max", "peak"):
            getattr(self, name)[j] = getattr(src, name)[i]

    def copy(self) -> GroupStats:
        """An independent copy (a report is computed on a copy, the meter goes on)."""
        return copy.deepcopy(self)

    # --- one block ------------------------------------------------------------------------

    def update(self, block: Block, groups: np.ndarray, positions: np.ndarray | None = None,
               gaps_out: list[np.ndarray] | None = None) -> None:
        """Account a block; ``groups`` is each frame's group (of the frames at ``positions``
        of the block, or all of them).  With ``gaps_out``, the new inter-arrival times and
        their groups are appended to it (for the report's histogram samples)."""
        if len(groups) == 0:
            return
        g, sub = sort_groups(groups)
        order = sub if positions is None else positions[sub]
        runs = Runs(g, self.size if g[-1] < self.size else None)  # one result per group
        self._gaps(block, order, g, runs, gaps_out)
        self._peaks(block, order, g, runs)

    def _gaps(self, block: Block, order: np.ndarray, g: np.ndarray, runs: Runs,
              gaps_out: list[np.ndarray] | None) -> None:
        t = block.ts[order]
        starts, present = runs.starts, runs.groups
        d = np.empty(len(t))
        np.subtract(t[1:], t[:-1], out=d[1:])
        d[starts] = t[starts] - self.last_ts[present]  # NaN where the group had no frame yet
        valid = (order >= block.fresh) & ~np.isnan(d)
        self.last_ts[present] = t[runs.lasts]
        bad = np.flatnonzero(~valid)  # few: the tail's frames, each group's first frame ever
        if len(bad) == len(d):
            return
        count = runs.count_except(bad)
        x = d.copy()  # d without the bad ones: the identity of each reduction in their place
        x[bad] = np.inf
        runs.lower(self.gap_min, x)
        x[bad] = -np.inf
        runs.raise_(self.gap_max, x)
        x[bad] = 0.0
        total = runs.sum(x)
        mean_b = np.divide(total, count, out=np.zeros(len(count)), where=count > 0)
        dev = runs.expand(mean_b)
        np.subtract(d, dev, out=dev)
        dev[bad] = 0.0
        m2_b = runs.sum(np.multiply(dev, dev, out=dev))
        self._merge(slice(0, runs.size) if runs.dense else present, count, total, mean_b, m2_b)
        if gaps_out is not None:
            gaps_out.append(d[valid])
            gaps_out.append(g[valid])

    def _merge(self, sel: slice | np.ndarray, count: np.ndarray, total: np.ndarray,
               mean_b: np.ndarray, m2_b: np.ndarray) -> None:
        """Chan et al.'s update of groups ``sel`` (all of them, or those present) with a block's
        figures; a group without an inter-arrival time in it (count 0) is left as it was (every
        term added is 0 for it)."""
        n_a = self.gap_n[sel]
        n = n_a + count
        mean_a = np.divide(self.gap_sum[sel], n_a, out=np.zeros(len(n_a)), where=n_a > 0)
        delta = np.subtract(mean_b, mean_a, out=mean_a)
        weight = np.divide(n_a * count, n, out=np.zeros(len(n)), where=n > 0)
        np.multiply(delta, delta, out=delta)
        np.multiply(delta, weight, out=delta)
        self.gap_m2[sel] += np.add(m2_b, delta, out=m2_b)
        self.gap_n[sel] = n
        self.gap_sum[sel] += total

    def _peaks(self, block: Block, order: np.ndarray, g: np.ndarray, runs: Runs) -> None:
        bits = block.n.bit_length()  # ranks 0 .. n fit below 1 << bits
        high = g.astype(np.int64, copy=False) << bits
        ranks = high | order  # sorted: by group, then by time
        cum = np.empty(len(order) + 1)  # float64: exact for bit counts (below 2**53)
        cum[0] = 0.0
        np.cumsum(block.u[order], out=cum[1:])
        for wi, (ends, cut) in enumerate(zip(block.ends, block.cuts, strict=True)):
            end = np.searchsorted(ranks, np.bitwise_or(high, ends[order]))
            window = cum[end]
            window -= cum[:-1]
            if cut < block.n:  # windows that end beyond the block count 0 (done again later)
                window[order >= cut] = 0.0
            runs.raise_(self.peak[:, wi], window)


def sort_groups(groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(``groups`` sorted, the stable order that sorts them; intp).  Where group numbers and
    positions fit in 32 bits together, by one sort of ``group << bits | position`` (about half
    the time of numpy's stable argsort of 16-bit keys, and no slower for 20,000 groups than
    for 16); else by that argsort (16-bit keys where they fit: a radix sort)."""
    n = len(groups)
    bits = max(n - 1, 1).bit_length()
    lo, hi = int(groups.min(initial=0)), int(groups.max(initial=0))
    if lo < 0 or (hi + 1) << bits > 1 << 32:
        narrow = groups.astype(np.uint16) if lo >= 0 and hi < 1 << 16 else groups
        sub = np.argsort(narrow, kind="stable")
        return groups[sub].astype(np.intp, copy=False), sub
    keys = groups.astype(np.uint32)
    keys <<= np.uint32(bits)
    keys |= np.arange(n, dtype=np.uint32)
    keys.sort()
    low = np.uint32((1 << bits) - 1)
    return (keys >> np.uint32(bits)).astype(np.intp), (keys & low).astype(np.intp)


def flat_peak(block: Block, positions: np.ndarray | None, best: np.ndarray,
              start: np.ndarray) -> None:
    """Peak windows of all frames of the block (or of those at ``positions``, a subset in time
    order): ``best`` and ``start`` (per window) are raised where a window beats them; the
    earliest window wins ties, as a search over all frames at once would give."""
    u = block.u if positions is None else block.u[positions]
    if len(u) == 0:
        return
    cum = np.concatenate(([0], np.cumsum(u)))
    for wi, (ends, cut) in enumerate(zip(block.ends, block.cuts, strict=True)):
        if positions is None:
            end = ends
        else:
            end = np.searchsorted(positions, ends[positions])
            cut = int(np.searchsorted(positions, cut))  # positions in time order
        window = cum[end] - cum[:-1]
        window[cut:] = -1  # windows that end beyond the block
        i = int(np.argmax(window))
        if window[i] > best[wi]:
            best[wi] = window[i]
            start[wi] = block.ts[i if positions is None else positions[i]]
