"""JSON as dphil writes it (dphil.jsonio): strict, and never an empty or cut file."""

from __future__ import annotations

import json
import math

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
