"""The reader registry, ASC frames shorter than their DLC, paths that are not logs, the schema."""

from __future__ import annotations

import json
from pathlib import Path

import can
import pytest
from can.io.player import MESSAGE_READERS

from dphil.busload.meter import (
    READERS,
    BusLoadMeter,
    Names,
    analyse_log,
    read_asc,
    read_blf,
    read_candump,
    read_with_python_can,
    reader_for,
)
from dphil.busload.report import to_json
from dphil.canbus.codec import Codec
from dphil.canbus.framebits import frame_bits
from dphil.errors import LogFormatError
from dphil.protocol.messages import Command, SimSync
from dphil.resources import dbc_path

# --- the registry ------------------------------------------------------------------------------


def test_one_registry_dphil_readers_over_python_cans() -> None:
    assert set(MESSAGE_READERS) <= set(READERS)  # every format python-can reads
    assert READERS[".log"] is read_candump
    assert READERS[".asc"] is read_asc
    assert READERS[".blf"] is read_blf
    for suffix in set(MESSAGE_READERS) - {".log", ".asc", ".blf"}:
        assert READERS[suffix] is read_with_python_can, suffix
    assert reader_for(Path("x/RUN.LOG")) is read_candump  # case-insensitive
    assert reader_for(Path("a.b.asc")) is read_asc  # the last suffix counts


@pytest.mark.parametrize("name", ["run.txt", "run", "run.log.bak"])
def test_unknown_format_is_refused_naming_file_and_known_formats(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_text("(1.0) vcan0 101#00\n")
    with pytest.raises(LogFormatError) as info:
        analyse_log(path)
    text = str(info.value)
    assert text.startswith(f"{path}: unknown log format")
    assert ".log" in text and ".blf" in text and ".asc" in text


def test_csv_goes_through_python_can(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    msgs = [
        can.Message(timestamp=i * 0.1, arbitration_id=0x101, is_extended_id=False, data=bytes([i]))
        for i in range(5)
    ]
    with can.Logger(str(path)) as writer:
        for m in msgs:
            writer.on_message_received(m)
    meter = analyse_log(path)
    assert meter.frames == 5 and meter.bad_lines == 0
    total = meter.report().data["total"]["bits"]
    assert total == sum(frame_bits(0x101, bytes([i])) for i in range(5))


# --- paths that are not log files ---------------------------------------------------------------


def test_directory_says_is_a_directory(tmp_path: Path) -> None:
    folder = tmp_path / "run.log"
    folder.mkdir()
    with pytest.raises(IsADirectoryError, match="is a directory") as info:
        analyse_log(folder)
    assert str(folder) in str(info.value) and "not found" not in str(info.value)


def test_missing_file_says_not_found(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"log file not found: .*gone\.blf"):
        analyse_log(tmp_path / "gone.blf")


def test_dbc_directory_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="is a directory"):
        Names.from_dbc(tmp_path)


# --- ASC --------------------------------------------------------------------------------------


def _asc(path: Path, n: int = 10) -> tuple[list[str], int]:
    msgs = [
        can.Message(timestamp=0.1 * i, arbitration_id=0x101, is_extended_id=False, data=bytes(8))
        for i in range(n)
    ]
    with can.Logger(str(path)) as writer:
        for m in msgs:
            writer.on_message_received(m)
    lines = path.read_text().splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.strip()[:1].isdigit())
    return lines, first


@pytest.mark.parametrize(
    ("line", "dlc", "n"),
    [
        ("   0.650000 1  101             Rx   d 8 00 11 22", 8, 3),
        ("   0.650000 1  101             Rx   d 4 00", 4, 1),
        ("   0.650000 1  101             Rx   d 1", 1, 0),
    ],
)
def test_asc_frame_shorter_than_its_dlc_is_a_bad_line(
    tmp_path: Path, line: str, dlc: int, n: int
) -> None:
    path = tmp_path / "short.asc"
    lines, first = _asc(path)
    lines.insert(first + 6, line)
    path.write_text("\n".join(lines) + "\n")
    meter = analyse_log(path)
    assert meter.frames == 10 and meter.bad_lines == 1
    total = meter.report().data["total"]["bits"]
    assert total == 10 * frame_bits(0x101, bytes(8))  # the short one is not counted
    assert meter.bad_line_examples[0].startswith(f"{path}:{first + 7}: ")
    assert f"DLC {dlc} but {n} data bytes" in meter.bad_line_examples[0]


def test_asc_remote_frame_is_not_short(tmp_path: Path) -> None:
    path = tmp_path / "r.asc"
    with can.Logger(str(path)) as writer:
        writer.on_message_received(
            can.Message(timestamp=0.0, arbitration_id=0x55, is_remote_frame=True, dlc=6)
        )
    meter = analyse_log(path)
    assert meter.frames == 1 and meter.bad_lines == 0


def test_asc_huge_bad_line_is_cut(tmp_path: Path) -> None:
    path = tmp_path / "huge.asc"
    lines, first = _asc(path)
    lines.insert(first + 2, "   0.150000 1  101             Rx   d 8 " + "ZZ " * 3_000_000)
    path.write_text("\n".join(lines) + "\n")
    meter = analyse_log(path)
    assert meter.frames == 10 and meter.bad_lines == 1
    assert len(meter.bad_line_examples[0]) < 400


# --- busload.json keeps its schema ---------------------------------------------------------------

TOP = [
    "bitrate", "data_bitrate", "stuffing", "stuffing_model", "fd_model", "windows_s", "sources",
    "start_s", "duration_s", "total", "operational", "sim_only", "error_frames", "bad_lines",
    "bad_line_examples", "listener_errors", "listener_error_examples", "ids", "channels",
    "timeline",
]  # fmt: skip
TOTALS = ["frames", "bits", "frames_per_s", "load_pct", "peak_load_pct", "peak"]
ID_ROW = [
    "arbitration_id", "id_hex", "extended", "name", "channel", "sim_only", "frames", "bits",
    "frames_per_s", "load_pct", "peak", "interval_s", "peak_load_pct",
]  # fmt: skip
CHANNEL_ROW = [
    "channel", "ids", "frames", "bits", "sim_only", "frames_per_s", "load_pct", "peak",
    "peak_load_pct", "interval_s",
]  # fmt: skip
COMMAND = ["TC", "TTI_min_s", "TTI_max_s"]
INTERVAL = ["min", "mean", "max", "jitter_s", "jitter_pp_s"]


def test_json_schema_is_unchanged(tmp_path: Path) -> None:
    codec = Codec.from_dbc()
    meter = BusLoadMeter(windows=(0.2, 1.0), names=Names.from_dbc(dbc_path()))
    for k in range(20):
        meter.on_message_received(codec.encode(SimSync(k), timestamp=0.1 * k))
        meter.on_message_received(codec.encode(Command("p1", 0.0), timestamp=0.1 * k + 0.01))
    meter.bad_line("x.log:1", "bad")
    data = json.loads(to_json(meter.report().data))
    assert list(data) == TOP
    for key in ("total", "operational", "sim_only"):
        assert list(data[key]) == TOTALS
        assert list(data[key]["peak"]) == ["0.2s", "1s"]
        assert list(data[key]["peak"]["1s"]) == ["load_pct", "start_s", "bits"]
    rows = {r["channel"]: r for r in data["ids"]}
    assert list(rows["p1"]) == ID_ROW + COMMAND and list(rows["sync"]) == ID_ROW
    assert list(rows["p1"]["interval_s"]) == INTERVAL
    assert list(rows["p1"]["peak"]) == ["0.2s", "1s"]
    chans = {c["channel"]: c for c in data["channels"]}
    assert list(chans["p1"]) == CHANNEL_ROW + COMMAND and list(chans["sync"]) == CHANNEL_ROW
    assert list(data["timeline"]) == ["bin_s", "load_pct"]
    assert data["bad_lines"] == 1 and data["bad_line_examples"] == ["x.log:1: bad"]


def test_asc_frame_line_python_can_skips_is_a_bad_line(tmp_path: Path) -> None:
    """python-can's ASC reader passes over a frame line it cannot parse (a corrupt timestamp)
    without a word; dphil counts it as a bad line with its line number, and no other line."""
    path = tmp_path / "t.asc"
    path.write_text(
        "date Mon Dec 15 10:00:00.000 am 2026\nbase hex  timestamps absolute\n"
        "internal events logged\nBegin Triggerblock Mon Dec 15 10:00:00.000 am 2026\n"
        "   0.000000 Start of measurement\n"
        "   0.050000 1  120             Rx   d 2 50 00\n"
        "   0.0600x0 1  120             Rx   d 2 50 00\n"
        "   0.070000 1  121             Rx   d 8 01 02 03 04 05 06 07 08\n"
        "   0.090000 1 Statistic: D 1 R 0 XD 0 XR 0 E 0 O 0 B 0.10%\n"
        "End TriggerBlock\n")
    meter = analyse_log(path)
    assert meter.frames == 2 and meter.bad_lines == 1
    assert meter.bad_line_examples[0].startswith(f"{path}:7:")


@pytest.mark.parametrize("cut", [" 1.4", "   0.950000 1  101", "   0.950000 1  101   Rx   d 8 0",
                                 # cut inside its last byte: "0" of "00" would read as 0x00
                                 "   0.950000 1  101   Rx   d 2 01 0"])
def test_asc_cut_short_is_said_and_its_last_line_counted(tmp_path: Path, cut: str) -> None:
    """A copy cut off inside its last frame line, without ``End TriggerBlock``: the cut line
    is a bad line and the log is incomplete (exit 3); it was read as whole, without a word."""
    path = tmp_path / "cut.asc"
    lines, _ = _asc(path)
    body = [ln for ln in lines if not ln.startswith("End TriggerBlock")]
    path.write_text("\n".join(body) + "\n" + cut)
    meter = analyse_log(path)
    assert meter.frames == 10 and meter.incomplete_sources == [str(path)]
    assert meter.bad_lines == 2  # the cut line (short of its DLC, or cut inside) and the end
    assert meter.bad_line_examples[0].startswith(f"{path}:{len(body) + 1}:")
    path.write_text("\n".join(body) + "\n")  # cut at a line's end: incomplete only
    meter = analyse_log(path)
    assert meter.frames == 10 and meter.bad_lines == 1 and meter.incomplete_sources


def test_asc_cut_after_an_event_line_says_only_the_cut(tmp_path: Path) -> None:
    """The line before a cut one is complete (an event, no frame): not reported as cut."""
    path = tmp_path / "ev.asc"
    path.write_text("date Mon Dec 15 10:00:00.000 am 2026\nbase hex  timestamps absolute\n"
                    "internal events logged\nBegin Triggerblock Mon Dec 15 10:00:00.000 am 2026\n"
                    "   0.000000 Start of measurement\n   0.050000 1  120   Rx   d 2 50")
    meter = analyse_log(path)
    assert meter.frames == 0 and meter.bad_lines == 2
    assert meter.bad_line_examples[0].startswith(f"{path}:6:")
