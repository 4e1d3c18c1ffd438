"""What an encoder takes as a number: a real value (any :class:`numbers.Real`) or an integral
one, as the codecs of :mod:`dphil.canbus.codec` and :mod:`dphil.canbus.mapping_model` read their
messages' fields (anything else is refused with an EncodeError there)."""

from __future__ import annotations

import math
import numbers
from typing import Any

__all__ = ["integral_value", "real_value"]


def real_value(value: Any) -> float | None:
    """``value`` as a float if it is a real number (float, int, bool, a numpy scalar, a
    Fraction: :class:`numbers.Real`), +-inf if it is beyond any float; None if it is not a real
    number (a str, None, a complex, a list), which encode refuses with an EncodeError."""
    if type(value) is float:
        return value
    if not isinstance(value, numbers.Real):
        return None
    try:
        return float(value)
    except OverflowError:  # an int or Fraction beyond any float
        return -math.inf if value < 0 else math.inf
    except (TypeError, ValueError):
        return None


def integral_value(value: Any) -> int | None:
    """``value`` as an int if it is an integral number (an int or numpy integer, or a real
    number with an integral value, e.g. 5.0), else None; a bool is not one."""
    if isinstance(value, bool):
        return None
    if isinstance(value, numbers.Integral):
        return int(value)
    x = real_value(value)
    return int(x) if x is not None and x.is_integer() else None
