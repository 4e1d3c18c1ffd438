"""CAN IDs -> dense indices in order of first appearance, with their DBC names and channels.

Why: the running statistics are arrays indexed by ID; a chunk of 64k frames must be mapped to
indices without a Python loop over its frames (11-bit IDs through a 2048-entry table, 29-bit
IDs through :class:`~dphil.busload.keytable.KeyTable`), and a new ID must be registered once,
in the order it first appears, because the report lists a channel's IDs in that order.

The registry keeps its IDs as columns (key values, raw names, message names, channel names,
sim-only flags: one list each), not one object per ID, and registers a batch of new IDs that
each start a channel of their own (every ID without a DBC entry) with a few list and array
operations: a log of 20,000 distinct IDs costs milliseconds here, not a Python loop per ID.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dphil.busload.keytable import KeyTable
from dphil.busload.names import Names, raw_name, raw_names

_STD_IDS = 0x800
_FEW = 16  # fewer new keys than this are named one by one

#: called with (channel, simulation only, the channel's first key or None) of each new key
#: (the first two as lists or numpy arrays)
OnNewKeys = Callable[[list[int] | np.ndarray, list[bool] | np.ndarray, list[int | None]], None]


class KeyRegistry:
    """Key values ``arbitration_id | extended << 31`` -> indices 0, 1, ... as first seen."""

    def __init__(self, names: Names, on_new: OnNewKeys) -> None:
        self.names = names
        self.on_new = on_new
        self.values: list[int] = []
        #: per key, in index order: its raw name (0x123), message name, channel name, sim-only
        self.id_hex: list[str] = []
        self.name: list[str] = []
        self.channel: list[str] = []
        self.sim: list[bool] = []
        #: per channel, in channel order: its first key (its other keys: :meth:`members`)
        self.channel_first: list[int] = []
        self._more: dict[int, list[int]] = {}  # channel -> all its keys, if more than one
        self._numbers: dict[str, int] = {}  # channel name -> channel (of the first _numbered)
        self._numbered = 0
        self._index: dict[int, int] = {}  # key value -> index (of the first _indexed keys)
        self._indexed = 0
        self._array = np.zeros(0, dtype=np.int64)  # the values (a prefix), capacity doubling
        self._in_array = 0
        self._table = KeyTable()
        self._std = np.full(_STD_IDS, -1, dtype=np.int64)  # 11-bit ID -> index

    # --- the columns ------------------------------------------------------------------------

    @property
    def index(self) -> dict[int, int]:
        """Key value -> index (brought up to date when asked: the chunk path never needs it)."""
        if self._indexed != len(self.values):
            new = self.values[self._indexed :]
            self._index.update(zip(new, range(self._indexed, len(self.values)), strict=True))
            self._indexed = len(self.values)
        return self._index

    @property
    def channel_numbers(self) -> dict[str, int]:
        """Channel name -> channel number (brought up to date when asked)."""
        if self._numbered != len(self.channel_first):
            names = [self.channel[k] for k in self.channel_first[self._numbered :]]
            self._numbers.update(zip(names, range(self._numbered, len(self.channel_first)),
                                     strict=True))
            self._numbered = len(self.channel_first)
        return self._numbers

    def channel_of(self, name: str) -> int | None:
        """The number of the channel called ``name``, None if there is none."""
        if not self.names.infos and not name.startswith("0x"):
            return None  # without a DBC every channel is named after its one ID
        return self.channel_numbers.get(name)

    def members(self, channel: int) -> list[int]:
        """The keys of a channel, in first-seen order."""
        return self._more.get(channel) or [self.channel_first[channel]]

    @property
    def channel_keys(self) -> list[list[int]]:
        """Per channel, its keys in first-seen order."""
        return [self.members(c) for c in range(len(self.channel_first))]

    def array(self) -> np.ndarray:
        """The key values in index order (int64; a view, do not modify)."""
        n, have = len(self.values), self._in_array
        if n != have:
            if n > len(self._array):
                grown = np.zeros(max(n, 2 * len(self._array), 16), dtype=np.int64)
                grown[:have] = self._array[:have]
                self._array = grown
            self._array[have:n] = self.values[have:]
            self._in_array = n
        return self._array[:n]

    def values_of(self, indices: np.ndarray) -> np.ndarray:
        """Key values of indices."""
        return self.array()[indices]

    # --- registering ------------------------------------------------------------------------

    def one(self, key: int) -> int:
        """The index of one key value (registered if new)."""
        index = self.index
        idx = index.get(key)
        if idx is None:
            idx = index[key] = self.register([key])
            self._indexed = len(self.values)
        return idx

    def register(self, keys: list[int], array: np.ndarray | None = None) -> int:
        """Register new key values (in this order; ``array``: the same as an int64 array, if
        the caller has it); returns the index of the first.

        Each key's channel is its DBC channel, or its raw name; a channel is numbered when its
        first key comes.
        """
        first = len(self.values)
        if len(keys) < _FEW:
            hexes = [raw_name(key & 0x7FFFFFFF, bool(key >> 31)) for key in keys]
        else:
            array = np.array(keys, dtype=np.int64) if array is None else array
            hexes = raw_names(array)
        sims: list[bool] | np.ndarray
        if self.names.infos:
            get = self.names.infos.get
            found = [get((key & 0x7FFFFFFF, bool(key >> 31))) for key in keys]
            names = [h if f is None else f.name for h, f in zip(hexes, found, strict=True)]
            chans = [h if f is None else f.channel for h, f in zip(hexes, found, strict=True)]
            sims = [False if f is None else f.sim_only for f in found]
        else:
            names, chans, sims = hexes, hexes, np.zeros(len(keys), dtype=bool)
        self.values += keys
        self.id_hex += hexes
        self.name += names
        self.sim += sims if isinstance(sims, list) else [False] * len(keys)
        numbers, firsts = self._channels(chans, first)
        self.channel += chans
        if array is None:
            for key, idx in zip(keys, range(first, first + len(keys)), strict=True):
                if key < _STD_IDS:
                    self._std[key] = idx
        else:
            std = array < _STD_IDS
            self._std[array[std]] = np.arange(first, first + len(keys))[std]
        self.on_new(numbers, sims, firsts)
        return first

    def _channels(self, chans: list[str], first: int) -> tuple[list[int] | np.ndarray,
                                                             list[int | None]]:
        """The channels of new keys ``first``, ``first`` + 1, ... with channel names ``chans``:
        (channel of each, the channel's first key before it or None)."""
        # without a DBC every channel name is a raw name, and the keys are new: all distinct
        c0 = len(self.channel_first)
        if not self.names.infos or (len(set(chans)) == len(chans)
                                    and self.channel_numbers.keys().isdisjoint(chans)):
            self.channel_first += range(first, first + len(chans))  # one new channel each
            return np.arange(c0, c0 + len(chans)), [None] * len(chans)
        numbers: list[int] = []
        firsts: list[int | None] = []
        known = self.channel_numbers
        for idx, chan_name in enumerate(chans, first):
            chan = known.get(chan_name)
            if chan is None:
                chan = known[chan_name] = len(self.channel_first)
                self._numbered += 1
                self.channel_first.append(idx)
                firsts.append(None)
            else:
                firsts.append(self.channel_first[chan])
                self._more.setdefault(chan, [self.channel_first[chan]]).append(idx)
            numbers.append(chan)
        return numbers, firsts

    # --- chunks -----------------------------------------------------------------------------

    def lookup(self, values: np.ndarray) -> np.ndarray:
        """Indices of key values (int64; new ones registered in order of first appearance)."""
        if not len(values):
            return np.zeros(0, dtype=np.int64)
        if int(values.max()) < _STD_IDS:  # 11-bit IDs only: a table
            index = self._std[values]
            new = np.flatnonzero(index < 0)
            if len(new):
                index[new] = self._register_new(values[new])
            return index
        table = self._table
        table.sync(self.array())
        index, miss = table.find(values)
        if len(miss):  # new keys, numbered in the order they first appear
            index[miss] = self._register_new(values[miss])
        return index

    def _register_new(self, values: np.ndarray) -> np.ndarray:
        """Register the distinct key values of ``values`` (none known yet) in order of first
        appearance; returns the index of each value."""
        uniq, inverse = np.unique(values, return_inverse=True)
        first = np.full(len(uniq), len(values))  # the first position of each
        np.minimum.at(first, inverse, np.arange(len(values)))
        order = np.argsort(first)
        ordered = uniq[order]
        base = self.register(ordered.tolist(), ordered)
        rank = np.empty(len(uniq), dtype=np.int64)
        rank[order] = np.arange(base, base + len(uniq))
        return rank[inverse]
