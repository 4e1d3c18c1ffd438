"""Sums, minima and maxima over the runs of a block sorted by group, the same numbers as
``np.add.reduceat`` and friends, fast when the runs are short.

Why: ``ufunc.reduceat`` costs some 15 to 30 ns per run besides its work per element; a block of
64k frames of 20,000 distinct IDs has 20,000 runs of about three frames, and the seven reductions
of each block then cost more than everything else the block needs.  With short runs (on average
fewer than :data:`SHORT_RUN` frames):

* a minimum or maximum goes through ``np.minimum.at`` / ``np.maximum.at`` (any order gives the
  same value);
* a float sum is rebuilt in numpy's own order: for a run ``x0 .. xk``, ``reduceat`` gives
  ``x0 + pairwise_sum(x1 .. xk)``, and numpy's pairwise sum of fewer than 8 values adds them one
  by one; ``bincount`` adds in array order, so over each run rotated to ``x1 .. xk, x0`` it gives
  ``(x1 + ... + xk) + x0``, the same double (addition commutes exactly) for runs of up to
  :data:`SEQUENTIAL_RUN` values; longer runs are summed by ``reduceat`` itself, just those;
* a count is each run's length less a ``bincount`` of the elements left out.

Long runs on average (few groups) keep ``reduceat``.  Either way the results are equal bit for
bit (``tests/busload/test_runs.py`` checks against ``reduceat``), with one exception that the
callers never meet: a sum of negative zeros only may come out as +0.0 (``bincount`` starts
from +0.0).
"""

from __future__ import annotations

import numpy as np

#: runs shorter than this on average take the ``bincount`` / ``ufunc.at`` path
SHORT_RUN = 8
#: numpy adds a run of up to this many values (the first plus fewer than 8) one by one
SEQUENTIAL_RUN = 8


class Runs:
    """The runs of equal values of ``groups`` (sorted, or at least grouped)."""

    __slots__ = ("_ids", "_long", "_rotate", "_spans", "lasts", "n", "starts")

    def __init__(self, groups: np.ndarray) -> None:
        self.n = n = len(groups)
        first = np.ones(n, dtype=bool)
        np.not_equal(groups[1:], groups[:-1], out=first[1:])
        self.starts = np.flatnonzero(first)
        self._spans = np.diff(np.append(self.starts, n))
        #: the position of the last element of each run
        self.lasts = self.starts + self._spans - 1
        self._ids: np.ndarray | None = None
        self._rotate = self._long = np.zeros(0, dtype=np.intp)
        if len(self.starts) * SHORT_RUN > n:
            ids = np.zeros(n, dtype=np.intp)  # the run of each element
            ids[self.starts[1:]] = 1
            self._ids = np.cumsum(ids, out=ids)
            rotate = np.arange(1, n + 1)  # each run's second element first, its first last
            rotate[self.lasts] = self.starts
            self._rotate = rotate
            self._long = np.flatnonzero(self._spans > SEQUENTIAL_RUN)

    def expand(self, values: np.ndarray) -> np.ndarray:
        """One value per run, repeated over the run's elements (``np.repeat``)."""
        if self._ids is None:
            return np.repeat(values, self._spans)
        return values[self._ids]

    def count_except(self, at: np.ndarray) -> np.ndarray:
        """Elements per run not at the positions ``at`` (distinct; int64)."""
        runs = self._ids[at] if self._ids is not None else (
            np.searchsorted(self.starts, at, side="right") - 1)
        return self._spans - np.bincount(runs, minlength=len(self.starts))

    def sum(self, x: np.ndarray) -> np.ndarray:
        """``np.add.reduceat(x, starts)`` of float64 ``x``, the same doubles."""
        if self._ids is None:
            return np.add.reduceat(x, self.starts)
        out = np.bincount(self._ids, weights=x[self._rotate], minlength=len(self.starts))
        if len(self._long):
            lo = self.starts[self._long]
            bounds = np.empty(2 * len(lo), dtype=np.intp)
            bounds[0::2] = lo
            bounds[1::2] = lo + self._spans[self._long]
            if bounds[-1] == self.n:  # the last run: reduceat runs it to the end itself
                bounds = bounds[:-1]
            out[self._long] = np.add.reduceat(x, bounds)[0::2]
        return out

    def min(self, x: np.ndarray) -> np.ndarray:
        """``np.minimum.reduceat(x, starts)``."""
        if self._ids is None:
            return np.minimum.reduceat(x, self.starts)
        out = x[self.starts]  # a copy (fancy indexing)
        np.minimum.at(out, self._ids, x)
        return out

    def max(self, x: np.ndarray) -> np.ndarray:
        """``np.maximum.reduceat(x, starts)``."""
        if self._ids is None:
            return np.maximum.reduceat(x, self.starts)
        out = x[self.starts]
        np.maximum.at(out, self._ids, x)
        return out
