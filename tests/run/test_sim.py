"""The closed loop in one process: a shortened run, determinism, and the paper scenario's
acceptance figures (issue 2) against the periodic baseline."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.canbus.codec import Codec
from dphil.protocol.messages import (
    CHANNELS,
    Command,
    Heartbeat,
    NmtState,
    PositionMeasurement,
    ThrusterFeedback,
)
from dphil.run.sim import (
    build_loop,
    collect_traces,
    matched_period,
    run_loop,
    simulate,
)
from dphil.run.spool import TraceFiles, TraceSpool
from dphil.run.transport import DirectTransport


def strip(summary):
    s = dict(summary)
    s.pop("wall_s")
    s.pop("realtime_factor")
    return s


def test_short_run_approaches_the_set_point(paper):
    res = simulate(paper, "self", duration_s=60.0)
    eta = res.traces["plant.eta"]
    d0 = np.hypot(10.0 - eta[0, 0], 10.0 - eta[0, 1])
    d1 = np.hypot(10.0 - eta[-1, 0], 10.0 - eta[-1, 1])
    assert d1 < 0.5 * d0
    s = res.summary()
    assert s["bounded"]["finite"]
    assert {c["name"] for c in s["channels"]} == {"p1", "p2", "p3", "p4", "p5", "p6", "beta6"}
    # the self-triggering budget in the default run (the 300-s figures against the periodic
    # run are slow, below): a few dozen sends per channel, no Zeno behaviour, and under a
    # fiftieth of the 6000 per channel that sending every step would take
    for c in s["channels"]:
        assert 10 <= c["tc"] <= 100 and c["tti_min_s"] >= 0.5, c
    assert 50 * s["total_transmissions"] <= 7 * res.n_steps


def test_same_seed_same_summary_different_seed_differs(paper):
    a = simulate(paper, "self", duration_s=8.0, seed=3)
    b = simulate(paper, "self", duration_s=8.0, seed=3)
    c = simulate(paper, "self", duration_s=8.0, seed=4)
    assert json.dumps(strip(a.summary())) == json.dumps(strip(b.summary()))
    assert a.tx == b.tx
    for key in a.traces:
        assert np.array_equal(a.traces[key], b.traces[key], equal_nan=True), key
    assert not np.array_equal(a.traces["plant.eta"], c.traces["plant.eta"])


def test_matched_period():
    assert matched_period(1400, 7, 300.0, 0.01) == pytest.approx(1.5)
    assert matched_period(10**9, 7, 300.0, 0.01) == pytest.approx(0.01)


@pytest.fixture(scope="module")
def full_runs(paper):
    return simulate(paper, "self"), simulate(paper, "periodic")


@pytest.mark.slow  # two 300-s runs; the 60-s run above checks the approach in the default run
def test_paper_scenario_settles(full_runs):
    s = full_runs[0].summary()
    sk = s["metrics"]["station_keeping"]
    assert sk["window_s"] == pytest.approx(100.0)
    assert sk["rms_position_m"] < 1.0
    assert sk["rms_heading_deg"] < 2.0
    assert s["bounded"]["finite"]
    assert s["bounded"]["lambda_hat_min"] > 0.5 and s["bounded"]["lambda_hat_max"] < 5.0
    assert s["bounded"]["w_hat_norm_max"] < 1.0


@pytest.mark.slow
def test_self_triggered_channels_and_budget(full_runs):
    st, per = (r.summary() for r in full_runs)
    for c in st["channels"]:
        assert 100 <= c["tc"] <= 400, c
        assert c["tti_min_s"] >= 0.5, c  # no Zeno behaviour
    assert all(c["tc"] == 30000 for c in per["channels"])
    assert per["total_transmissions"] >= 50 * st["total_transmissions"]
    for key in ("x_m", "y_m", "psi_deg"):
        assert st["metrics"]["mae"][key] <= 1.5 * per["metrics"]["mae"][key], key


# --- traces streamed to disk, determinism, bus.log ------------------------------------------


def test_streamed_traces_equal_in_memory_traces(paper, tmp_path):
    mem = simulate(paper, "self", duration_s=20.0, seed=5, stream_traces=False)
    disk = simulate(paper, "self", duration_s=20.0, seed=5, trace_dir=tmp_path / "tr")
    assert isinstance(mem.traces, dict) and isinstance(disk.traces, TraceFiles)
    assert list(mem.traces) == list(disk.traces)
    for key in mem.traces:
        a, b = mem.traces[key], disk.traces[key]
        assert a.dtype == b.dtype and a.shape == b.shape, key
        assert np.array_equal(a, b, equal_nan=True), key
    assert json.dumps(strip(mem.summary())) == json.dumps(strip(disk.summary()))
    assert (tmp_path / "tr" / "plant.eta.npy").exists()  # a trace_dir given is kept


@pytest.mark.parametrize("chunk", [1, 7, 500, 10_000])
def test_trace_spool_chunks_equal_in_memory(paper, tmp_path, chunk):
    from dataclasses import replace

    sc = replace(paper, run=replace(paper.run, duration_s=10.0))
    n = sc.run.n_steps
    loop = build_loop(sc, "self")
    run_loop(loop, sc, DirectTransport(loop.nodes, Codec.from_dbc().quantize), n)
    mem = collect_traces(loop)
    loop = build_loop(sc, "self")
    spool = TraceSpool(n, tmp_path, chunk_steps=chunk)
    run_loop(loop, sc, DirectTransport(loop.nodes, Codec.from_dbc().quantize), n, spool=spool)
    disk = spool.close()
    assert set(mem) == set(disk)
    for key in mem:
        assert np.array_equal(mem[key], disk[key], equal_nan=True), key
    assert np.isnan(disk["plant.tau"]).sum() == 0  # the last row too (finish)


def test_temporary_traces_leave_no_files(paper, monkeypatch, tmp_path):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    res = simulate(paper, "self", duration_s=1.0)
    assert res.traces.temporary and list(tmp_path.iterdir()) == []  # unlinked, held open
    eta = res.traces["plant.eta"]
    assert eta.shape == (100, 3) and np.isfinite(eta).all()
    res.traces.cleanup()
    with pytest.raises(ValueError):
        res.traces["plant.eta"]


def test_same_seed_bit_for_bit_twice(paper, tmp_path):
    from dphil.canbus.buslog import FrameTap

    runs = []
    for i in range(2):
        tap = FrameTap(tmp_path / f"{i}.log", paper.run.dt_s)
        runs.append(simulate(paper, "self", duration_s=20.0, seed=7, tap=tap))
        tap.close()
    a, b = runs
    assert a.tx == b.tx and a.frames == b.frames and a.events == b.events
    for key in a.traces:
        assert a.traces[key].tobytes() == b.traces[key].tobytes(), key
    assert (tmp_path / "0.log").read_bytes() == (tmp_path / "1.log").read_bytes()


class _PythonCanTap:
    """bus.log as FrameTap wrote it before: each sender's own Codec.encode (cantools) and
    python-can's CanutilsLogWriter."""

    def __init__(self, path, dt_s):
        import can

        self.dt = dt_s
        self.writer = can.CanutilsLogWriter(path, channel="vcan0")
        self.codecs = {}

    def __call__(self, k, sender, msg):
        codec = self.codecs.get(sender)
        if codec is None:
            codec = self.codecs[sender] = Codec.from_dbc()
        self.writer.on_message_received(codec.encode(msg, k * self.dt))

    def close(self):
        self.writer.stop()


@pytest.mark.parametrize("trigger", ["self", "periodic"])
def test_bus_log_is_python_cans_candump_byte_for_byte(paper, tmp_path, trigger):
    from dphil.canbus.buslog import FrameTap

    direct = FrameTap(tmp_path / "direct.log", paper.run.dt_s)
    reference = _PythonCanTap(tmp_path / "ref.log", paper.run.dt_s)

    def both(k, sender, msg):
        direct(k, sender, msg)
        reference(k, sender, msg)

    res = simulate(paper, trigger, duration_s=8.0, tap=both)
    direct.close()
    reference.close()
    data = (tmp_path / "direct.log").read_bytes()
    assert data == (tmp_path / "ref.log").read_bytes()
    assert direct.frames == sum(res.frames.values()) == data.count(b"\n") > 900


_messages = st.one_of(
    st.builds(Command, st.sampled_from(CHANNELS[:6]), st.floats(-1, 1)),
    st.builds(Command, st.just("beta6"), st.floats(-720, 720)),
    st.builds(PositionMeasurement, st.floats(-1310, 1310), st.floats(-1310, 1310),
              st.floats(-1000, 1000)),
    st.builds(ThrusterFeedback, st.integers(1, 6), st.floats(-1, 1), st.floats(-9e5, 9e5),
              st.floats(-540, 540), st.integers(0, 15)),
    st.builds(Heartbeat, st.sampled_from([1, 2, 0x11, 0x16]),
              st.sampled_from([int(s) for s in NmtState])),
)


@given(st.lists(st.tuples(st.integers(0, 3), st.sampled_from(["plant", "controller", "ecu1"]),
                          _messages), min_size=1, max_size=40))
@settings(max_examples=25)
def test_frame_tap_lines_equal_codec_encode_and_python_can(tmp_path_factory, items):
    from dphil.canbus.buslog import FrameTap

    d = tmp_path_factory.mktemp("tap")
    direct, reference = FrameTap(d / "a.log", 0.01), _PythonCanTap(d / "b.log", 0.01)
    for k, sender, msg in sorted(items, key=lambda x: x[0]):
        direct(k, sender, msg)
        reference(k, sender, msg)
    direct.close()
    reference.close()
    assert (d / "a.log").read_bytes() == (d / "b.log").read_bytes()


def test_a_failed_run_leaves_no_temporary_traces(paper, monkeypatch, tmp_path):
    import tempfile

    from dphil.nodes.controller import ControllerNode

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))

    def boom(self, k):
        raise RuntimeError("controller failed")

    monkeypatch.setattr(ControllerNode, "step", boom)
    with pytest.raises(RuntimeError, match="controller failed"):
        simulate(paper, "self", duration_s=1.0)
    assert list(tmp_path.iterdir()) == []


def test_a_non_finite_state_stops_the_run_naming_it_and_when(paper):
    """A NaN in the ship's state (or the control law's output) stops the run at once with the
    signal's name and time, instead of NaN in summary.json or a failed encode later."""
    from dataclasses import replace

    from dphil.errors import NonFiniteState

    sc = replace(paper, run=replace(paper.run, duration_s=1.0))
    loop = build_loop(sc, "self")
    loop.plant.ship.state[4] = float("nan")  # v
    with pytest.raises(NonFiniteState, match=r"plant: the ship's state .* at t = 0\.01 s"):
        run_loop(loop, sc, DirectTransport(loop.nodes), sc.run.n_steps)


def test_summary_names_a_delta_outside_the_paper_condition(paper):
    """eq. (39)'s delta = 1 is outside the paper's own 0 < delta < 1: summary.json says so
    (the log says it only at INFO, so the default run is quiet)."""
    out = simulate(paper, "self", duration_s=0.5).summary()["outside_paper_condition"]
    assert len(out) == 1 and "trigger.delta = 1" in out[0]
    from dataclasses import replace

    inside = replace(paper, trigger=replace(paper.trigger, delta=(0.5,) * 7))
    assert simulate(inside, "self", duration_s=0.5).summary()["outside_paper_condition"] == []
    assert simulate(paper, "periodic", duration_s=0.5).summary()["outside_paper_condition"] == []
