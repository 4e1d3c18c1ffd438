"""The ID registry: indices in order of first appearance whatever the path (chunks through the
hash table, one at a time), channels as the DBC says, and report rows built a column at a time
that say what the row-at-a-time rules say (order, channels, command-channel figures)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.busload.keys import KeyRegistry
from dphil.busload.keytable import KeyTable, _slots
from dphil.busload.meter import BusLoadMeter, IdInfo, Names, raw_name
from dphil.busload.names import raw_names
from tests.support.examples import examples


def _registry(names: Names | None = None) -> tuple[KeyRegistry, list[tuple[list[int], ...]]]:
    calls: list[tuple[list[int], ...]] = []
    return KeyRegistry(names or Names(), lambda *a: calls.append(a)), calls


def _first_seen(values: list[int]) -> dict[int, int]:
    return {v: i for i, v in enumerate(dict.fromkeys(values))}


@settings(max_examples=examples(60), deadline=None)
@given(seed=st.integers(0, 2**32 - 1), ids=st.integers(1, 3000), chunks=st.integers(1, 12),
       std=st.floats(0, 1))
def test_chunks_and_single_keys_number_ids_as_first_seen(
        seed: int, ids: int, chunks: int, std: float) -> None:
    rng = np.random.default_rng(seed)
    pool = rng.choice(1 << 29, ids, replace=False) | (1 << 31)
    small = rng.random(ids) < std
    pool[small] = rng.integers(0, 0x800, int(small.sum()))
    pool = np.unique(pool)
    values = pool[rng.integers(0, len(pool), 5000)]
    reg, _ = _registry()
    got = [reg.lookup(part) for part in np.array_split(values, chunks)]
    want = _first_seen(values.tolist())
    assert np.concatenate(got).tolist() == [want[v] for v in values.tolist()]
    assert reg.values == list(want)
    assert reg.values_of(np.arange(len(want))).tolist() == list(want)
    assert [reg.one(int(v)) for v in values[:50]] == [want[v] for v in values[:50].tolist()]
    assert reg.index == want


def test_keys_that_share_hash_slots_are_found() -> None:
    """Keys that all want one slot (and its neighbour): two in the table, the rest in the
    sorted keys; every one found, new ones still registered in order."""
    shift = 64 - 8  # the smallest table (256 slots) holds up to 63 keys
    cand = np.arange(1 << 31, (1 << 31) + 200_000, dtype=np.int64)
    same = cand[_slots(cand.astype(np.uint64), shift) == 17][:40]
    assert len(same) == 40
    reg, _ = _registry()
    order = np.random.default_rng(3).permutation(same)
    assert reg.lookup(np.repeat(order, 3)).tolist() == np.repeat(np.arange(40), 3).tolist()
    assert reg.lookup(order[::-1]).tolist() == list(range(39, -1, -1))
    table = KeyTable()
    table.sync(same)
    index, miss = table.find(np.concatenate([same, [123456789]]))
    assert index[:40].tolist() == list(range(40)) and miss.tolist() == [40]


def test_raw_names_equal_raw_name() -> None:
    rng = np.random.default_rng(5)
    keys = np.concatenate([rng.integers(0, 0x800, 300),
                           rng.integers(0, 1 << 29, 300) | (1 << 31), [0, 0x7FF, 1 << 31]])
    for some in (keys, keys[:300], keys[300:603], keys[-1:]):  # mixed, 11-bit, 29-bit only
        want = [raw_name(int(k) & 0x7FFFFFFF, bool(int(k) >> 31)) for k in some]
        assert raw_names(some) == want
    assert raw_names(np.zeros(0, dtype=np.int64)) == []


NAMES = Names({
    (0x101, False): IdInfo("cmd1", "p1"),
    (0x102, False): IdInfo("cmd1b", "p1"),  # a second ID of the command channel p1
    (0x181, False): IdInfo("pos", "pos", sim_only=True),
    (0x123, True): IdInfo("ext123", "0x123"),  # shares a channel with the unknown 11-bit 0x123
    (0x7FF, False): IdInfo("last", "0x00000010", sim_only=True),  # ... and with 0x10 (29-bit)
})


def test_channels_with_a_dbc_join_ids_by_channel_name() -> None:
    reg, calls = _registry(NAMES)
    keys = [0x181, 0x123, 0x101, 0x10 | 1 << 31, 0x123 | 1 << 31, 0x102, 0x7FF, 0x555]
    reg.register(keys[:3])
    reg.register(keys[3:])
    assert reg.channel == ["pos", "0x123", "p1", "0x00000010", "0x123", "p1", "0x00000010",
                           "0x555"]
    assert reg.name[4] == "ext123" and reg.name[7] == "0x555" and reg.sim[6]
    assert reg.channel_keys == [[0], [1, 4], [2, 5], [3, 6], [7]]
    assert reg.channel_of("p1") == 2 and reg.channel_of("p2") is None
    numbers = [c for call in calls for c in call[0]]
    firsts = [f for call in calls for f in call[2]]
    assert numbers == [0, 1, 2, 3, 1, 2, 3, 4]
    assert firsts == [None, None, None, None, 1, 2, 3, None]


def test_report_rows_follow_the_rules() -> None:
    """ID rows by (extended, ID); channel rows by lowest ID (ties: first seen); a channel's IDs
    in first-seen order; TC and TTI for the command channels; sim-only only if all are."""
    meter = BusLoadMeter(names=NAMES)
    keys = [(0x555, False), (0x181, False), (0x123, False), (0x102, False), (0x10, True),
            (0x123, True), (0x101, False), (0x7FF, False), (0x0FF, True)]
    for k in range(200):
        arb, ext = keys[k % len(keys)] if k < 150 else keys[(k * 7) % len(keys)]
        meter.add_classical(k * 0.001, arb, ext, False, 2, b"\x01\x02")
    data = meter.report().data
    assert [(r["extended"], r["arbitration_id"]) for r in data["ids"]] == sorted(
        (ext, arb) for arb, ext in keys)
    chans = [(c["channel"], c["ids"]) for c in data["channels"]]
    assert chans == [("0x00000010", [0x10, 0x7FF]), ("0x000000FF", [0xFF]),
                     ("p1", [0x102, 0x101]), ("0x123", [0x123, 0x123]), ("pos", [0x181]),
                     ("0x555", [0x555])]
    by_name = {c["channel"]: c for c in data["channels"]}
    assert by_name["p1"]["TC"] == by_name["p1"]["frames"] and "TC" not in by_name["pos"]
    assert by_name["pos"]["sim_only"] and not by_name["0x00000010"]["sim_only"]
    rows = {(r["extended"], r["arbitration_id"]): r for r in data["ids"]}
    assert rows[(False, 0x101)]["TC"] == rows[(False, 0x101)]["frames"]
    assert rows[(False, 0x101)]["TTI_min_s"] == rows[(False, 0x101)]["interval_s"]["min"]
    assert "TC" not in rows[(True, 0x123)]
    assert sum(r["frames"] for r in data["ids"]) == 200 == data["total"]["frames"]
    for c in data["channels"]:
        assert c["frames"] == sum(rows[(r["extended"], r["arbitration_id"])]["frames"]
                                  for r in data["ids"] if r["channel"] == c["channel"])


def test_tables_of_many_keys_find_every_key() -> None:
    """Keys added in batches, past 16-bit indices (the table is built again with 32-bit ones):
    every key found, unknown ones not."""
    rng = np.random.default_rng(7)
    keys = rng.choice(1 << 29, 70_000, replace=False) | (1 << 31)
    table = KeyTable()
    for n in (10, 5_000, 32_767, 32_768, 65_534, 65_535, 70_000):
        table.sync(keys[:n])
        probe = np.concatenate([keys[:n], keys[n:][:100], [0x7FF, 1 << 31]])
        index, miss = table.find(probe)
        assert np.array_equal(index[:n], np.arange(n))
        assert miss.tolist() == list(range(n, len(probe)))
    assert table._table.dtype == np.uint32
