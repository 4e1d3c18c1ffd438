"""timeseries.npz: a run's traces as numpy.savez names them (``t_s``, ``node__column``),
streamed into the archive a member at a time, each deflated only where that pays."""

from __future__ import annotations

import io
import threading
import zipfile
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from dphil.jsonio import whole_or_none
from dphil.run.sim import RunResult
from dphil.run.spool import TraceFiles

__all__ = ["WriteStopped", "deflates", "spread_sample", "write_timeseries"]


class WriteStopped(Exception):
    """The archive was stopped before it was complete (no file is left)."""


#: Compression of timeseries.npz: float traces barely compress (9.1 MB of 20 MB for the
#: paper's 300 s at zlib's default level), and the fastest level keeps nearly all of it.
NPZ_COMPRESSLEVEL = 1
#: A member whose sample (SAMPLE_PARTS pieces of SAMPLE_BYTES in all, spread over it) deflates
#: to more than STORE_RATIO of its size is stored as it is: the noisy float traces (omega, nu,
#: d_w, ...: 7 of the paper's 20 MB) deflate to 95 %, and deflating them was half the time of
#: writing the archive (np.load reads either kind).
SAMPLE_BYTES = 1 << 16
SAMPLE_PARTS = 8
STORE_RATIO = 0.9
#: Bytes copied at a time into timeseries.npz (a run of any length needs no more memory).
CHUNK_BYTES = 1 << 22


def write_timeseries(res: RunResult, path: Path, stop: threading.Event | None = None) -> None:
    """``timeseries.npz``: ``t_s`` and every trace as ``node__column`` (as numpy.savez names
    them), streamed into the archive a chunk at a time: a trace on disk (TraceFiles) is copied
    as it is (it already is an ``.npy``), one in memory is written as numpy.savez would.
    Written to ``path.part`` first and renamed when complete: a write that fails or is
    stopped (``stop`` set: :class:`WriteStopped` before the next member) leaves no archive
    that looks whole but lacks traces.  An OSError names the archive."""
    with whole_or_none(path) as part:
        _write_archive(res, part, stop or threading.Event())


def _write_archive(res: RunResult, path: Path, stop: threading.Event) -> None:
    traces: Mapping[str, np.ndarray] = res.traces
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED,
                         compresslevel=NPZ_COMPRESSLEVEL) as zf:
        with zf.open("t_s.npy", "w", force_zip64=True) as fh:
            n, dt = res.n_steps, res.scenario.run.dt_s
            np.lib.format.write_array_header_1_0(
                fh, {"descr": "<f8", "fortran_order": False, "shape": (n,)})
            step = CHUNK_BYTES // 8
            for a in range(0, n, step):
                fh.write((np.arange(a, min(n, a + step)) * dt).astype("<f8").tobytes())
        moving = res.moving_eta_d()
        if moving is not None:  # the set point of each step (x m, y m, heading deg)
            with zf.open("eta_d.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, moving, allow_pickle=False)
            del moving
        for key in traces:
            if stop.is_set():
                raise WriteStopped(f"{path}: stopped before {key}")
            _write_trace(zf, traces, key)


def _write_trace(zf: zipfile.ZipFile, traces: Mapping[str, np.ndarray], key: str) -> None:
    """Trace ``key`` into ``zf`` as ``node__column.npy``, deflated only if it deflates (the
    sample is of the member's bytes, header and data, whether the trace is on disk or not:
    the same run gives the same archive either way)."""
    name = key.replace(".", "__") + ".npy"
    if isinstance(traces, TraceFiles):
        arr = None
        sample = spread_sample(lambda a, n: traces.read_at(key, a, n), traces.size(key))
    else:
        arr = np.asanyarray(traces[key])
        sample = spread_sample(*_npy_reader(arr))
    zf.compression = zipfile.ZIP_DEFLATED if deflates(sample) else zipfile.ZIP_STORED
    with zf.open(name, "w", force_zip64=True) as fh:
        if arr is None:
            assert isinstance(traces, TraceFiles)
            traces.copy_to(key, fh, CHUNK_BYTES)
        else:
            np.lib.format.write_array(fh, arr, allow_pickle=False)


def _npy_reader(arr: np.ndarray) -> tuple[Callable[[int, int], bytes], int]:
    """(``read_at(offset, n)``, size) over the bytes ``arr`` has as an ``.npy`` (header, then
    its elements in the header's order), copying only the elements read."""
    buf = io.BytesIO()
    header = np.lib.format.header_data_from_array_1_0(arr)
    np.lib.format.write_array_header_1_0(buf, header)
    head, item = buf.getvalue(), max(1, arr.itemsize)
    elements = arr.T if header["fortran_order"] else arr  # as write_array writes them

    def read_at(a: int, n: int) -> bytes:
        out = head[a:a + n]
        d0, d1 = max(0, a - len(head)), a + n - len(head)
        if d1 > d0:
            i0 = d0 // item
            out += np.asarray(elements.flat[i0:-(-d1 // item)]).tobytes()[d0 - i0 * item:
                                                                     d1 - i0 * item]
        return out

    return read_at, len(head) + arr.size * item


def deflates(sample: bytes) -> bool:
    """Whether bytes like ``sample`` are worth deflating (to at most STORE_RATIO of their size
    at NPZ_COMPRESSLEVEL)."""
    return len(zlib.compress(sample, NPZ_COMPRESSLEVEL)) <= STORE_RATIO * len(sample)


def spread_sample(read_at: Callable[[int, int], bytes], size: int) -> bytes:
    """SAMPLE_PARTS pieces of ``size`` bytes (``read_at(offset, n)``), evenly spread, in all
    SAMPLE_BYTES (or everything, if that is less)."""
    if size <= SAMPLE_BYTES:
        return read_at(0, size)
    part = SAMPLE_BYTES // SAMPLE_PARTS
    gap = (size - part) // (SAMPLE_PARTS - 1)
    return b"".join(read_at(i * gap, part) for i in range(SAMPLE_PARTS))


