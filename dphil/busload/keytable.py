"""Key values -> indices for whole chunks at once: a hash table, and the sorted keys behind it.

Why: a 64k-frame chunk of 29-bit IDs must be mapped to ID indices with a few array operations,
whether the log has 16 IDs or 20,000.  The table holds indices only (16-bit while there are
fewer than 65,535 keys), and the key values of the indices are a separate array (32-bit), so
that a lookup touches little memory: some 330 kB for 20,000 keys, where entries of key and
index together took 1 MB, which the rest of a chunk's work pushes out of the CPU caches between
chunks.  A key goes into its slot, or where that is taken into the neighbouring one
(``slot ^ 1``), or, rarely, only into the sorted keys, which every lookup the table cannot
answer falls back to.  New keys are added to the table and merged into the sorted keys as they
come; the table is built again only when it grows (4 to 8 slots per key), so a log whose IDs
trickle in costs no rebuild per chunk.
"""

from __future__ import annotations

import os

import numpy as np

#: The hash multiplier: 64 random bits, odd, drawn once per process, so that no log can be
#: written whose IDs all collide (that would only slow the lookup onto the sorted fallback,
#: never change a result).
_GOLDEN = np.uint64(int.from_bytes(os.urandom(8), "little") | 1)
_MIN_BITS = 8
#: key values are below 2**32 (at most 0x9FFFFFFF): this one is no key's
_NO_KEY = 0xFFFFFFFF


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
        self._table = np.full(1 << _MIN_BITS, np.iinfo(np.uint16).max, dtype=np.uint16)
        self._keys = np.full(1, _NO_KEY, dtype=np.uint32)  # per index, and one past: no key
        self._known = np.zeros(0, dtype=np.int64)  # sorted key values ...
        self._index = np.zeros(0, dtype=np.int64)  # ... and their indices

    def sync(self, values: np.ndarray) -> None:
        """Take in the keys of ``values`` (all key values in index order) beyond :attr:`size`."""
        if len(values) == self.size:
            return
        bits = _bits(len(values))
        if bits != self._bits:  # grown: a new table, every key placed again
            self._bits, self.size = bits, 0
            # below 2**(bits - 2) keys until the next rebuild: 16-bit indices up to 18 bits
            dtype = np.uint16 if bits <= 18 else np.uint32
            self._table = np.full(1 << bits, np.iinfo(dtype).max, dtype=dtype)
            self._known = np.zeros(0, dtype=np.int64)
            self._index = np.zeros(0, dtype=np.int64)
        keys = np.full(len(values) + 1, _NO_KEY, dtype=np.uint32)
        keys[: len(values)] = values
        self._keys = keys
        new = values[self.size :]
        idx = np.arange(self.size, len(values), dtype=np.int64)
        left = self._place(new.astype(np.uint64), idx)
        if len(left):  # only the sorted keys know these
            order = np.argsort(new[left])
            at = np.searchsorted(self._known, new[left][order])
            self._known = np.insert(self._known, at, new[left][order])
            self._index = np.insert(self._index, at, idx[left][order])
        self.size = len(values)

    def _place(self, keys: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """New keys into free slots: their own, else the neighbouring one (one key a slot);
        returns the positions of the keys placed in neither."""
        slot = _slots(keys, 64 - self._bits)
        table, empty = self._table, np.iinfo(self._table.dtype).max
        todo = np.arange(len(keys))
        for flip in (0, 1):
            where = slot[todo] ^ flip
            free = np.flatnonzero(table[where] == empty)
            table[where[free]] = idx[todo[free]]  # keys that want one slot: the last one wins
            took = free[table[where[free]] == idx[todo[free]]]
            left = np.ones(len(todo), dtype=bool)
            left[took] = False
            todo = todo[left]
        return todo

    def find(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(index of each key value, positions of the values not known): int64 indices (those
        at the unknown positions are meaningless)."""
        if not self.size:
            return np.zeros(len(values), dtype=np.int64), np.arange(len(values))
        slot = _slots(values.astype(np.uint64), 64 - self._bits)
        index = self._indices(slot)
        v32 = values.astype(np.uint32)
        miss = np.flatnonzero(self._keys.take(index) != v32)
        if len(miss):  # the neighbouring slot
            other = self._indices(slot[miss] ^ 1)
            hit = self._keys.take(other) == v32[miss]
            index[miss[hit]] = other[hit]
            miss = miss[~hit]
        if len(miss) and len(self._known):  # the sorted keys
            want = values[miss]
            pos = np.minimum(np.searchsorted(self._known, want), len(self._known) - 1)
            hit = self._known[pos] == want
            index[miss[hit]] = self._index[pos[hit]]
            miss = miss[~hit]
        return index, miss

    def _indices(self, slots: np.ndarray) -> np.ndarray:
        """The indices in some slots (int64; :attr:`size` for an empty slot: no key's)."""
        index = self._table.take(slots).astype(np.int64)
        return np.minimum(index, self.size, out=index)
