"""Traces streamed to ``.npy`` files while a run goes on: a run of any length holds about two
chunks of its traces in memory (issue 12, item "memory per simulated second")."""

from __future__ import annotations

import contextlib
import errno
import mmap
import os
import shutil
import tempfile
import threading
import weakref
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, BinaryIO

import numpy as np

from dphil.errors import naming
from dphil.protocol.node import Node

#: Steps of traces a :class:`TraceSpool` keeps in memory at a time (about 2.7 MB for the
#: paper's loop); earlier steps are on disk.
CHUNK_STEPS = 4096


class TraceFiles(Mapping[str, np.ndarray]):
    """A run's traces on disk: one ``.npy`` file per ``node.column``; ``files[key]`` reads that
    column into memory (a new array each time), so only the columns in use are held.

    Temporary traces are files already unlinked (held open here), so the disk space comes
    back when this object goes (or on :meth:`cleanup`), even if the process is killed."""

    def __init__(self, directory: Path, files: dict[str, BinaryIO], temporary: bool) -> None:
        self.directory = directory
        self.temporary = temporary
        self._files = dict(files)
        self._lock = threading.Lock()  # one reader of the (shared) file offsets at a time
        self._finalizer = weakref.finalize(self, _close_all, list(self._files.values()))

    def copy_to(self, key: str, dst: IO[bytes], chunk_bytes: int = 1 << 22) -> None:
        """Write column ``key``'s ``.npy`` bytes (header and data) to ``dst``."""
        with self._lock:
            fh = self._files[key]
            fh.seek(0)
            shutil.copyfileobj(fh, dst, chunk_bytes)

    def read_at(self, key: str, offset: int, nbytes: int) -> bytes:
        """Up to ``nbytes`` of column ``key``'s ``.npy`` bytes (header and data) from
        ``offset``."""
        with self._lock:
            fh = self._files[key]
            fh.seek(offset)
            return fh.read(nbytes)

    def size(self, key: str) -> int:
        """Bytes of column ``key``'s ``.npy`` (header and data)."""
        with self._lock:
            return os.fstat(self._files[key].fileno()).st_size

    def __getitem__(self, key: str) -> np.ndarray:
        with self._lock:
            fh = self._files[key]
            fh.seek(0)
            return np.load(fh)

    def __iter__(self) -> Iterator[str]:
        return iter(self._files)

    def __len__(self) -> int:
        return len(self._files)

    def cleanup(self) -> None:
        """Close the files now (a temporary run's are gone then)."""
        self._finalizer()


def _close_all(files: list[BinaryIO]) -> None:
    for fh in files:
        fh.close()


class _Column:
    """One trace column: a ``.npy`` file mapped into memory (shared), so what a node writes
    goes to the file; pages behind the run are dropped from the process as it advances.  A
    temporary column's file is unlinked at once and lives as long as its file object."""

    def __init__(self, path: Path, n_steps: int, width: int, temporary: bool) -> None:
        shape = (n_steps, width) if width > 1 else (n_steps,)
        self.path = path
        self.row_bytes = 8 * width
        self.file: BinaryIO = open(path, "wb+")  # noqa: SIM115 (held by TraceFiles)
        if temporary:
            os.unlink(path)
        fh = self.file
        np.lib.format.write_array_header_1_0(
            fh, {"descr": "<f8", "fortran_order": False, "shape": shape})
        self.offset = fh.tell()
        fh.truncate(self.offset + n_steps * self.row_bytes)  # sparse until reserved
        fh.flush()
        self.mm = mmap.mmap(fh.fileno(), 0)
        self.array: np.ndarray | None = np.ndarray(shape, dtype="<f8", buffer=self.mm,
                                                   offset=self.offset)
        self.released = 0  # bytes of the mapping already dropped from memory

    def release(self, rows: int) -> None:
        """Drop the pages of rows ``< rows`` from this process; they stay in the file."""
        end = (self.offset + rows * self.row_bytes) // mmap.PAGESIZE * mmap.PAGESIZE
        if end > self.released and _DONTNEED is not None:
            self.mm.madvise(_DONTNEED, self.released, end - self.released)
        self.released = max(self.released, end)

    def close(self) -> None:
        self.array = None
        with contextlib.suppress(BufferError):  # a view is still held: the mapping goes with it
            self.mm.close()


_DONTNEED: int | None = getattr(mmap, "MADV_DONTNEED", None)


def _reserve(fd: int, offset: int, nbytes: int) -> None:
    """The disk space of rows about to be written, taken now: a mapped file whose blocks
    cannot be allocated when a row is written kills the process with SIGBUS, without a word.
    Raises OSError (ENOSPC, EDQUOT, EIO, ...); a file system that cannot reserve space
    (EOPNOTSUPP and the like) leaves the file sparse, as before."""
    if nbytes <= 0 or not hasattr(os, "posix_fallocate"):
        return
    try:
        os.posix_fallocate(fd, offset, nbytes)
    except OSError as exc:
        if exc.errno not in (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
            raise


class TraceSpool:
    """Streams node traces to ``.npy`` files (one per ``node.column``) while a run goes on.

    The nodes keep writing ``trace[name][k]`` into arrays of the run's full length, as with
    in-memory traces, but each array is a shared mapping of its file: :meth:`turn`, called
    before step k at every ``chunk_steps``-th step, fills the next chunk with NaN ("not
    written", as :meth:`Node.allocate_trace`) and drops the pages of the rows before k - 1
    from memory (a node writes row k in step k; the plant writes tau of row k - 1 in step k).
    So a run holds about two chunks of traces in memory, whatever its length.
    """

    def __init__(self, n_steps: int, directory: str | Path | None = None,
                 chunk_steps: int = CHUNK_STEPS) -> None:
        self.temporary = directory is None  # then the files are unlinked as they are made
        self.directory = (Path(tempfile.mkdtemp(prefix="dphil-traces-")) if directory is None
                          else Path(directory))
        self.directory.mkdir(parents=True, exist_ok=True)
        self.n_steps = n_steps
        self.chunk_steps = max(1, chunk_steps)
        self._columns: dict[str, _Column] = {}
        self._nodes: list[Node] = []
        self.next_turn = 0  # the step before which turn() must be called

    def _column(self, key: str, n_steps: int, width: int) -> np.ndarray:
        path = self.directory / f"{key}.npy"
        with naming(path):  # a file size limit (EFBIG), say
            col = _Column(path, n_steps, width, self.temporary)
        self._columns[key] = col
        assert col.array is not None
        return col.array

    def start(self, node: Node) -> None:
        """``node.start(n_steps)``, its trace arrays allocated on the spool's files."""

        def allocate(n_steps: int, columns: dict[str, int]) -> None:
            node.trace = {name: self._column(f"{node.name}.{name}", n_steps, width)
                          for name, width in columns.items()}

        node.__dict__["allocate_trace"] = allocate  # this node's Node.allocate_trace
        try:
            node.start(self.n_steps)
        finally:
            del node.__dict__["allocate_trace"]
        for name, arr in list(node.trace.items()):  # a trace made some other way: copied
            key = f"{node.name}.{name}"
            col = self._columns.get(key)
            if col is None or col.array is not arr:
                new = self._column(key, len(arr), arr.shape[1] if arr.ndim > 1 else 1)
                new[...] = arr
                node.trace[name] = new
        self._nodes.append(node)

    def turn(self, k: int) -> None:
        """Before step ``k``: take the disk space of the chunk from k (a chunk at a time, so
        that a full disk is an error naming the spool and a stopped run holds what it reached),
        NaN-fill it, drop rows before k - 1 from memory."""
        end = min(self.n_steps, k + self.chunk_steps)
        for key, col in self._columns.items():
            assert col.array is not None
            try:
                _reserve(col.file.fileno(), col.offset + k * col.row_bytes,
                         (end - k) * col.row_bytes)
            except OSError as exc:
                total = sum(c.row_bytes for c in self._columns.values()) * self.n_steps
                raise OSError(exc.errno, f"no room for the run's traces in {self.directory} "
                                         f"({total:,} bytes in all; at step {k}, {key}): "
                                         f"{exc.strerror}") from None
            col.array[k:end] = np.nan
            col.release(k - 1)
        self.next_turn = end

    def discard(self) -> None:
        """After a failed run: unmap and close (a temporary run's files are gone then)."""
        for node in self._nodes:
            node.trace = {}
        for col in self._columns.values():
            col.close()
            col.file.close()
        if self.temporary:
            shutil.rmtree(self.directory, ignore_errors=True)

    def close(self) -> TraceFiles:
        """After the run (and ``finish``): every page to the file; the traces on disk."""
        for node in self._nodes:
            node.trace = {}
        for col in self._columns.values():
            col.release(self.n_steps)
            col.close()
        if self.temporary:  # its files are unlinked already
            shutil.rmtree(self.directory, ignore_errors=True)
        return TraceFiles(self.directory, {k: c.file for k, c in self._columns.items()},
                          self.temporary)
