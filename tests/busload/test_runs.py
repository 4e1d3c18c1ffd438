"""Reductions over the runs of a block sorted by group equal numpy's ``reduceat``, bit for bit,
in both regimes (short runs: bincount and ufunc.at; long runs: reduceat itself)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.busload.runs import SEQUENTIAL_RUN, SHORT_RUN, Runs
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
