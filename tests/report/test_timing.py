"""The report's real-time timing section: how the pacing loop ran, and lateness per node."""

from __future__ import annotations

from dphil.report.timing import timing_section


def test_a_realtime_run_shows_its_scheduling_and_lateness():
    s = {"realtime": {"describe": "one pacing thread for 2 nodes, SCHED_FIFO 10, spin 0.5 ms",
                      "gc_collections": 3, "gc_longest_ms": 0.25, "gc_late": 1},
         "nodes": {"plant": {"lateness": {"steps": 100, "p50_ms": 0.1, "p99_ms": 0.9,
                                          "max_ms": 2.5}},
                   "controller": {"lateness": {"steps": 100, "p50_ms": 0.2, "p99_ms": None,
                                               "max_ms": 3.0}}}}
    text = timing_section(s)  # type: ignore[arg-type]
    assert "SCHED_FIFO 10" in text and "between steps: 3" in text and "deadline: 1" in text
    assert "<td>plant</td><td>100</td><td>0.100</td><td>0.900</td><td>2.500</td>" in text
    assert "<td>controller</td><td>100</td><td>0.200</td><td>-</td>" in text


def test_other_runs_have_no_timing_section():
    assert timing_section({"nodes": {}}) == ""  # type: ignore[typeddict-item]
    assert timing_section({"realtime": "damaged"}) == ""  # type: ignore[typeddict-item]
