"""dphil.run.traces: a node process's trace file, as the orchestrator reads it back."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from dphil.run.traces import load_trace, save_trace


def _node():
    trace = {"t_s": np.arange(5) * 0.01, "u": np.linspace(-1.0, 1.0, 5)}
    return SimpleNamespace(trace=trace, tx=[(0, "p1", 0.25), (3, "beta6", -12.5)])


def test_written_at_the_path_given_and_read_back(tmp_path):
    path = tmp_path / "trace"  # no .npz: numpy.savez would have appended one
    save_trace(_node(), path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trace"]
    data, tx = load_trace(path)
    assert np.array_equal(data["u"], _node().trace["u"])
    assert tx == [(0, "p1", 0.25), (3, "beta6", -12.5)]


def test_a_failed_write_leaves_no_file_and_names_it(tmp_path, monkeypatch):
    """A stop or a full disk while the archive is written: no cut file that looks whole (the
    earlier one is kept), nothing half-written beside it, and the error names the file."""
    path = tmp_path / "ecu1.npz"
    save_trace(_node(), path)
    before = path.read_bytes()

    def full(file, **arrays):
        file.write(b"PK\x03\x04 a beginning")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez", full)
    with pytest.raises(OSError) as caught:
        save_trace(_node(), path)
    assert caught.value.filename == str(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ecu1.npz"]
