"""BLF files that hold less than their header declares: truncated, corrupt container sizes."""

from __future__ import annotations

import functools
import json
import random
import struct
import tempfile
from pathlib import Path

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dphil.busload.meter import analyse_log
from dphil.cli.main import main
from dphil.errors import LogFormatError

N = 3000
SENTENCE = "frames read, file header says"


def _messages(n: int = N, seed: int = 7) -> list[can.Message]:
    rnd = random.Random(seed)
    return [
        can.Message(
            timestamp=100.0 + 0.001 * i,
            arbitration_id=0x100 + i % 9,
            is_extended_id=False,
            data=rnd.randbytes(rnd.randrange(9)),
        )
        for i in range(n)
    ]


def _write(path: Path, msgs: list[can.Message], extra_objects: int = 0) -> Path:
    """A BLF of ``msgs`` in containers of 4 kB; ``extra_objects`` app-text objects (not frames)."""
    writer = can.BLFWriter(str(path), max_container_size=4096)
    for k, m in enumerate(msgs):
        writer.on_message_received(m)
        if k < extra_objects:
            writer._add_object(65, b"\0" * 16, m.timestamp)  # APP_TEXT: python-can skips it
    writer.stop()
    return path


def _containers(raw: bytes) -> list[tuple[int, int]]:
    """(offset, size) of each top-level object (all containers here)."""
    out, pos = [], 144
    while pos < len(raw):
        size = struct.unpack_from("<L", raw, pos + 8)[0]
        out.append((pos, size))
        pos += size + size % 4
    return out


@functools.cache
def _full_bytes() -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        return _write(Path(tmp) / "full.blf", _messages()).read_bytes()


@pytest.fixture
def full() -> bytes:
    return _full_bytes()


def _warning(meter: object) -> str:
    found = [x for x in meter.bad_line_examples if SENTENCE in x]  # type: ignore[attr-defined]
    assert len(found) == 1, meter.bad_line_examples  # type: ignore[attr-defined]
    return found[0]


def test_intact_file_is_not_flagged(tmp_path: Path, full: bytes) -> None:
    path = tmp_path / "ok.blf"
    path.write_bytes(full)
    meter = analyse_log(path)
    assert meter.frames == N and meter.bad_lines == 0 and meter.incomplete_sources == []


def test_other_object_types_are_not_taken_for_lost_frames(tmp_path: Path) -> None:
    meter = analyse_log(_write(tmp_path / "text.blf", _messages(), extra_objects=40))
    assert meter.frames == N and meter.bad_lines == 0 and meter.incomplete_sources == []


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.floats(0.0, 1.0, exclude_max=True))
def test_truncated_anywhere_is_reported(tmp_path: Path, where: float) -> None:
    full = _full_bytes()
    cut = 144 + int(where * (len(full) - 144))
    path = tmp_path / "cut.blf"
    path.write_bytes(full[:cut])
    meter = analyse_log(path)
    assert meter.frames <= N  # cut in the last padding bytes: every frame, and still reported
    assert meter.incomplete_sources == [str(path)]
    text = _warning(meter)
    rejected = sum(":record " in x for x in meter.bad_line_examples)
    read = meter.frames + rejected  # records read (a rejected record is one too)
    assert text.startswith(f"{path}: {read} {SENTENCE} {N}; truncated or corrupt")
    assert f"file is {cut} bytes, header says {len(full)}" in text


def test_half_file_gives_half_the_frames_and_says_so(tmp_path: Path, full: bytes) -> None:
    path = tmp_path / "half.blf"
    path.write_bytes(full[: len(full) // 2])
    meter = analyse_log(path)
    assert 0.4 * N < meter.frames < 0.6 * N
    assert meter.report().data["bad_lines"] >= 1
    assert f"{meter.frames} {SENTENCE} {N}" in _warning(meter)


def test_container_size_swallowing_the_last_container(tmp_path: Path, full: bytes) -> None:
    """python-can reads on without error and gives ~90 % of the frames: only the check sees it."""
    raw = bytearray(full)
    boxes = _containers(full)
    assert len(boxes) >= 5
    (pos, _), (last_pos, last_size) = boxes[-2], boxes[-1]
    struct.pack_into("<L", raw, pos + 8, last_pos + last_size + last_size % 4 - pos)
    path = tmp_path / "size.blf"
    path.write_bytes(bytes(raw))
    meter = analyse_log(path)
    assert 0.7 * N < meter.frames < N
    assert not any("reader stopped" in x for x in meter.bad_line_examples)
    text = _warning(meter)
    assert f"container at byte {pos}: size field covers" in text


def test_container_size_too_small(tmp_path: Path, full: bytes) -> None:
    raw = bytearray(full)
    pos, size = _containers(full)[1]
    struct.pack_into("<L", raw, pos + 8, size - 100)
    path = tmp_path / "small.blf"
    path.write_bytes(bytes(raw))
    meter = analyse_log(path)
    assert meter.frames < N and meter.incomplete_sources == [str(path)]
    assert f"container at byte {pos}" in _warning(meter)


def test_header_never_finalised(tmp_path: Path, full: bytes) -> None:
    raw = bytearray(full)
    struct.pack_into("<Q", raw, 16, 144)  # file size as written when the logger started
    struct.pack_into("<L", raw, 32, 0)  # object count likewise
    path = tmp_path / "crashed.blf"
    path.write_bytes(bytes(raw))
    meter = analyse_log(path)
    assert meter.frames == N
    text = _warning(meter)
    assert f"{N} {SENTENCE} 0" in text and "header never finalised" in text


@pytest.mark.parametrize("content", [b"", b"LOGG" + bytes(50), b"XXXX" + bytes(300)])
def test_not_a_blf_file(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad.blf"
    path.write_bytes(content)
    with pytest.raises(LogFormatError, match=r"bad\.blf: not a BLF file"):
        analyse_log(path)


def test_cli_truncated_blf_exit_status_and_json(
    tmp_path: Path, full: bytes, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "half.blf"
    path.write_bytes(full[: len(full) // 2])
    out = tmp_path / "r.json"
    assert main(["busload", str(path), "--json", str(out)]) == 3
    captured = capsys.readouterr()
    assert f"{SENTENCE} {N}; truncated or corrupt" in captured.err
    assert "bad lines: 1" in captured.out  # counted in the table
    data = json.loads(out.read_text())
    assert data["bad_lines"] == 1 and SENTENCE in data["bad_line_examples"][0]
    assert data["total"]["frames"] < N
