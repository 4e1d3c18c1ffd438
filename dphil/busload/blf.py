"""BLF integrity: what python-can's BLFReader read against what the file header declares.

Why: python-can's reader stops quietly at the end of what it can read, so a BLF file cut at
half, or with a container whose size field is wrong, gave half (or 91 %) of the frames and no
warning.  The file header states the file size and the object count (written when the logger
stops); :func:`check` compares them with the file and with the records read, and on a
mismatch walks the containers (:func:`scan`) to tell other object types (not frames, nothing
lost) from a truncated or corrupt file, and to say where.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

from can.io.blf import (
    FILE_HEADER_STRUCT,
    LOG_CONTAINER,
    LOG_CONTAINER_STRUCT,
    NO_COMPRESSION,
    OBJ_HEADER_BASE_STRUCT,
    ZLIB_DEFLATE,
)

_BASE = OBJ_HEADER_BASE_STRUCT.size  # "LOBJ", header size, version, object size, type
_SIZE = struct.Struct("<L")


class _Corrupt(Exception):
    """A structural problem found while walking the file (the message says where)."""


@dataclass(frozen=True, slots=True)
class BlfHeader:
    """The counts a BLF file header declares."""

    header_size: int
    file_size: int
    object_count: int


@dataclass(slots=True)
class BlfScan:
    """What walking the file found: objects inside containers, containers, the first problem."""

    objects: int = 0
    containers: int = 0
    problem: str | None = None


def read_header(path: Path) -> BlfHeader:
    """The file header's sizes and counts; ValueError if there is no BLF header."""
    with path.open("rb") as fh:
        raw = fh.read(FILE_HEADER_STRUCT.size)
    if len(raw) < FILE_HEADER_STRUCT.size:
        raise ValueError(f"file is {len(raw)} bytes, a BLF header needs {FILE_HEADER_STRUCT.size}")
    fields = FILE_HEADER_STRUCT.unpack(raw)
    if fields[0] != b"LOGG":
        raise ValueError(f"no BLF signature (starts with {fields[0]!r}, expected b'LOGG')")
    return BlfHeader(header_size=fields[1], file_size=fields[10], object_count=fields[12])


def _container_data(body: bytes, offset: int) -> bytes:
    """The uncompressed bytes of a log container whose object starts at ``offset``."""
    where = f"container at byte {offset}"
    if len(body) < LOG_CONTAINER_STRUCT.size:
        raise _Corrupt(f"{where}: too short for a container header")
    method, declared = LOG_CONTAINER_STRUCT.unpack_from(body)
    payload = body[LOG_CONTAINER_STRUCT.size :]
    if method == NO_COMPRESSION:
        data = bytes(payload)
    elif method == ZLIB_DEFLATE:
        z = zlib.decompressobj()
        try:
            data = z.decompress(payload)
        except zlib.error as exc:
            raise _Corrupt(f"{where}: compressed data corrupt ({exc})") from None
        if not z.eof:
            raise _Corrupt(f"{where}: compressed data cut short")
        if z.unused_data.strip(b"\0"):
            raise _Corrupt(f"{where}: size field covers {len(z.unused_data)} bytes past its data")
    else:
        raise _Corrupt(f"{where}: unknown compression method {method}")
    if len(data) != declared:
        raise _Corrupt(f"{where}: holds {len(data)} bytes, its header says {declared}")
    return data


class _Inner:
    """Counts the objects in the stream of container contents (an object may span two)."""

    def __init__(self) -> None:
        self.objects = 0
        self.tail = b""
        self.offset = 0  # uncompressed offset of ``tail``

    def feed(self, data: bytes) -> None:
        buf = self.tail + data
        pos = 0
        while True:
            i = buf.find(b"LOBJ", pos, pos + 8)
            if i < 0:
                if pos + 8 > len(buf):
                    break
                raise _Corrupt(f"no object at uncompressed offset {self.offset + pos}")
            if i + _BASE > len(buf):
                pos = i
                break
            size = _SIZE.unpack_from(buf, i + 8)[0]
            if size < _BASE:
                raise _Corrupt(f"object of {size} bytes at uncompressed offset {self.offset + i}")
            if i + size > len(buf):
                pos = i
                break
            self.objects += 1
            pos = i + size
        self.tail = buf[pos:]
        self.offset += pos

    def finish(self) -> None:
        if b"LOBJ" in self.tail:
            raise _Corrupt(f"last object cut short at uncompressed offset {self.offset}")


def _walk(path: Path, header: BlfHeader, out: BlfScan) -> None:
    inner = _Inner()
    with path.open("rb") as fh:
        fh.seek(header.header_size)
        while base := fh.read(_BASE):
            offset = fh.tell() - len(base)
            if len(base) < _BASE:
                raise _Corrupt(f"object header cut short at byte {offset}")
            signature, _, _, size, kind = OBJ_HEADER_BASE_STRUCT.unpack(base)
            if signature != b"LOBJ" or size < _BASE:
                raise _Corrupt(f"no valid object at byte {offset}")
            body = fh.read(size - _BASE)
            if len(body) < size - _BASE:
                raise _Corrupt(
                    f"object at byte {offset} declares {size} bytes, the file ends after "
                    f"{_BASE + len(body)}"
                )
            fh.read(size % 4)  # padding, as python-can's reader and writer
            if kind == LOG_CONTAINER:
                out.containers += 1
                inner.feed(_container_data(body, offset))
            else:
                out.objects += 1
            out.objects += inner.objects
            inner.objects = 0
    inner.finish()


def scan(path: Path, header: BlfHeader) -> BlfScan:
    """Walk every container: count the objects and find the first structural problem."""
    out = BlfScan()
    try:
        _walk(path, header, out)
    except _Corrupt as exc:
        out.problem = str(exc)
    return out


def check(path: Path, records: int, header: BlfHeader) -> str | None:
    """None if ``records`` read is all the file holds, else the warning to report."""
    problems = []
    actual = path.stat().st_size
    if header.file_size != actual:
        problems.append(f"file is {actual} bytes, header says {header.file_size}")
        if header.object_count == 0 and header.file_size <= header.header_size:
            problems.append("header never finalised: the logger did not stop")
    if records == header.object_count and not problems:
        return None
    found = scan(path, header)
    if found.problem:
        problems.append(found.problem)
    if not problems and header.object_count in (found.objects, found.objects + found.containers):
        return None  # the rest are objects other than frames (markers, texts, ...)
    detail = f" ({'; '.join(problems)})" if problems else ""
    return (
        f"{records} frames read, file header says {header.object_count}; truncated or corrupt"
        f"{detail}"
    )
