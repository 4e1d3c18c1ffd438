"""A constant current for the DP simulation, given to the vessel model (relative-velocity
damping), not turned into a load (see dphil.model.environment)."""

from __future__ import annotations

from dataclasses import dataclass

from dphil.config import require

__all__ = ["CurrentParams"]


@dataclass(frozen=True)
class CurrentParams:
    """Constant current; default none (the paper does not mention a current)."""

    speed_mps: float = 0.0
    """Current speed over ground."""
    direction_deg: float = 0.0
    """Direction the current comes FROM, NED (same convention as wind and waves)."""

    def __post_init__(self) -> None:
        require(self, "speed_mps", lambda x: x >= 0.0,
                "must be >= 0 m/s (direction_deg says where it comes from)")
