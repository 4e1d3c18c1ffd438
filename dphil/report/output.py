"""Writing a run's results: summary.json, timeseries.npz, transmissions.csv and the figures."""

from __future__ import annotations

import csv
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

from dphil.canbus.logformats import LOG_FORMATS, log_name
from dphil.jsonio import part_files, whole_or_none, write_json
from dphil.report.npz import write_timeseries
from dphil.run.schema import RunSummary
from dphil.run.signals import signals_blocked
from dphil.run.sim import RunResult

if TYPE_CHECKING:
    from dphil.report.figpool import FigurePool

__all__ = ["clear_outputs", "write_json", "write_run", "write_timeseries"]

#: The files a run or a comparison writes at the top of its output directory (and the
#: figures, dphil.report.plots.FIGURES).
RUN_FILES = ("summary.json", "timeseries.npz", "transmissions.csv", "busload.json",
             "report.html", "compare.json", "compare.md",
             *(log_name(fmt) for fmt in LOG_FORMATS))  # bus.log, bus.asc, ... (hil --log-format)

#: What write_run writes, and the report made from it: removed first, so that a run that
#: fails or is stopped while writing leaves no earlier run's files beside its own.
OUTPUTS = ("summary.json", "timeseries.npz", "report.html")


def clear_outputs(out: Path, runs: bool = False) -> None:
    """Remove what an earlier run or comparison wrote into ``out``, by name (RUN_FILES and the
    figures; with ``runs``, also in a comparison's run directories; nothing else), before a
    command writes there: one stopped or failing now leaves no earlier run's file beside its
    own, and a report of the directory cannot mix the two."""
    from dphil.report.paper import RUNS
    from dphil.report.plots import FIGURES

    for d in (out, *(out / r for r in RUNS)) if runs else (out,):
        for name in (*RUN_FILES, *FIGURES):
            (d / name).unlink(missing_ok=True)
            for part in part_files(d, name):  # a killed run's, half written
                part.unlink(missing_ok=True)


def write_run(res: RunResult, out: Path, plots: bool = True,
              extra: RunSummary | None = None, pool: FigurePool | None = None) -> RunSummary:
    """Write everything about run ``res`` into directory ``out``; returns the summary.
    ``pool``: processes that draw the figures (else they are drawn here)."""
    out.mkdir(parents=True, exist_ok=True)
    for name in OUTPUTS:
        (out / name).unlink(missing_ok=True)
    figures = None
    if plots:  # first, so that a pool's workers draw while the rest is written here
        from dphil.report.plots import start_figures

        figures = start_figures(res, out, pool)
    # timeseries.npz is mostly zlib, which runs without the GIL: beside the figures
    stop = threading.Event()
    writer = ThreadPoolExecutor(max_workers=1)
    try:
        npz = writer.submit(write_timeseries, res, out / "timeseries.npz", stop)
        summary = res.summary()
        if extra:
            summary.update(extra)
        _write_transmissions(res, out / "transmissions.csv")
        if figures is not None:
            summary["figures"] = [p.name for p in figures()]
        npz.result()
    except BaseException:  # a Ctrl-C, say: the writer stops at its next member
        stop.set()
        raise
    finally:  # waited for with stop signals held: a further Ctrl-C must not abandon it
        with signals_blocked():  # half-way (CPython #90882), leaving its .part
            writer.shutdown(wait=True)
    write_json(out / "summary.json", summary)
    return summary


def _write_transmissions(res: RunResult, path: Path) -> None:
    """transmissions.csv: each command frame's time, channel and value (whole or not at all)."""
    with whole_or_none(path) as part, open(part, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "channel", "value"])
        dt = res.scenario.run.dt_s
        for k, ch, value in res.tx:
            w.writerow([f"{k * dt:.2f}", ch, repr(value)])
