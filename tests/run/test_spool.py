"""Traces spooled to disk (dphil.run.spool): their disk space is taken when a run starts."""

from __future__ import annotations

import errno
import os

import pytest

from dphil.cli.main import main
from dphil.run.sim import simulate


def test_a_run_takes_its_traces_disk_space_when_it_starts(paper, tmp_path, monkeypatch):
    """A mapped file that cannot get its blocks when a row is written kills the process with
    SIGBUS: the space is reserved (posix_fallocate) for every column before the first step."""
    if not hasattr(os, "posix_fallocate"):
        pytest.skip("no posix_fallocate here")
    reserved: list[int] = []
    real = os.posix_fallocate

    def spy(fd: int, offset: int, nbytes: int) -> None:
        reserved.append(nbytes)
        real(fd, offset, nbytes)

    monkeypatch.setattr(os, "posix_fallocate", spy)
    res = simulate(paper, "self", duration_s=2.0, trace_dir=tmp_path)
    rows = res.n_steps
    widths = {key: (arr.shape[1] if arr.ndim > 1 else 1) for key, arr in
              ((k, res.traces[k]) for k in res.traces)}
    assert sorted(reserved) == sorted(8 * rows * w for w in widths.values())


def test_no_room_for_the_traces_is_one_line_naming_the_file(tmp_path, monkeypatch, capsys):
    def full(fd: int, offset: int, nbytes: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "posix_fallocate", full)
    out = tmp_path / "run"
    assert main(["simulate", "--duration", "2", "-q", "--no-plots", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no room for the run's traces" in err[0] and ".npy" in err[0], err
    assert not [p for p in out.iterdir() if p.name.startswith(".traces")]  # cleaned up


def test_a_file_system_that_cannot_reserve_keeps_the_files_sparse(paper, tmp_path,
                                                                   monkeypatch):
    def unsupported(fd: int, offset: int, nbytes: int) -> None:
        raise OSError(errno.EOPNOTSUPP, "Operation not supported")

    monkeypatch.setattr(os, "posix_fallocate", unsupported)
    res = simulate(paper, "self", duration_s=1.0, trace_dir=tmp_path)
    assert res.n_steps == 100 and len(res.traces["plant.eta"]) == 100
