"""Writing a run's results: summary.json, timeseries.npz, transmissions.csv and the figures."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from dphil.jsonio import write_json
from dphil.run.sim import RunResult

__all__ = ["write_json", "write_run"]


def write_run(res: RunResult, out: Path, plots: bool = True,
              extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write everything about run ``res`` into directory ``out``; returns the summary."""
    out.mkdir(parents=True, exist_ok=True)
    summary = res.summary()
    if extra:
        summary.update(extra)
    arrays: dict[str, Any] = {"t_s": res.time_s}
    arrays.update({k.replace(".", "__"): v for k, v in res.traces.items()})
    np.savez_compressed(out / "timeseries.npz", **arrays)
    with open(out / "transmissions.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "channel", "value"])
        dt = res.scenario.run.dt_s
        for k, ch, value in res.tx:
            w.writerow([f"{k * dt:.2f}", ch, repr(value)])
    if plots:
        from dphil.report.plots import run_figures

        summary["figures"] = [p.name for p in run_figures(res, out)]
    write_json(out / "summary.json", summary)
    return summary
