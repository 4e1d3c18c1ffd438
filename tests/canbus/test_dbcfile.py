"""DBC files parsed once per file content, each caller with its own copy."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from dphil.canbus import dbcfile
from dphil.canbus.codec import Codec
from dphil.errors import DbcError
from dphil.resources import dbc_path


def test_each_caller_gets_its_own_copy_of_one_parse(tmp_path: Path) -> None:
    path = tmp_path / "a.dbc"
    path.write_bytes(dbc_path().read_bytes())
    a, b = dbcfile.load_dbc(path), dbcfile.load_dbc(path)
    assert a is not b and [m.name for m in a.messages] == [m.name for m in b.messages]
    a.messages.pop()  # one caller's change is not seen by the next
    assert len(dbcfile.load_dbc(path).messages) == len(b.messages) == len(a.messages) + 1


def test_an_edited_file_is_parsed_again(tmp_path: Path) -> None:
    path = tmp_path / "a.dbc"
    text = dbc_path().read_text()
    path.write_text(text)
    before = {m.name for m in dbcfile.load_dbc(path).messages}
    path.write_text(text.replace("BO_ ", "BO_ ", 1).replace("Cmd_p1", "Cmd_q1"))
    st = path.stat()  # the same size; time stamps put back as they were: only the bytes tell
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    after = {m.name for m in dbcfile.load_dbc(path).messages}
    assert "Cmd_p1" in before and "Cmd_q1" in after and "Cmd_p1" not in after


def test_threads_share_the_cache_without_errors(tmp_path: Path) -> None:
    from concurrent.futures import ThreadPoolExecutor

    text = dbc_path().read_text()
    paths = []
    for i in range(dbcfile.KEEP + 4):  # more contents than are kept: evictions race
        paths.append(tmp_path / f"{i}.dbc")
        paths[-1].write_text(text + f"\nCM_ \"copy {i}\";\n")
    with ThreadPoolExecutor(max_workers=8) as pool:
        dbs = list(pool.map(dbcfile.load_dbc, paths * 2))
    assert all(len(db.messages) == len(dbs[0].messages) for db in dbs)
    assert len(dbcfile._parsed) <= dbcfile.KEEP


def test_missing_and_bad_files_fail_as_before(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        dbcfile.load_dbc(tmp_path / "none.dbc")
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ not a dbc\n")
    with pytest.raises(DbcError, match=r"bad\.dbc: not a valid DBC"):
        Codec.from_dbc(bad)
    with pytest.raises(DbcError, match=r"bad\.dbc: not a valid DBC"):
        Codec.from_dbc(bad)  # a failed parse is not kept


def test_codecs_of_one_content_share_the_generated_code_and_an_edit_regenerates(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from dphil.canbus import compiled

    made: list[str] = []
    generate = compiled._generate
    monkeypatch.setattr(compiled, "_generate",
                        lambda spec, delta: made.append(spec.name) or generate(spec, delta))
    path = tmp_path / "a.dbc"
    text = dbc_path().read_text() + f'\nCM_ "{tmp_path}";\n'  # a content no test has had
    path.write_text(text)
    a = Codec.from_dbc(path)
    assert "Cmd_p1" in made  # a content not seen before: generated
    made.clear()
    b = Codec.from_dbc(path)
    assert a.db is not b.db and a.db.messages[0] is not b.db.messages[0]  # own databases
    assert made == [] and a.sources == b.sources  # nothing generated again
    line = ' SG_ PitchRatio : 16|16@1- (3.051850947599719e-05,0) [-1|1] "" ECU1'
    assert text.count(line) >= 1
    coarser = line.replace("3.051850947599719e-05", "6.103701895199438e-05")
    path.write_text(text.replace(line, coarser, 1))
    c = Codec.from_dbc(path)  # a coarser pitch ratio (the same size): generated again
    assert "Cmd_p1" in made
    assert c.sources["Cmd_p1"] != a.sources["Cmd_p1"] and "6.1037" in c.sources["Cmd_p1"]
    assert c.sources["Cmd_p2"] == a.sources["Cmd_p2"]
    assert Codec(c.db, compiled=True).sources == c.sources  # keyed by object, the same code


def test_two_messages_of_one_name_get_their_own_code(tmp_path: Path) -> None:
    """cantools takes a DBC naming two messages alike (it warns): each keeps its own ID."""
    from dphil.protocol.messages import Command

    path = tmp_path / "dup.dbc"
    path.write_text(dbc_path().read_text().replace("BO_ 258 Cmd_p2:", "BO_ 258 Cmd_p1:", 1))
    for _ in range(2):  # the second from the shared code
        codec = Codec.from_dbc(path)
        frames = {ch: codec.encode(Command(ch, 0.5)) for ch in ("p1", "p2")}
        assert {ch: f.arbitration_id for ch, f in frames.items()} == {"p1": 0x101, "p2": 0x102}
        assert frames["p1"].data != frames["p2"].data  # each with its own data ID in the CRC
