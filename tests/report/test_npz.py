"""timeseries.npz (dphil.report.npz): the members numpy.savez would write, each deflated only
where that pays, the same archive whether the traces are on disk or in memory, and no archive
from a write that fails or is stopped."""

from __future__ import annotations

import io
import zipfile
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dphil.report.output import write_run
from dphil.run.sim import simulate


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
    from dphil.report.npz import SAMPLE_BYTES, SAMPLE_PARTS, spread_sample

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
    from dphil.report.npz import write_timeseries

    for stream in (True, False):
        res = simulate(paper, "self", duration_s=duration_s, seed=2, stream_traces=stream)
        write_timeseries(res, tmp_path / f"{stream}.npz")
    assert (tmp_path / "True.npz").read_bytes() == (tmp_path / "False.npz").read_bytes()


@given(st.sampled_from(["<f8", "<i2", "|b1", "<f4"]), st.integers(0, 3000),
       st.integers(1, 4), st.sampled_from(["C", "F", "strided"]), st.integers(0, 2**32 - 1))
def test_the_bytes_of_an_array_as_npy_read_in_pieces(dtype, rows, cols, layout, seed):
    from dphil.report.npz import _npy_reader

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


def test_a_write_that_fails_midway_leaves_no_archive(runs, tmp_path, monkeypatch):
    """A full disk at the third member: no archive that looks whole, and the error names it."""
    from dphil.report.npz import write_timeseries
    from dphil.run.spool import TraceFiles

    disk, _ = runs
    copy, calls = TraceFiles.copy_to, [0]

    def copy_then_fail(self, key, dst, chunk_bytes=1 << 22):
        calls[0] += 1
        if calls[0] == 3:
            raise OSError(28, "No space left on device")
        copy(self, key, dst, chunk_bytes)

    monkeypatch.setattr(TraceFiles, "copy_to", copy_then_fail)
    with pytest.raises(OSError, match="No space left") as exc:
        write_timeseries(disk, tmp_path / "timeseries.npz")
    assert exc.value.errno == 28 and exc.value.filename == str(tmp_path / "timeseries.npz")
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(TraceFiles, "copy_to", copy)
    write_timeseries(disk, tmp_path / "timeseries.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["timeseries.npz"]


def test_a_stopped_write_raises_before_the_next_member_and_leaves_nothing(runs, tmp_path):
    import threading

    from dphil.report.npz import WriteStopped, write_timeseries

    stop = threading.Event()
    stop.set()
    with pytest.raises(WriteStopped):
        write_timeseries(runs[0], tmp_path / "timeseries.npz", stop)
    assert list(tmp_path.iterdir()) == []


TWO_CTRL_C = """
import concurrent.futures, os, signal, sys, threading, time
from dphil.run.spool import TraceFiles
copy, calls, waiting = TraceFiles.copy_to, [0], threading.Event()
def copy_and_interrupt(self, key, dst, chunk_bytes=1 << 22):
    calls[0] += 1
    if calls[0] == 3:  # Ctrl-C while the writer thread copies its third trace
        os.kill(os.getpid(), signal.SIGINT)
        waiting.wait(10)  # the main thread is about to wait for this thread: Ctrl-C again
        time.sleep(0.2)  # (into that wait, the join, if it takes long enough to get there)
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.5)
    copy(self, key, dst, chunk_bytes)
shutdown = concurrent.futures.ThreadPoolExecutor.shutdown
def shutdown_noted(self, *args, **kwargs):
    if calls[0] >= 3:
        waiting.set()
    return shutdown(self, *args, **kwargs)
TraceFiles.copy_to = copy_and_interrupt
concurrent.futures.ThreadPoolExecutor.shutdown = shutdown_noted
from dphil.cli.main import console_main
sys.argv = ["dphil", *sys.argv[1:]]
sys.exit(console_main())
"""


def test_two_ctrl_c_while_the_archive_is_written_leave_no_part_of_it(tmp_path):
    """The second Ctrl-C must not abandon the writer thread half-way (CPython 3.11 lets the
    interpreter exit without a thread whose join was interrupted): no .part is left, no
    archive, no summary.json of a run whose outputs were not all written."""
    import subprocess
    import sys

    out = tmp_path / "run"
    res = subprocess.run([sys.executable, "-c", TWO_CTRL_C, "simulate", "--duration", "20",
                          "-q", "--no-plots", "--out", str(out)], capture_output=True, text=True)
    assert res.returncode == 130, res.stderr
    assert "Traceback" not in res.stderr, res.stderr
    left = sorted(p.name for p in out.iterdir())
    assert "timeseries.npz" not in left and "summary.json" not in left, left
    assert not [n for n in left if n.endswith(".part") or n.startswith(".traces")], left


def test_deflates_decides_by_the_sample():
    from dphil.report.npz import deflates

    rng = np.random.default_rng(0)
    assert not deflates(rng.standard_normal(8192).tobytes())
    assert deflates(np.zeros(8192).tobytes())
    assert not deflates(b"")
