"""JSON as dphil writes it (summary.json, busload.json, sweep.json, node reports): indented and
strict, so NaN or Infinity is never written (RFC 8259 has neither; many readers reject them):
a non-finite float, which means "no value", is written as null.  And :func:`whole_or_none`,
how every output file that must not be left cut is written (JSON, timeseries.npz, figures)."""

from __future__ import annotations

import contextlib
import glob
import json
import math
import os
import re
import secrets
import stat
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from dphil.errors import naming


def strict(data: Any) -> Any:
    """``data`` with every non-finite float replaced by None (in dicts, lists, tuples)."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: strict(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [strict(v) for v in data]
    return data


def dumps(data: Any, indent: int | None = 2) -> str:
    """``data`` as indented strict JSON (non-finite floats as null)."""
    return json.dumps(strict(data), indent=indent, sort_keys=False, allow_nan=False)


@contextlib.contextmanager
def whole_or_none(path: Path) -> Iterator[Path]:
    """Yields a new ``.part`` file beside ``path`` to write; renamed to ``path`` when the block
    completes, removed whatever happens: a stop or a full disk leaves no cut file.  An OSError
    names ``path``.  A symlink keeps pointing where it did (the file it points to is
    replaced), and a path that is not a regular file (``/dev/null``, a FIFO, ``/dev/stdout``)
    is written through as it is, never replaced."""
    fd = _descriptor(str(path))
    if fd is not None:  # /dev/stdout, /dev/fd/3: this process's open file
        yield from _through_descriptor(Path(path), fd)
        return
    target = _regular_target(Path(path))
    if target is None:  # a FIFO, a device: written through
        with naming(path):
            yield Path(path)
        return
    # a name of its own (never a .part of the user's), made before the try and created only
    # inside it: a stop signal anywhere leaves no part behind
    part = target.with_name(f"{target.name}.{secrets.token_hex(4)}.part")
    try:
        with naming(path):
            yield part
            os.replace(part, target)
    except OSError as exc:  # the part's own error (its open) names the output
        if exc.filename == str(part):
            exc.filename = str(path)
        raise
    finally:
        part.unlink(missing_ok=True)


def part_files(directory: Path, name: str) -> list[Path]:
    """The parts :func:`whole_or_none` left of output ``name`` in ``directory``: only a writer
    that was killed leaves one (``NAME.<random>.part``; ``NAME.part`` of earlier versions)."""
    return [*directory.glob(f"{glob.escape(name)}.part"),
            *directory.glob(f"{glob.escape(name)}.*.part")]


_FD_PATH = re.compile(r"/(?:dev|proc/self|proc/(\d+))/fd/(\d+)")


def _descriptor(path: str) -> int | None:
    """The descriptor of this process that ``path`` names (/dev/stdout, /dev/stderr,
    /dev/fd/N, /proc/self/fd/N, /proc/PID/fd/N of this process), or None."""
    if path in ("/dev/stdout", "/dev/stderr"):
        return 1 if path == "/dev/stdout" else 2
    m = _FD_PATH.fullmatch(path)
    if m is None or (m.group(1) is not None and int(m.group(1)) != os.getpid()):
        return None
    return int(m.group(2))


def _through_descriptor(path: Path, fd: int) -> Iterator[Path]:
    """Written to a temporary part, then to descriptor ``fd`` itself, whole: ``/dev/stdout``
    redirected to a file is that file, opened by the shell for this process (``>`` or ``>>``).
    Renamed over, or opened again with truncation, it lost what it held and what the process
    wrote to it before; opened again to append, later writes to the descriptor (whose offset
    did not move) wrote over it."""
    with tempfile.TemporaryDirectory(prefix="dphil-") as tmp, naming(path):
        part = Path(tmp) / "part"
        yield part
        for stream in (sys.stdout, sys.stderr):  # what they hold goes first
            with contextlib.suppress(OSError, ValueError, AttributeError):
                stream.flush()
        data = memoryview(part.read_bytes())
        while data:
            data = data[os.write(fd, data):]


def _regular_target(path: Path) -> Path | None:
    """The file that writing ``path`` replaces (where a symlink points), or None if ``path``
    is something other than a regular file, to be written through."""
    try:
        mode = os.stat(path).st_mode  # through symlinks
    except FileNotFoundError:
        mode = None  # a new file (or a symlink to one)
    except OSError:
        return path  # (its error comes when it is written, naming it)
    if mode is not None and not stat.S_ISREG(mode):
        return None
    return Path(os.path.realpath(path))


def write_text(path: str | Path, text: str) -> Path:
    """``text`` to ``path`` (UTF-8), whole or not at all (:func:`whole_or_none`)."""
    path = Path(path)
    with whole_or_none(path) as part:
        part.write_text(text, encoding="utf-8")
    return path


def write_json(path: Path, data: Any) -> Path:
    """Write ``data`` to ``path`` as indented strict JSON, whole or not at all."""
    with whole_or_none(path) as part:
        part.write_text(dumps(data) + "\n")
    return path
