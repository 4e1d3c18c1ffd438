"""The report's rows per CAN ID and per channel, built a column at a time.

Why: a log with 20,000 IDs has 20,000 ID rows and as many channel rows (an ID without a DBC
entry is a channel of its own); built one row at a time, with a function call and a dozen
lookups each, they cost more than accounting a million frames.  Here every figure is first a
list (one ``tolist()`` per column) and each kind of dict is made by one comprehension over the
zipped columns; the values are exactly those of the row-at-a-time code (same float operations,
same Python types, same key order).
"""

from __future__ import annotations

from collections.abc import Sequence
from operator import itemgetter
from typing import TYPE_CHECKING, Any

import numpy as np

from dphil.busload.results import ChannelRow, IdRow, IntervalStats
from dphil.protocol.messages import CHANNELS

if TYPE_CHECKING:
    from dphil.busload.keys import KeyRegistry

#: the figures of some groups, one list per figure (see :func:`interval_columns`)
Columns = dict[str, Sequence[Any]]
_INTERVAL = ("min", "mean", "max", "jitter_s", "jitter_pp_s")


def peak_dicts(names: list[str], peak: np.ndarray) -> tuple[list[dict[str, float]], list[float]]:
    """(``{window key: peak load %}`` per row of ``peak`` (rows x windows), the value of the
    first key of each): as ``dict(zip(names, row))``, a repeated key keeping its last value."""
    cols = [peak[:, w].tolist() for w in range(len(names))]
    first = cols[max(w for w, name in enumerate(names) if name == names[0])]
    if len(names) == 1:
        (n0,) = names
        return [{n0: a} for a in cols[0]], first
    if len(names) == 2:
        n0, n1 = names
        return [{n0: a, n1: b} for a, b in zip(cols[0], cols[1], strict=True)], first
    return [dict(zip(names, row, strict=True)) for row in zip(*cols, strict=True)], first


def interval_columns(cols: Columns, some: np.ndarray, values: tuple[np.ndarray, ...]) -> None:
    """Put the inter-arrival figures (min, mean, max, jitter, peak-to-peak: ``values``) into
    ``cols`` as lists, None where a group has no inter-arrival time (``some`` false), and
    their dicts as ``cols["interval"]``."""
    flags = None if some.all() else some.tolist()
    for name, v in zip(_INTERVAL, values, strict=True):
        cols[name] = v.tolist() if flags is None else [
            x if ok else None for x, ok in zip(v.tolist(), flags, strict=True)]
    intervals: list[IntervalStats] = [
        {"min": a, "mean": b, "max": c, "jitter_s": d, "jitter_pp_s": e}
        for a, b, c, d, e in zip(*(cols[name] for name in _INTERVAL), strict=True)]
    cols["interval"] = intervals


def pick(seq: Sequence[Any], idx: np.ndarray) -> Sequence[Any]:
    """``[seq[i] for i in idx]`` at C speed (``seq`` itself where ``idx`` is 0, 1, ...)."""
    if len(idx) == len(seq) and bool((idx == np.arange(len(idx))).all()):
        return seq
    if len(idx) == 1:
        return [seq[int(idx[0])]]
    return itemgetter(*idx.tolist())(seq) if len(idx) else []


def id_rows(reg: KeyRegistry, keys: np.ndarray, cols: Columns) -> list[IdRow]:
    """One row for each of ``keys``, in that order; ``cols`` holds their figures and names in
    that order."""
    rows: list[IdRow] = [
        {"arbitration_id": a, "id_hex": h, "extended": e, "name": nm, "channel": ch,
         "sim_only": s, "frames": f, "bits": b, "frames_per_s": r, "load_pct": ld, "peak": p,
         "interval_s": iv, "peak_load_pct": p0}
        for a, h, e, nm, ch, s, f, b, r, ld, p, iv, p0 in zip(
            cols["arb"], cols["id_hex"], cols["ext"], cols["name"], cols["channel"], cols["sim"],
            cols["frames"], cols["bits"], cols["rate"], cols["load"], cols["peak"],
            cols["interval"], cols["peak_first"], strict=True)]
    commands = [reg.channel_of(name) for name in CHANNELS]
    at = np.empty(len(keys), dtype=np.intp)
    at[keys] = np.arange(len(keys))
    for k in [k for c in commands if c is not None for k in reg.members(c)]:
        row = rows[at[k]]
        row["TC"] = row["frames"]
        row["TTI_min_s"] = row["interval_s"]["min"]
        row["TTI_max_s"] = row["interval_s"]["max"]
    return rows


def single_id_channels(cols: Columns, rows: np.ndarray) -> list[ChannelRow]:
    """One channel row for each of the ID rows ``rows`` (positions in ``cols``, the columns of
    the ID rows), with that ID's figures (the ``peak`` and ``interval_s`` dicts are the ID
    row's): right for the channels of one ID."""
    names = ("channel", "sim", "arb", "frames", "bits", "rate", "load", "peak", "peak_first",
             "interval")
    out: list[ChannelRow] = [
        {"channel": ch, "ids": [a], "frames": f, "bits": b, "sim_only": s,
         "frames_per_s": r, "load_pct": ld, "peak": p, "peak_load_pct": p0, "interval_s": iv}
        for ch, s, a, f, b, r, ld, p, p0, iv in zip(
            *(pick(cols[name], rows) for name in names), strict=True)]
    return out


def add_command_figures(reg: KeyRegistry, channels: list[ChannelRow],
                        order: np.ndarray) -> None:
    """TC and TTI in the rows of the command channels (``order``: the channel of each row)."""
    at = np.empty(len(order), dtype=np.intp)
    at[order] = np.arange(len(order))
    for name in CHANNELS:
        c = reg.channel_of(name)
        if c is not None:
            ch = channels[at[c]]
            ch["TC"] = ch["frames"]
            ch["TTI_min_s"] = ch["interval_s"]["min"]
            ch["TTI_max_s"] = ch["interval_s"]["max"]
