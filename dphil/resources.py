"""Locate data shipped with dphil (the DBC), from a checkout or an installed package."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

_DBC_NAME = "dphil.dbc"


def dbc_path() -> Path:
    """Path of the protocol DBC: ``dbc/dphil.dbc``, also packaged as ``dphil/data/dphil.dbc``.

    Raises FileNotFoundError naming the places looked at if neither exists.
    """
    packaged = Path(str(resources.files("dphil") / "data" / _DBC_NAME))
    if packaged.is_file():
        return packaged
    top = Path(__file__).resolve().parent.parent / "dbc" / _DBC_NAME
    if top.is_file():
        return top
    raise FileNotFoundError(f"dphil DBC not found at {packaged} nor at {top}")
