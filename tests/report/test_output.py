"""Run outputs: timeseries.npz streamed from the traces on disk, figures from decimated series."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from dphil.report.output import write_run
from dphil.report.plots import MAX_POINTS, envelope, stride


@given(st.integers(1, 50_000), st.integers(0, 2**32 - 1))
def test_envelope_keeps_extremes_and_ends(n, seed):
    rng = np.random.default_rng(seed)
    y = np.cumsum(rng.normal(size=n))
    t = np.arange(n) * 0.01
    td, yd = envelope(t, y)
    assert len(td) <= max(n, 0) and len(td) <= max(MAX_POINTS, min(n, MAX_POINTS))
    assert np.all(np.diff(td) > 0)  # time order, no duplicates
    assert td[0] == t[0] and td[-1] == t[-1]
    assert yd.max() == y.max() and yd.min() == y.min()
    idx = stride(n)
    assert idx[0] == 0 and idx[-1] == n - 1 and len(idx) <= MAX_POINTS + 1


def test_decimated_line_draws_the_same_picture():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(1)
    t = np.arange(30_000) * 0.01
    y = np.cumsum(rng.normal(size=t.size)) + 5 * (t > 150)  # noise, drift and a step

    def pixels(tt, yy):
        fig, ax = plt.subplots(figsize=(7, 3))
        ax.plot(tt, yy, lw=0.8)
        ax.set_xlim(t[0], t[-1])
        ax.set_ylim(y.min(), y.max())
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
        plt.close(fig)
        return img

    full, dec = pixels(t, y), pixels(*envelope(t, y))
    assert len(envelope(t, y)[0]) <= MAX_POINTS < len(t)
    diff = np.abs(full - dec).max(axis=2)  # 0..255 per pixel
    drawn = (full.min(axis=2) < 200).mean()  # about 5 % of the pixels are the line
    assert (diff > 64).mean() < 0.05 * drawn  # antialiasing at the edges of the line only
    assert (diff > 128).mean() < 0.005 * drawn


def test_importing_the_report_does_not_import_matplotlib():
    code = ("import sys, dphil.report.output, dphil.report.plots; "
            "sys.exit('matplotlib' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_timeseries_written_beside_the_figures_is_intact(runs, tmp_path):
    disk, mem = runs  # timeseries.npz is written in a thread while the figures read traces
    summary = write_run(disk, tmp_path)
    assert len(summary["figures"]) == 7
    with np.load(tmp_path / "timeseries.npz") as a:
        for key in mem.traces:
            assert np.array_equal(a[key.replace(".", "__")], mem.traces[key], equal_nan=True)
