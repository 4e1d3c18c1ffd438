"""CAN ID -> message name, logical channel and simulation-only flag, from a DBC."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dphil.errors import DbcError


@dataclass(frozen=True, slots=True)
class IdInfo:
    """What the DBC says about one CAN ID."""

    name: str
    channel: str
    sim_only: bool = False


class Names:
    """CAN ID -> message name, logical channel and simulation-only flag, from a DBC."""

    def __init__(self, infos: dict[tuple[int, bool], IdInfo] | None = None) -> None:
        self.infos = infos or {}

    @classmethod
    def from_dbc(cls, path: str | Path) -> Names:
        """Read any DBC; uses the ``Channel`` and ``SimOnly`` attributes where present."""
        from dphil.canbus.dbcfile import load_dbc

        if Path(path).is_dir():
            raise DbcError(f"DBC file {path}: is a directory")
        try:
            db = load_dbc(path, strict=False)  # parsed once per content
        except FileNotFoundError:
            raise FileNotFoundError(f"DBC file not found: {path}") from None
        except Exception as exc:
            raise DbcError(f"{path}: not a valid DBC: {exc}") from exc
        infos = {}
        for msg in getattr(db, "messages", []):  # a diagnostics (CDD) database has none
            attrs = msg.dbc.attributes if msg.dbc else {}
            channel = attrs.get("Channel")
            sim = attrs.get("SimOnly")
            infos[(msg.frame_id, bool(msg.is_extended_frame))] = IdInfo(
                name=msg.name,
                channel=str(channel.value) if channel and channel.value else msg.name,
                sim_only=bool(sim.value) if sim is not None else False,
            )
        return cls(infos)

    def get(self, arbitration_id: int, is_extended: bool) -> IdInfo | None:
        """The DBC's info for an ID, None if the DBC does not define it."""
        return self.infos.get((arbitration_id, is_extended))

    def info(self, arbitration_id: int, is_extended: bool) -> IdInfo:
        """The DBC's info for an ID, or its raw name as name and channel."""
        found = self.infos.get((arbitration_id, is_extended))
        if found is None:
            name = raw_name(arbitration_id, is_extended)
            return IdInfo(name=name, channel=name)
        return found


def raw_name(arbitration_id: int, is_extended: bool) -> str:
    """How an ID without a DBC name is shown: 0x123 (11-bit) or 0x12345678 (29-bit)."""
    return f"0x{arbitration_id:08X}" if is_extended else f"0x{arbitration_id:03X}"


_HEX_DIGITS = np.frombuffer(b"0123456789ABCDEF", dtype=np.uint8)


def raw_names(keys: np.ndarray) -> list[str]:
    """:func:`raw_name` of many key values ``arbitration_id | extended << 31`` at once: the
    characters written with numpy into one string, a space after each name, then split (20,000
    IDs in a few milliseconds, most of it making the strings)."""
    keys = np.asarray(keys, dtype=np.int64)
    ext = (keys >> 31).astype(bool)
    arb = keys & 0x7FFFFFFF
    if not len(keys):
        return []
    if ext.all() or not ext.any():  # one width: a row of characters per name
        digits = 8 if ext[0] else 3
        rows = np.empty((len(keys), digits + 3), dtype=np.uint8)
        rows[:, 0], rows[:, 1], rows[:, -1] = ord("0"), ord("x"), ord(" ")
        shifts = 4 * np.arange(digits - 1, -1, -1)
        rows[:, 2:-1] = _HEX_DIGITS[(arb[:, None] >> shifts) & 0xF]
        return rows.tobytes().decode("ascii").split(" ")[:-1]
    width = np.where(ext, 8, 3)
    ends = np.cumsum(width + 3) - 1  # each name and the space after it
    starts = ends - width - 2
    buf = np.full(int(ends[-1]), ord(" "), dtype=np.uint8)
    buf[starts] = ord("0")
    buf[starts + 1] = ord("x")
    for digit in range(8):  # digit 0 is the last one; 11-bit IDs have three
        has = digit < width
        buf[(ends - 1 - digit)[has]] = _HEX_DIGITS[(arb[has] >> (4 * digit)) & 0xF]
    return buf.tobytes().decode("ascii").split(" ")
