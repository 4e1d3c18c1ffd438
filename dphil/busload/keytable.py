"""Key values -> indices for whole chunks at once: a hash table, and the sorted keys behind it.

Why: a 64k-frame chunk of 29-bit IDs must be mapped to ID indices with a few array operations,
whether the log has 16 IDs or 20,000.  Each entry of the table is ``key << 32 | index`` (key
values are below 2**32), so one gather per frame finds both; a key goes into its slot, or
where that is taken into the neighbouring one (``slot ^ 1``), or, rarely, only into the sorted
keys, which every lookup the table cannot answer falls back to.  New keys are added to the
table and merged into the sorted keys as they come; the table is built again only when it grows
(4 to 8 slots per key), so a log whose IDs trickle in costs no rebuild per chunk.
"""

from __future__ import annotations

import os

import numpy as np

#: The hash multiplier: 64 random bits, odd, drawn once per process, so that no log can be
#: written whose IDs all collide (that would only slow the lookup onto the sorted fallback,
#: never change a result).
_GOLDEN = np.uint64(int.from_bytes(os.urandom(8), "little") | 1)
_LOW = np.uint64(0xFFFFFFFF)
_SHIFT = np.uint64(32)
_EMPTY = np.uint64(0xFFFFFFFFFFFFFFFF)  # key part 0xFFFFFFFF: no key value (at most 0x9FFFFFFF)
_MIN_BITS = 8


def _slots(values: np.ndarray, shift: int) -> np.ndarray:
    """Hash table slots of key values (uint64): multiplicative hashing, the top bits of
    value x an odd multiplier (wrapping modulo 2**64)."""
    return ((values * _GOLDEN) >> np.uint64(shift)).astype(np.intp)


def _bits(keys: int) -> int:
    return max(_MIN_BITS, (4 * keys).bit_length())


class KeyTable:
    """The first :attr:`size` key values of a registry (index ``i`` for the ``i``-th)."""

    def __init__(self) -> None:
        self.size = 0
        self._bits = _MIN_BITS
        self._table = np.full(1 << _MIN_BITS, _EMPTY, dtype=np.uint64)
        self._known = np.zeros(0, dtype=np.int64)  # sorted key values ...
        self._index = np.zeros(0, dtype=np.int64)  # ... and their indices

    def sync(self, values: np.ndarray) -> None:
        """Take in the keys of ``values`` (all key values in index order) beyond :attr:`size`."""
        if len(values) == self.size:
            return
        bits = _bits(len(values))
        if bits != self._bits:  # grown: a new table, every key placed again
            self._bits, self.size = bits, 0
            self._table = np.full(1 << bits, _EMPTY, dtype=np.uint64)
            self._known = np.zeros(0, dtype=np.int64)
            self._index = np.zeros(0, dtype=np.int64)
        new = values[self.size :]
        idx = np.arange(self.size, len(values), dtype=np.int64)
        self._place(new.astype(np.uint64), idx)
        order = np.argsort(new, kind="stable")
        at = np.searchsorted(self._known, new[order])
        self._known = np.insert(self._known, at, new[order])
        self._index = np.insert(self._index, at, idx[order])
        self.size = len(values)

    def _place(self, keys: np.ndarray, idx: np.ndarray) -> None:
        """New keys into free slots: their own, else the neighbouring one (one key a slot)."""
        entries = (keys << _SHIFT) | idx.astype(np.uint64)
        slot = _slots(keys, 64 - self._bits)
        todo = np.arange(len(keys))
        for flip in (0, 1):
            where = slot[todo] ^ flip
            free = np.flatnonzero(self._table[where] == _EMPTY)
            took = free[np.unique(where[free], return_index=True)[1]]  # one key per slot
            self._table[where[took]] = entries[todo[took]]
            left = np.ones(len(todo), dtype=bool)
            left[took] = False
            todo = todo[left]

    def find(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(index of each key value, positions of the values not known): int64 indices (those
        at the unknown positions are meaningless)."""
        if not self.size:
            return np.zeros(len(values), dtype=np.int64), np.arange(len(values))
        v = values.astype(np.uint64)
        slot = _slots(v, 64 - self._bits)
        entry = self._table[slot]
        index = (entry & _LOW).astype(np.int64)
        miss = np.flatnonzero((entry >> _SHIFT) != v)
        if len(miss):  # the neighbouring slot
            entry = self._table[slot[miss] ^ 1]
            hit = (entry >> _SHIFT) == v[miss]
            index[miss[hit]] = (entry[hit] & _LOW).astype(np.int64)
            miss = miss[~hit]
        if len(miss) and len(self._known):  # the sorted keys
            want = values[miss]
            pos = np.minimum(np.searchsorted(self._known, want), len(self._known) - 1)
            hit = self._known[pos] == want
            index[miss[hit]] = self._index[pos[hit]]
            miss = miss[~hit]
        return index, miss
