"""A progress bar for long runs (tqdm): sim time, real-time factor and frames sent."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tqdm import tqdm


def progress_bar(dt_s: float, enabled: bool = True,
                 desc: str = "sim") -> tuple[Callable[[int, int, int], None], Callable[[], None]]:
    """A ``(step, n_steps, frames)`` callback and a close function; no-ops when disabled."""
    if not enabled or (not sys.stderr.isatty() and not _force()):
        return (lambda k, n, f: None), (lambda: None)
    from tqdm import tqdm  # here: importing it costs 35 ms of a start (importlib.metadata)

    bar: dict[str, tqdm] = {}
    t0 = time.perf_counter()

    def update(k: int, n: int, frames: int) -> None:
        if "b" not in bar:
            bar["b"] = tqdm(total=round(n * dt_s), unit="sim-s", desc=desc, leave=False,
                            file=sys.stderr)
        b = bar["b"]
        sim = k * dt_s
        wall = time.perf_counter() - t0
        b.n = int(sim)
        b.set_postfix(rtf=f"{sim / wall:.0f}x" if wall > 0 else "-", frames=frames,
                      refresh=False)
        b.refresh()

    def close() -> None:
        if "b" in bar:
            bar["b"].close()

    return update, close


def _force() -> bool:
    import os

    return os.environ.get("DPHIL_PROGRESS") == "1"
