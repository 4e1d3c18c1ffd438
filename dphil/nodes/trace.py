"""Trace rows of a node collected cheaply and written to its trace arrays in blocks: writing a
row into numpy arrays costs about a microsecond per array and step, appending a tuple to a list
a tenth of that (issue 12 item 2)."""

from __future__ import annotations

from itertools import chain

import numpy as np

__all__ = ["TraceRows"]


class TraceRows:
    """A node's trace rows collected as flat tuples of floats and written to the trace arrays
    a block at a time (a few numpy calls per block instead of one per column and step).

    ``add(k, row)`` takes step k's values of every array in order, flattened, for
    consecutive steps (flush before a gap).  With ``lagged``, a row ends with that array's
    values for the step before (known a step late); the first row's are kept only if
    ``lag_valid``."""

    def __init__(self, arrays: list[np.ndarray], lagged: np.ndarray | None = None,
                 block: int = 128) -> None:
        self.arrays = arrays
        self.lagged = lagged
        self.block = block
        widths = [a.shape[1] if a.ndim > 1 else 1 for a in arrays]
        if lagged is not None:
            widths.append(lagged.shape[1] if lagged.ndim > 1 else 1)
        self.width = sum(widths)
        self.cols = [(sum(widths[:i]), sum(widths[:i + 1])) for i in range(len(widths))]
        self.rows: list[tuple[float, ...]] = []
        self.k0 = 0
        self.lag_valid = False

    def add(self, k: int, row: tuple[float, ...], lag_valid: bool = False) -> None:
        """The row of step ``k`` (the step after the last row added since the last flush)."""
        if not self.rows:
            self.k0 = k
            self.lag_valid = lag_valid
        self.rows.append(row)

    def put(self, k: int, row: tuple[float, ...]) -> None:
        """:meth:`add` the row of step ``k``, first writing what was collected if the block is
        full or ``k`` does not follow the last row (a gap)."""
        rows = self.rows
        if len(rows) >= self.block or (rows and k != self.k0 + len(rows)):
            self.flush()
        self.add(k, row)

    def flush(self) -> None:
        """Write the collected rows into the arrays."""
        rows = self.rows
        if not rows:
            return
        m = len(rows)
        k0, k1 = self.k0, self.k0 + m
        block = np.fromiter(chain.from_iterable(rows), float, m * self.width).reshape(m, -1)
        for arr, (a, b) in zip(self.arrays, self.cols):
            arr[k0:k1] = block[:, a:b] if arr.ndim > 1 else block[:, a]
        if self.lagged is not None:
            a, b = self.cols[-1]
            first = 0 if self.lag_valid else 1
            if m > first:
                self.lagged[k0 - 1 + first:k1 - 1] = block[first:, a:b] \
                    if self.lagged.ndim > 1 else block[first:, a]
        self.rows = []
