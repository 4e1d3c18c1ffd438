"""The report's JSON writer gives the characters of ``json.dumps(data, indent=2,
allow_nan=False)`` for any JSON-like data, and its errors for anything else."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.busload import jsonout
from dphil.busload.meter import BusLoadMeter
from dphil.busload.report import to_json
from tests.support.examples import examples


def _std(data: Any) -> str:
    return json.dumps(data, indent=2, allow_nan=False)


KEYS = st.sampled_from(["a", "b", "peak", "1s", "%s", 'q"uote', "é", "load%", ""])
SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**70), 2**70),
    st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=8))
JSON = st.recursive(
    SCALARS,
    lambda inner: st.one_of(st.lists(inner, max_size=6), st.dictionaries(KEYS, inner, max_size=5)),
    max_leaves=40)
#: lists of rows that mostly share their keys (the report's shape), some with extra keys
ROWS = st.lists(st.fixed_dictionaries(
    {"id": st.integers(0, 2**31), "name": st.text(max_size=6), "load": st.floats(0, 100),
     "iv": st.fixed_dictionaries({"min": st.none() | st.floats(0, 1), "max": st.floats(0, 1)}),
     "ids": st.lists(st.integers(0, 99), max_size=3)},
    optional={"TC": st.integers(0, 9), "flag": st.booleans()}), max_size=30)


@settings(max_examples=examples(300), deadline=None)
@given(data=JSON)
def test_any_json_data_is_written_as_the_standard_library_writes_it(data: Any) -> None:
    assert jsonout.dumps(data) == _std(data)


@settings(max_examples=examples(100), deadline=None)
@given(rows=ROWS, shared=st.booleans())
def test_rows_are_written_as_the_standard_library_writes_them(
        rows: list[dict[str, Any]], shared: bool) -> None:
    data: dict[str, Any] = {"ids": rows, "again": rows[::-1] if shared else [dict(r) for r in rows]}
    assert jsonout.dumps(data) == _std(data)


@pytest.mark.parametrize("data", [
    {"x": math.nan}, [1.0, math.inf], {"a": [{"b": -math.inf}]},  # ValueError
    {"x": object()}, [np.int64(3)], {"s": {1, 2}},  # TypeError
])
def test_what_the_standard_library_refuses_is_refused_alike(data: Any) -> None:
    with pytest.raises((ValueError, TypeError)) as want:
        _std(data)
    with pytest.raises(want.type, match=str(want.value).replace("(", r"\(").replace(")", r"\)")):
        jsonout.dumps(data)


def test_what_only_the_standard_library_knows_is_left_to_it() -> None:
    cyclic: dict[str, Any] = {"a": 1}
    cyclic["self"] = cyclic
    with pytest.raises(ValueError, match="Circular reference"):
        jsonout.dumps(cyclic)
    deep: Any = 1
    for _ in range(100):
        deep = [deep]
    for data in ({1: "int key", "s": (1, 2)}, [np.float64(0.5), True], {"t": (1, [2.5])}, deep):
        assert jsonout.dumps(data) == _std(data)


def test_a_report_is_written_as_the_standard_library_writes_it() -> None:
    meter = BusLoadMeter(interval_samples=0)
    rng = np.random.default_rng(1)
    for k, (arb, ext) in enumerate(zip(rng.integers(0, 0x7FF, 500).tolist(),
                                       (rng.random(500) < 0.5).tolist(), strict=True)):
        meter.add_classical(k * 0.001, arb % 40, ext, False, 8, bytes(8))
    data = meter.report().data
    assert to_json(data) == _std(data) and json.loads(to_json(data)) == json.loads(_std(data))
