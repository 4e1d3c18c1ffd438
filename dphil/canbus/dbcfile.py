"""DBC files parsed once per process: cantools' parser takes about 30 ms for dphil.dbc, and a
run builds a codec for every node, the bus log and the monitor.

:func:`load_dbc` keeps the parsed database of a file (named by its resolved path, size and
modification time, so an edited file is parsed again) as a pickle, and gives every caller its
own copy (unpickling takes a quarter of the parse): a caller that changes its database changes
no one else's.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

__all__ = ["load_dbc"]

#: parsed files kept (a process rarely loads more than a vendor DBC and dphil.dbc)
KEEP = 8

_parsed: dict[tuple[str, int, int, bool], bytes] = {}


def load_dbc(path: str | Path, strict: bool = True) -> Any:
    """``cantools.database.load_file(path, strict=strict)``, parsed once per file version;
    raises what load_file raises."""
    import cantools

    p = Path(path)
    st = p.stat()  # FileNotFoundError, as load_file
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns, strict)
    blob = _parsed.get(key)
    if blob is not None:
        return pickle.loads(blob)
    db = cantools.database.load_file(str(p), strict=strict)
    try:
        blob = pickle.dumps(db, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception:
        return db
    if len(_parsed) >= KEEP:
        _parsed.pop(next(iter(_parsed)))
    _parsed[key] = blob
    return db
