"""The report's figures: angle wraps drawn as gaps, set points taken from the trace, and all
figures of a run written."""

from __future__ import annotations

import numpy as np
import pytest

from dphil.report.plots import run_figures, wrap_gaps
from dphil.run.sim import simulate


def test_wrap_gaps_cuts_the_line_at_a_wrap_only():
    t = np.arange(6.0)
    deg = np.array([170.0, 178.0, -179.0, -170.0, -160.0, -150.0])
    tt, yy = wrap_gaps(t, deg)
    assert len(yy) == len(deg) + 1 and np.isnan(yy[2]) and np.isnan(tt[2])
    assert np.array_equal(yy[~np.isnan(yy)], deg)  # nothing else changed
    tt, yy = wrap_gaps(t, np.linspace(-90.0, 90.0, 6))
    assert not np.isnan(yy).any()


@pytest.mark.slow  # 6 s; the pool draws in the default run too (test_simulate_cli, the CLI's)
@pytest.mark.parametrize("scenario", ["paper", "setpoint-moves"])
def test_a_figure_pool_draws_the_same_files(scenario, tmp_path):
    """The figures drawn by FigurePool's worker processes are the files drawn in-process,
    byte for byte (they draw from the same decimated FigureData); a moving set point too."""
    from dphil.report.figpool import FigurePool
    from dphil.scenario import load_scenario

    sc = load_scenario(scenario)
    res = simulate(sc, "self", duration_s=3.0 if scenario == "paper" else None, seed=2)
    here = run_figures(res, tmp_path / "here")
    with FigurePool(out=tmp_path / "pool") as pool:  # Fig. 1 drawn at once, the rest later
        there = run_figures(res, tmp_path / "pool", pool)
    assert [p.name for p in there] == [p.name for p in here]
    for a, b in zip(here, there):
        assert a.read_bytes() == b.read_bytes(), a.name
    assert not list((tmp_path / "pool").glob("*.part"))


def test_figure_data_is_small_and_decimated(paper):
    from dphil.report.figdata import MAX_POINTS, figure_data

    res = simulate(paper, "self", duration_s=120.0, seed=2)  # 12,000 samples per trace
    d = figure_data(res)
    lengths = [len(t) for lines in d.lines.values() for t, _ in lines]
    assert max(lengths) <= MAX_POINTS + 1 < res.n_steps  # + a wrap gap at most
    assert len(d.path_xy) <= MAX_POINTS and d.path_xy[0].tolist() == \
        res.traces["plant.eta"][0, :2].tolist()
    part = d.only(["tau"])
    assert part.lines.keys() == {"tau"} and not part.intervals and len(part.path_xy) == 1
    assert d.only(["intervals"]).intervals.keys() == d.intervals.keys()


@pytest.mark.slow
def test_figures_of_a_killed_worker_are_drawn_here(paper, tmp_path, caplog):
    """A figure worker that dies (OOM killer, a stray SIGKILL) costs time, not figures."""
    import os
    import signal

    from dphil.report.figpool import FigurePool

    res = simulate(paper, "self", duration_s=2.0, seed=1)
    with FigurePool() as pool:
        pool.launch()
        for pid in list(pool._ex._processes):  # type: ignore[union-attr]
            os.kill(pid, signal.SIGKILL)
        files = run_figures(res, tmp_path, pool)
    assert [f.name for f in files] == [f.name for f in run_figures(res, tmp_path / "ref")]
    assert all(f.stat().st_size > 5_000 for f in files)
    assert "figure worker lost" in caplog.text


def test_an_aborted_pool_leaves_no_part_of_a_figure(tmp_path):
    """A stop kills the workers (SIGKILL: their clean-up never runs): the figure one was
    writing is removed by the pool, and only that (review)."""
    from dphil.report.figpool import FigurePool

    pool = FigurePool(out=tmp_path)
    pool.launch()
    for name in ("fig7_inputs.png.part", "fig5_trigger_intervals.png.1.part", "mine.part"):
        (tmp_path / name).write_bytes(b"half")
    pool.close(abort=True)
    assert sorted(p.name for p in tmp_path.glob("*.part")) == ["mine.part"]


def test_figure_workers_run_below_the_loop():
    """The workers are background work: they lower their priority (the loop keeps its core)."""
    import os

    from dphil.report.figpool import NICENESS, FigurePool

    with FigurePool() as pool:
        pool.launch()
        assert pool._ex is not None
        worker = pool._ex.submit(os.nice, 0).result()
    assert worker == min(19, os.nice(0) + NICENESS)


def test_a_pool_that_cannot_start_draws_here(paper, tmp_path, monkeypatch):
    """No thread for the pool's manager (as when pthread_create fails): the figures are drawn
    in this process, and the workers already forked are reaped."""
    from concurrent.futures import process

    from dphil.report.figpool import FigurePool

    def refuse(self):
        raise RuntimeError("can't start new thread")

    monkeypatch.setattr(process._ExecutorManagerThread, "start", refuse)
    res = simulate(paper, "self", duration_s=2.0, seed=1)
    with FigurePool(out=tmp_path) as pool:
        pool.launch()
        assert pool._ex is None
        files = run_figures(res, tmp_path, pool)
    assert [f.name for f in files] == ["fig1_hysteresis.png", "fig4a_trajectory.png",
                                       "fig4b_eta.png", "fig4c_tau.png",
                                       "fig5_trigger_intervals.png", "fig6_lambda_hat.png",
                                       "fig7_inputs.png"]  # every figure, as run_figures draws
    assert all(f.stat().st_size > 5_000 for f in files)
