"""A node's trace (and the controller's transmissions) written by a node process as npz, read
back by the orchestrator."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dphil.jsonio import whole_or_none


def save_trace(node: Any, path: Path) -> None:
    """The node's trace (and, for the controller, its transmissions) as npz, at ``path`` as
    given (no ``.npz`` appended), whole or not at all: a stop or a full disk leaves no cut file."""
    arrays = {k: v for k, v in node.trace.items()}
    tx = getattr(node, "tx", None)
    if tx is not None:
        from dphil.protocol.messages import CHANNELS

        arrays["tx_step"] = np.array([k for k, _, _ in tx], dtype=np.int64)
        arrays["tx_channel"] = np.array([CHANNELS.index(c) for _, c, _ in tx], dtype=np.int64)
        arrays["tx_value"] = np.array([v for _, _, v in tx], dtype=float)
    with whole_or_none(path) as part, open(part, "wb") as f:
        np.savez(f, **arrays)


def load_trace(path: Path) -> tuple[dict[str, np.ndarray], list[tuple[int, str, float]] | None]:
    """Inverse of :func:`save_trace`."""
    from dphil.protocol.messages import CHANNELS

    with open(path, "rb") as fh, np.load(fh) as z:  # (closed also if damaged)
        data = {k: z[k] for k in z.files}
    tx = None
    if "tx_step" in data:
        tx = [(int(k), CHANNELS[int(c)], float(v)) for k, c, v in
              zip(data.pop("tx_step"), data.pop("tx_channel"), data.pop("tx_value"))]
    return data, tx
