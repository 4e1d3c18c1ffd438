"""Hypothesis example counts of the property suites.

The default test run (the README's command) draws a quarter of each suite's count, at least 20;
CI's thorough pass (``DPHIL_HYPOTHESIS_PROFILE=thorough python -m pytest -m hypothesis``, in
.ci/run) draws all of it. Hypothesis keeps the failing examples it finds in its database
(``.hypothesis/`` in the checkout) and replays them first, so a bug the thorough pass found
on a checkout is tried again by every quick run there. Only the environment variable selects
the thorough counts (``pytest --hypothesis-profile`` does not change them).
"""

from __future__ import annotations

import os

__all__ = ["THOROUGH", "examples"]

#: the thorough pass: every suite at its full count
THOROUGH = os.environ.get("DPHIL_HYPOTHESIS_PROFILE", "ci") == "thorough"


def examples(full: int) -> int:
    """The number of examples of a suite whose full count is ``full``."""
    return full if THOROUGH else max(min(full, 20), full // 4)
