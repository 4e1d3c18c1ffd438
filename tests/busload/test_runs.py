"""Reductions over the runs of a block sorted by group equal numpy's ``reduceat``, bit for bit,
in every regime (short runs: bincount and ufunc.at, one result per run or per group; long
runs: reduceat itself), and so do the figures of groups built on them."""

from __future__ import annotations

from unittest import mock

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.busload import runs as runs_module
from dphil.busload.groups import Block, GroupStats, sort_groups
from dphil.busload.runs import DENSE, SEQUENTIAL_RUN, SHORT_RUN, Runs
from tests.support.examples import examples

SPANS = st.lists(st.one_of(st.integers(1, 4), st.integers(1, 3 * SEQUENTIAL_RUN),
                           st.integers(1, 300)), min_size=1, max_size=400)


def _case(spans: list[int], seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    groups = np.repeat(np.cumsum(rng.integers(1, 5, len(spans))), spans)
    x = rng.random(len(groups)) * 10.0 ** rng.integers(-9, 9, len(groups))
    x[rng.random(len(x)) < 0.1] = 0.0
    return groups, x


@settings(max_examples=examples(200), deadline=None)
@given(spans=SPANS, seed=st.integers(0, 2**32 - 1))
def test_runs_equal_reduceat(spans: list[int], seed: int) -> None:
    groups, x = _case(spans, seed)
    runs = Runs(groups)
    starts = np.concatenate(([0], np.cumsum(spans)[:-1]))
    assert runs.starts.tolist() == starts.tolist()
    assert runs.lasts.tolist() == (starts + np.array(spans) - 1).tolist()
    assert np.array_equal(runs.sum(x), np.add.reduceat(x, starts))  # the same doubles
    assert np.array_equal(runs.min(x), np.minimum.reduceat(x, starts))
    assert np.array_equal(runs.max(x), np.maximum.reduceat(x, starts))
    ints = (x * 1e3).astype(np.int64)
    assert np.array_equal(runs.max(ints), np.maximum.reduceat(ints, starts))
    flags = x > np.median(x)
    assert np.array_equal(runs.count_except(np.flatnonzero(~flags)),
                          np.add.reduceat(flags.astype(np.int64), starts))
    per_run = np.arange(len(spans)) * 1.5
    assert np.array_equal(runs.expand(per_run), np.repeat(per_run, spans))


def test_both_regimes_are_exercised() -> None:
    short = Runs(np.repeat(np.arange(100), 3))
    long = Runs(np.repeat(np.arange(10), 10 * SHORT_RUN))
    assert short._ids is not None and long._ids is None
    mixed = Runs(np.repeat(np.arange(50), [1] * 45 + [40] * 5))  # short on average, 5 long
    assert mixed._ids is not None and len(mixed._long) == 5
    x = np.random.default_rng(1).random(mixed.n)
    assert np.array_equal(mixed.sum(x), np.add.reduceat(x, mixed.starts))


@settings(max_examples=examples(100), deadline=None)
@given(spans=SPANS, seed=st.integers(0, 2**32 - 1), spare=st.integers(0, 50))
def test_dense_runs_give_one_result_per_group(spans: list[int], seed: int, spare: int) -> None:
    """Binned by group (most groups present): the results of the runs at their groups, the
    identity at the others; ``lower`` / ``raise_`` fold them into per-group arrays."""
    groups, x = _case(spans, seed)
    size = int(groups[-1]) + 1 + spare
    runs = Runs(groups, size)
    assert runs.dense == (len(spans) * SHORT_RUN > len(groups) and len(spans) * DENSE >= size)
    starts = runs.starts
    at = runs.groups if runs.dense else np.arange(len(starts))
    assert np.array_equal(runs.sum(x)[at], np.add.reduceat(x, starts))
    assert np.array_equal(runs.min(x)[at], np.minimum.reduceat(x, starts))
    assert np.array_equal(runs.max(x)[at], np.maximum.reduceat(x, starts))
    left = np.flatnonzero(x > np.median(x))
    kept = np.ones(len(x), dtype=np.int64)
    kept[left] = 0
    assert np.array_equal(runs.count_except(left)[at], np.add.reduceat(kept, starts))
    if runs.dense:
        absent = np.setdiff1d(np.arange(size), runs.groups)
        assert not runs.sum(x)[absent].any() and not runs.count_except(left)[absent].any()
        assert (runs.min(x)[absent] == np.inf).all() and (runs.max(x)[absent] == -np.inf).all()
        assert np.array_equal(runs.expand(np.arange(size) * 0.5), groups * 0.5)
    low, high = np.full(size, 0.5), np.full(size, 0.5)
    runs.lower(low, x)
    runs.raise_(high, x)
    want_low, want_high = np.full(size, 0.5), np.full(size, 0.5)
    want_low[runs.groups] = np.minimum(0.5, np.minimum.reduceat(x, starts))
    want_high[runs.groups] = np.maximum(0.5, np.maximum.reduceat(x, starts))
    assert np.array_equal(low, want_low) and np.array_equal(high, want_high)


@settings(max_examples=examples(100), deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 3000), top=st.sampled_from(
    [1, 16, 20_000, 1 << 15, 1 << 20]), negative=st.booleans())
def test_sort_groups_is_the_stable_argsort(seed: int, n: int, top: int, negative: bool) -> None:
    rng = np.random.default_rng(seed)
    groups = rng.integers(-top if negative else 0, top, n)
    g, order = sort_groups(groups)
    want = np.argsort(groups, kind="stable")
    assert np.array_equal(order, want) and np.array_equal(g, groups[want])


def _blocks(seed: int, groups: int) -> list[tuple[Block, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out, fresh = [], 0
    t0 = 0.0
    for _ in range(3):
        n = int(rng.integers(50, 400))
        ts = t0 + np.cumsum(rng.integers(0, 5, n) * 1e-3)  # ties too
        t0 = float(ts[-1])
        u = rng.integers(40, 160, n)
        out.append((Block(ts, u, fresh, (0.005, 0.05), final=False), rng.integers(0, groups, n)))
        fresh = int(rng.integers(0, 20))
    return out


@settings(max_examples=examples(60), deadline=None)
@given(seed=st.integers(0, 2**32 - 1), groups=st.sampled_from([1, 3, 40, 300]))
def test_group_figures_are_the_same_dense_sparse_or_long(seed: int, groups: int) -> None:
    """A block's figures do not depend on how its runs are reduced: one result per group
    (dense), per run (sparse) or ``reduceat`` (long runs), bit for bit."""
    states = []
    for short, dense in ((SHORT_RUN, DENSE), (SHORT_RUN, 0), (0, DENSE), (10**9, 10**9)):
        with mock.patch.object(runs_module, "SHORT_RUN", short), \
                mock.patch.object(runs_module, "DENSE", dense):
            stats = GroupStats(2)
            stats.grow(groups)
            for block, keys in _blocks(seed, groups):
                stats.update(block, keys)
            states.append(stats)
    for name in ("last_ts", "gap_n", "gap_sum", "gap_m2", "gap_min", "gap_max", "peak"):
        first = getattr(states[0], name)
        assert all(np.array_equal(first, getattr(s, name), equal_nan=True) for s in states), name
