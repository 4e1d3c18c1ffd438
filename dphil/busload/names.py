"""CAN ID -> message name, logical channel and simulation-only flag, from a DBC."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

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
        import cantools

        if Path(path).is_dir():
            raise DbcError(f"DBC file {path}: is a directory")
        try:
            db = cantools.database.load_file(str(path), strict=False)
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
