"""Run outputs: timeseries.npz streamed from the traces on disk, figures from decimated series."""

from __future__ import annotations

import io
import subprocess
import sys
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dphil.report.output import write_run
from dphil.report.plots import MAX_POINTS, envelope, stride
from dphil.run.sim import simulate


@pytest.fixture(scope="module")
def runs(paper):
    disk = simulate(paper, "self", duration_s=20.0, seed=2)
    mem = simulate(paper, "self", duration_s=20.0, seed=2, stream_traces=False)
    return disk, mem


def test_timeseries_npz_keys_and_values(runs, tmp_path):
    disk, mem = runs
    write_run(disk, tmp_path / "disk", plots=False)
    write_run(mem, tmp_path / "mem", plots=False)
    with np.load(tmp_path / "disk" / "timeseries.npz") as a, \
            np.load(tmp_path / "mem" / "timeseries.npz") as b:
        keys = ["t_s", *(k.replace(".", "__") for k in mem.traces)]
        assert a.files == b.files == keys
        assert "plant__eta" in keys and "controller__w_norm" in keys and "ecu6__u_p" in keys
        assert np.array_equal(a["t_s"], mem.time_s)
        for key in mem.traces:
            name = key.replace(".", "__")
            assert np.array_equal(a[name], mem.traces[key], equal_nan=True), key
            assert np.array_equal(b[name], mem.traces[key], equal_nan=True), key


def test_timeseries_npz_equals_numpy_savez(runs, tmp_path):
    disk, _ = runs
    write_run(disk, tmp_path, plots=False)
    buf = io.BytesIO()
    np.savez(buf, t_s=disk.time_s, **{k.replace(".", "__"): v for k, v in disk.traces.items()})
    buf.seek(0)
    with np.load(tmp_path / "timeseries.npz") as a, np.load(buf) as b:
        assert a.files == b.files
        for name in a.files:
            assert a[name].tobytes() == b[name].tobytes(), name


def test_noisy_traces_are_stored_and_the_others_deflated(runs, tmp_path):
    import zipfile
    import zlib

    disk, mem = runs
    write_run(disk, tmp_path / "disk", plots=False)
    write_run(mem, tmp_path / "mem", plots=False)
    for d in ("disk", "mem"):
        with zipfile.ZipFile(tmp_path / d / "timeseries.npz") as zf:
            infos = zf.infolist()
            kinds = {i.filename: i.compress_type for i in infos}
            # the velocities are noise to deflate; an ECU's piecewise-constant pitch is not
            assert kinds["plant__nu.npy"] == zipfile.ZIP_STORED, d
            assert kinds["ecu1__v_p.npy"] == zipfile.ZIP_DEFLATED, d
            for i in infos:  # the sample's verdict holds for the whole member
                whole = len(zlib.compress(zf.read(i), 1)) / i.file_size
                if i.compress_type == zipfile.ZIP_STORED:
                    assert whole > 0.85 and i.compress_size == i.file_size, (d, i.filename)
                else:
                    assert i.compress_size / i.file_size < 0.95, (d, i.filename)
    with zipfile.ZipFile(tmp_path / "disk" / "timeseries.npz") as a, \
            zipfile.ZipFile(tmp_path / "mem" / "timeseries.npz") as b:
        assert [(i.filename, i.compress_type) for i in a.infolist()] == \
            [(i.filename, i.compress_type) for i in b.infolist()]


@given(st.integers(0, 300_000))
def test_spread_sample_takes_evenly_spread_pieces(size):
    from dphil.report.output import SAMPLE_BYTES, SAMPLE_PARTS, spread_sample

    data = bytes(i % 251 for i in range(size))
    reads: list[tuple[int, int]] = []

    def read_at(a: int, n: int) -> bytes:
        reads.append((a, n))
        return data[a:a + n]

    sample = spread_sample(read_at, size)
    if size <= SAMPLE_BYTES:
        assert sample == data
    else:
        assert len(sample) == SAMPLE_BYTES and len(reads) == SAMPLE_PARTS
        assert reads[0][0] == 0 and reads[-1][0] + reads[-1][1] <= size
        gaps = {b[0] - a[0] for a, b in pairwise(reads)}
        assert len(gaps) == 1 and all(n == SAMPLE_BYTES // SAMPLE_PARTS for _, n in reads)
        assert reads[-1][0] + reads[-1][1] > size - SAMPLE_BYTES // SAMPLE_PARTS - SAMPLE_PARTS
        assert sample == b"".join(data[a:a + n] for a, n in reads)


@pytest.mark.parametrize("duration_s", [0.02, 0.5, 1.0, 5.0])
def test_a_run_on_disk_and_in_memory_give_the_same_archive(paper, tmp_path, duration_s):
    from dphil.report.output import write_timeseries

    for stream in (True, False):
        res = simulate(paper, "self", duration_s=duration_s, seed=2, stream_traces=stream)
        write_timeseries(res, tmp_path / f"{stream}.npz")
    assert (tmp_path / "True.npz").read_bytes() == (tmp_path / "False.npz").read_bytes()


@given(st.sampled_from(["<f8", "<i2", "|b1", "<f4"]), st.integers(0, 3000),
       st.integers(1, 4), st.sampled_from(["C", "F", "strided"]), st.integers(0, 2**32 - 1))
def test_the_bytes_of_an_array_as_npy_read_in_pieces(dtype, rows, cols, layout, seed):
    from dphil.report.output import _npy_reader

    rng = np.random.default_rng(seed)
    base = (rng.standard_normal((rows, 2 * cols)) * 100).astype(dtype)
    arr = {"C": np.ascontiguousarray(base[:, :cols]), "F": np.asfortranarray(base[:, :cols]),
           "strided": base[:, ::2]}[layout]
    buf = io.BytesIO()
    np.lib.format.write_array(buf, arr)
    whole = buf.getvalue()
    read_at, size = _npy_reader(arr)
    assert size == len(whole)
    for a, n in rng.integers(0, size + 10, (20, 2)).tolist():
        assert read_at(a, n) == whole[a:a + n]


def test_a_write_stopped_midway_leaves_no_archive(runs, tmp_path, monkeypatch):
    """A second Ctrl-C while timeseries.npz is written: no archive that looks whole."""
    from dphil.report.output import write_timeseries
    from dphil.run.spool import TraceFiles

    disk, _ = runs
    copy, calls = TraceFiles.copy_to, [0]

    def copy_then_stop(self, key, dst, chunk_bytes=1 << 22):
        calls[0] += 1
        if calls[0] == 3:
            raise KeyboardInterrupt
        copy(self, key, dst, chunk_bytes)

    monkeypatch.setattr(TraceFiles, "copy_to", copy_then_stop)
    with pytest.raises(KeyboardInterrupt):
        write_timeseries(disk, tmp_path / "timeseries.npz")
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(TraceFiles, "copy_to", copy)
    write_timeseries(disk, tmp_path / "timeseries.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["timeseries.npz"]


def test_deflates_decides_by_the_sample():
    from dphil.report.output import deflates

    rng = np.random.default_rng(0)
    assert not deflates(rng.standard_normal(8192).tobytes())
    assert deflates(np.zeros(8192).tobytes())
    assert not deflates(b"")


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
