"""JSON as dphil writes it (dphil.jsonio): strict, and never an empty or cut file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from dphil.jsonio import write_json


def test_non_finite_floats_are_null_and_the_text_is_strict(tmp_path):
    path = write_json(tmp_path / "a.json", {"x": math.nan, "y": [math.inf, 1.5], "z": (2,)})
    assert json.loads(path.read_text()) == {"x": None, "y": [None, 1.5], "z": [2]}


def test_a_full_disk_names_the_file_and_leaves_the_earlier_one_whole(tmp_path, monkeypatch):
    path = write_json(tmp_path / "summary.json", {"run": 1})
    real = type(path).write_text

    def full(self, text, *args, **kwargs):
        real(self, text[: len(text) // 2])  # a cut file, then the disk is full
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(type(path), "write_text", full)
    with pytest.raises(OSError) as exc:
        write_json(path, {"run": 2})
    assert exc.value.errno == 28 and exc.value.filename == str(path)
    assert json.loads(path.read_text()) == {"run": 1}  # not cut
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]  # no .part left


def test_a_symlink_keeps_pointing_where_it_did(tmp_path):
    real = write_json(tmp_path / "real.json", {"run": 1})
    link = tmp_path / "link.json"
    link.symlink_to(real.name)
    write_json(link, {"run": 2})
    assert link.is_symlink() and json.loads(real.read_text()) == {"run": 2}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "real.json"]


def test_a_device_is_written_through_never_replaced(tmp_path):
    """(As root, replacing ``--report-out /dev/null`` would have replaced the system's.)"""
    import os
    import stat

    link = tmp_path / "out.json"
    link.symlink_to("/dev/null")
    write_json(link, {"run": 1})
    assert link.is_symlink() and stat.S_ISCHR(os.stat("/dev/null").st_mode)
    (tmp_path / "full").symlink_to("/dev/full")
    with pytest.raises(OSError) as exc:  # and a device that fails says so, named
        write_json(tmp_path / "full", {"run": 1})
    assert exc.value.errno == 28 and exc.value.filename == str(tmp_path / "full")
    assert (tmp_path / "full").is_symlink() and stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_a_part_file_the_user_has_is_left_alone(tmp_path):
    (tmp_path / "summary.json.part").write_text("mine")
    write_json(tmp_path / "summary.json", {"run": 1})
    assert (tmp_path / "summary.json.part").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json", "summary.json.part"]


def test_dev_stdout_redirected_to_a_file_is_appended_to_not_replaced(tmp_path):
    """``--report-out /dev/stdout >> role.log``: what the log held, and what the process wrote
    to it before, is kept (renamed over, the log was lost; reopened, it was truncated)."""
    import os

    log = tmp_path / "role.log"
    log.write_text("earlier log\n")
    fd = os.open(log, os.O_WRONLY | os.O_APPEND)
    try:
        os.write(fd, b"READY\n")
        write_json(Path(f"/dev/fd/{fd}"), {"run": 1})
    finally:
        os.close(fd)
    assert log.read_text() == 'earlier log\nREADY\n{\n  "run": 1\n}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["role.log"]


def test_a_descriptor_opened_with_truncation_keeps_its_offset(tmp_path):
    """``> role.log`` (no O_APPEND): what is written to the descriptor after the report comes
    after it (opened again to append, the report was written over; review)."""
    import os

    log = tmp_path / "role.log"
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    try:
        os.write(fd, b"before\n")
        write_json(Path(f"/proc/self/fd/{fd}"), {"run": 1})
        os.write(fd, b"after\n")
    finally:
        os.close(fd)
    assert log.read_text() == 'before\n{\n  "run": 1\n}\nafter\n'


@pytest.mark.skipif(not Path("/dev/shm").is_dir(), reason="no /dev/shm")
def test_a_file_under_dev_shm_is_replaced_not_appended_to(tmp_path):
    import tempfile

    with tempfile.TemporaryDirectory(dir="/dev/shm") as d:
        path = Path(d) / "r.json"
        write_json(path, {"run": 1})
        write_json(path, {"run": 2})
        assert json.loads(path.read_text()) == {"run": 2}
