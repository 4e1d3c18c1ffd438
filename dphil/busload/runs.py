"""Sums, minima and maxima over the runs of a block sorted by group, the same numbers as
``np.add.reduceat`` and friends, fast when the runs are short.

Why: ``ufunc.reduceat`` costs some 15 to 30 ns per run besides its work per element; a block of
64k frames of 20,000 distinct IDs has 20,000 runs of about three frames, and the seven reductions
of each block then cost more than everything else the block needs.  With short runs (on average
fewer than :data:`SHORT_RUN` frames) every element is given a bin, its run's number or, when
most of the groups ``0 .. size - 1`` have a run (``size`` given: a dense block), its group
itself, so the results come out one per group, ready for whole-array updates and with no run
numbers to compute:

* a minimum or maximum goes through ``np.minimum.at`` / ``np.maximum.at`` (any order gives the
  same value); :meth:`Runs.lower` / :meth:`Runs.raise_` fold them into per-group arrays, in a
  dense block by one ``ufunc.at`` straight into the array;
* a float sum is rebuilt in numpy's own order: for a run ``x0 .. xk``, ``reduceat`` gives
  ``x0 + pairwise_sum(x1 .. xk)``, and numpy's pairwise sum of fewer than 8 values adds them one
  by one; ``bincount`` adds in array order, so over each run rotated to ``x1 .. xk, x0`` it gives
  ``(x1 + ... + xk) + x0``, the same double (addition commutes exactly) for runs of up to
  :data:`SEQUENTIAL_RUN` values; longer runs are summed by ``reduceat`` itself, just those;
* a count is each run's length less a ``bincount`` of the elements left out.

Long runs on average (few groups) keep ``reduceat``.  Either way the results are equal bit for
bit (``tests/busload/test_runs.py`` checks against ``reduceat``), with one exception that the
callers never meet: a sum of negative zeros only may come out as +0.0 (``bincount`` starts
from +0.0).  A group without a run in a dense block gets a count and a sum of 0, and the
identity of a minimum or maximum (+inf / -inf, or the integer type's extremes).
"""

from __future__ import annotations

import numpy as np

#: runs shorter than this on average take the ``bincount`` / ``ufunc.at`` path
SHORT_RUN = 8
#: numpy adds a run of up to this many values (the first plus fewer than 8) one by one
SEQUENTIAL_RUN = 8
#: short runs are binned by group (results one per group) when at least one group in this many
#: has a run
DENSE = 4


class Runs:
    """The runs of equal values of ``groups`` (sorted, or at least grouped); with ``size``
    (the groups are integers ``0 .. size - 1``) the results may be one per group instead of one
    per run: see :attr:`dense`."""

    __slots__ = ("_ids", "_long", "_rotated", "_spans", "dense", "groups", "lasts", "n", "size",
                 "starts")

    def __init__(self, groups: np.ndarray, size: int | None = None) -> None:
        self.n = n = len(groups)
        first = np.ones(n, dtype=bool)
        np.not_equal(groups[1:], groups[:-1], out=first[1:])
        self.starts = np.flatnonzero(first)
        self._spans = np.diff(np.append(self.starts, n))
        #: the position of the last element of each run
        self.lasts = self.starts + self._spans - 1
        #: the group of each run
        self.groups = groups[self.starts]
        #: results are one per group 0 .. size - 1 (else one per run)
        self.dense = False
        #: the number of results
        self.size = len(self.starts)
        self._ids: np.ndarray | None = None  # the bin of each element (short runs)
        self._long = np.zeros(0, dtype=np.intp)
        self._rotated: np.ndarray | None = None  # scratch of :meth:`sum`
        if len(self.starts) * SHORT_RUN > n:
            if size is not None and len(self.starts) * DENSE >= size:
                self.dense, self.size = True, size
                self._ids = groups.astype(np.intp, copy=False)
            else:
                ids = np.zeros(n, dtype=np.intp)  # the run of each element
                ids[self.starts[1:]] = 1
                self._ids = np.cumsum(ids, out=ids)
            self._long = np.flatnonzero(self._spans > SEQUENTIAL_RUN)

    def _bins(self, runs: np.ndarray) -> np.ndarray:
        """The result positions of some runs."""
        return self.groups[runs] if self.dense else runs

    def _per_bin(self, per_run: np.ndarray, fill: object = 0) -> np.ndarray:
        """Values of the runs at their result positions (``fill`` elsewhere)."""
        if not self.dense:
            return per_run
        out = np.full(self.size, fill, dtype=per_run.dtype)
        out[self.groups] = per_run
        return out

    def expand(self, values: np.ndarray) -> np.ndarray:
        """One value per result, repeated over the run's elements (``np.repeat``)."""
        if self._ids is None:
            return np.repeat(values, self._spans)
        return values[self._ids]

    def count_except(self, at: np.ndarray) -> np.ndarray:
        """Elements per run not at the positions ``at`` (distinct; int64)."""
        spans = self._per_bin(self._spans)
        if self._ids is not None:
            return spans - np.bincount(self._ids[at], minlength=self.size)
        runs = np.searchsorted(self.starts, at, side="right") - 1
        return spans - np.bincount(runs, minlength=self.size)

    def sum(self, x: np.ndarray) -> np.ndarray:
        """``np.add.reduceat(x, starts)`` of float64 ``x``, the same doubles."""
        if self._ids is None:
            return np.add.reduceat(x, self.starts)
        if self._rotated is None:
            self._rotated = np.empty(self.n)
        rotated = self._rotated  # each run's second element first, its first last
        rotated[:-1] = x[1:]
        rotated[self.lasts] = x[self.starts]
        out = np.bincount(self._ids, weights=rotated, minlength=self.size)
        if len(self._long):
            lo = self.starts[self._long]
            bounds = np.empty(2 * len(lo), dtype=np.intp)
            bounds[0::2] = lo
            bounds[1::2] = lo + self._spans[self._long]
            if bounds[-1] == self.n:  # the last run: reduceat runs it to the end itself
                bounds = bounds[:-1]
            out[self._bins(self._long)] = np.add.reduceat(x, bounds)[0::2]
        return out

    def min(self, x: np.ndarray) -> np.ndarray:
        """``np.minimum.reduceat(x, starts)``."""
        if self._ids is None:
            return np.minimum.reduceat(x, self.starts)
        out = self._start_values(x, _extreme(x.dtype, high=True))
        np.minimum.at(out, self._ids, x)
        return out

    def max(self, x: np.ndarray) -> np.ndarray:
        """``np.maximum.reduceat(x, starts)``."""
        if self._ids is None:
            return np.maximum.reduceat(x, self.starts)
        out = self._start_values(x, _extreme(x.dtype, high=False))
        np.maximum.at(out, self._ids, x)
        return out

    def lower(self, target: np.ndarray, x: np.ndarray) -> None:
        """``target[group] = min(target[group], min of x over the group's run)`` for the groups
        of the runs (``target``: one value per group, of x's dtype)."""
        if self.dense and self._ids is not None:
            np.minimum.at(target, self._ids, x.astype(target.dtype, copy=False))
        else:
            target[self.groups] = np.minimum(target[self.groups], self.min(x))

    def raise_(self, target: np.ndarray, x: np.ndarray) -> None:
        """``target[group] = max(target[group], max of x over the group's run)`` (as
        :meth:`lower`)."""
        if self.dense and self._ids is not None:  # one dtype: numpy's fast path of ufunc.at
            np.maximum.at(target, self._ids, x.astype(target.dtype, copy=False))
        else:
            target[self.groups] = np.maximum(target[self.groups], self.max(x))

    def _start_values(self, x: np.ndarray, fill: object) -> np.ndarray:
        """A new array of the first value of each run at its result position."""
        if not self.dense:
            return x[self.starts]  # a copy (fancy indexing)
        return np.full(self.size, fill, dtype=x.dtype)


def _extreme(dtype: np.dtype, high: bool) -> object:
    """The identity of a minimum (``high``) or maximum over values of ``dtype``."""
    if np.issubdtype(dtype, np.integer):
        info = np.iinfo(dtype)
        return info.max if high else info.min
    return np.inf if high else -np.inf
