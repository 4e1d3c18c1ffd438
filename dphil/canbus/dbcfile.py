"""DBC files parsed once per process: cantools' parser takes about 30 ms for dphil.dbc, and a
run builds a codec for every node, the bus log and the monitor.

:func:`load_dbc` keeps the parsed database of each file content (its SHA-256, so any edit,
whatever it does to the file's size or time stamps, is parsed again) as a pickle, and gives
every caller its own copy (unpickling takes a quarter of the parse): a caller that changes its
database changes no one else's.
"""

from __future__ import annotations

import hashlib
import pickle
import threading
from pathlib import Path
from typing import Any

__all__ = ["ContentKey", "load_dbc", "load_dbc_keyed"]

#: parsed contents kept (a process rarely loads more than a vendor DBC and dphil.dbc)
KEEP = 8

#: what identifies a parsed content: the file's SHA-256, its suffix (the format) and strict
ContentKey = tuple[bytes, str, bool]

_parsed: dict[ContentKey, bytes] = {}
_lock = threading.Lock()


def _digest(path: Path) -> bytes:
    return hashlib.sha256(path.read_bytes()).digest()  # FileNotFoundError, as load_file


def load_dbc(path: str | Path, strict: bool = True) -> Any:
    """``cantools.database.load_file(path, strict=strict)``, parsed once per file content;
    raises what load_file raises."""
    return load_dbc_keyed(path, strict)[0]


def load_dbc_keyed(path: str | Path, strict: bool = True) -> tuple[Any, ContentKey | None]:
    """:func:`load_dbc` and the key of the content parsed: two databases of one key are equal
    (what is built from one, such as a codec's generated code, serves the other).  The key is
    None when the content cannot be kept (it changed while it was parsed, or cannot be
    pickled)."""
    import cantools

    p = Path(path)
    key = (_digest(p), p.suffix.lower(), strict)  # load_file reads the format from the suffix
    with _lock:
        blob = _parsed.get(key)
    if blob is not None:
        return pickle.loads(blob), key  # our own pickle, made in this process
    db = cantools.database.load_file(str(p), strict=strict)
    try:
        blob = pickle.dumps(db, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception:  # a database that cannot be pickled is parsed each time
        return db, None
    if _digest(p) != key[0]:  # changed while it was parsed: keep nothing
        return db, None
    with _lock:
        while len(_parsed) >= KEEP:
            del _parsed[next(iter(_parsed))]
        _parsed[key] = blob
    return db, key
