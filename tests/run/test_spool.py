"""Traces spooled to disk (dphil.run.spool): their disk space is taken a chunk at a time, before
the rows are written, so that a full disk is an error and not SIGBUS."""

from __future__ import annotations

import errno
import os
from itertools import pairwise

import numpy as np
import pytest

from dphil.cli.main import main
from dphil.run.sim import simulate
from dphil.run.spool import TraceSpool


def test_every_row_of_every_trace_is_reserved_once_before_it_is_written(paper, tmp_path,
                                                                       monkeypatch):
    """A mapped file that cannot get its blocks when a row is written kills the process with
    SIGBUS: each chunk's space is reserved (posix_fallocate) before the chunk is filled."""
    if not hasattr(os, "posix_fallocate"):
        pytest.skip("no posix_fallocate here")
    reserved: dict[int, list[tuple[int, int]]] = {}
    real = os.posix_fallocate

    def spy(fd: int, offset: int, nbytes: int) -> None:
        reserved.setdefault(fd, []).append((offset, nbytes))
        real(fd, offset, nbytes)

    monkeypatch.setattr(os, "posix_fallocate", spy)
    monkeypatch.setattr("dphil.run.sim.TraceSpool",
                        lambda n, d: TraceSpool(n, d, chunk_steps=64))  # several chunks
    res = simulate(paper, "self", duration_s=3.0, trace_dir=tmp_path)
    widths = sorted(arr.shape[1] if arr.ndim > 1 else 1
                    for arr in (res.traces[k] for k in res.traces))
    sizes = []
    for ranges in reserved.values():  # per file: contiguous, gapless, each byte once
        ranges.sort()
        assert all(a + n == b for (a, n), (b, _) in pairwise(ranges))
        sizes.append(sum(n for _, n in ranges))
    assert sorted(sizes) == [8 * res.n_steps * w for w in widths]
    assert min(len(r) for r in reserved.values()) == -(-res.n_steps // 64)


def test_no_room_for_the_traces_is_one_line_naming_the_spool(tmp_path, monkeypatch, capsys):
    def full(fd: int, offset: int, nbytes: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "posix_fallocate", full)
    out = tmp_path / "run"
    assert main(["simulate", "--duration", "2", "-q", "--no-plots", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no room for the run's traces in" in err[0], err
    assert "bytes in all" in err[0] and "No space left" in err[0], err
    assert not [p for p in out.iterdir() if p.name.startswith(".traces")]  # cleaned up


def test_a_file_system_that_cannot_reserve_space_still_runs(paper, tmp_path, monkeypatch):
    def unsupported(fd: int, offset: int, nbytes: int) -> None:
        raise OSError(errno.EOPNOTSUPP, "Operation not supported")

    monkeypatch.setattr(os, "posix_fallocate", unsupported)
    res = simulate(paper, "self", duration_s=1.0, trace_dir=tmp_path)
    eta = res.traces["plant.eta"]
    assert res.n_steps == 100 and len(eta) == 100 and bool(np.isfinite(eta).all())
