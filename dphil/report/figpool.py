"""Worker processes that draw a run's figures while the run is still going on.

matplotlib takes a third of a second to import and about a second to draw the seven figures
of a run; in one process that all comes after the loop.  A :class:`FigurePool` started before
the run imports matplotlib in its workers while the loop runs (on the other core, at a lower
priority: :data:`NICENESS`), and then draws the figures two at a time from the decimated
:class:`~dphil.report.figdata.FigureData` (a few hundred kB each way).  The figures are the
same files as drawn in one process.

Workers are forked where the platform can (Linux: no second import of numpy and dphil), else
spawned.  A pool that cannot start (no processes or threads allowed, say) is not an error: the
figures are then drawn in the calling process, as without a pool.  Stop signals are blocked
while the pool starts and stops (a Ctrl-C then arrives right after, with the pool whole); the
workers ignore them (the parent stops them), and on Linux they die with the parent even if it
is killed (PR_SET_PDEATHSIG), so no worker outlives a run.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from types import TracebackType

from dphil.report.figdata import FigureData
from dphil.run.pools import leave_stops_to_parent, stop_pool
from dphil.run.signals import signals_blocked

log = logging.getLogger(__name__)

#: Worker processes (this machine class has 2 cores; the figures are 7 similar jobs).
WORKERS = 2
#: How much the workers lower their priority (nice): they are background work, and the run's
#: loop, which they overlap, must keep its core.  On 2 cores, the loop and two workers
#: importing matplotlib and drawing Fig. 1 beside it share the cores by weight: at nice 0 the
#: loop gets 2/3 of a core, at nice 3 (weight 526 against 1024) all of it.  Not more: after
#: the loop the workers are what the command waits for, and at nice 10 beside two CPU-bound
#: jobs a 300-s simulate took 17.6 s against 5.8 s at nice 0 (at nice 3 the workers' share
#: there is 2/3 of nice 0's).
NICENESS = 3
#: The run figures, slowest to draw first (measured: Fig. 5 has 8 axes), so that the workers
#: finish together; a figure not named here goes last.
SLOWEST_FIRST = ("fig5_trigger_intervals.png", "fig7_inputs.png", "fig4c_tau.png",
                 "fig4b_eta.png", "fig6_lambda_hat.png", "fig4a_trajectory.png")


def _die_with(parent: int) -> None:
    """Linux: this process gets SIGKILL when its parent ends, however it ends."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent ended before the prctl
        os._exit(0)


def _warm(parent: int) -> None:
    """Worker start: leave stop signals to the parent (a Ctrl-C at the terminal reaches the
    whole process group: the parent stops, then stops the pool), die with the parent, then
    import matplotlib and the drawing code (while the parent runs)."""
    leave_stops_to_parent()
    _die_with(parent)
    with contextlib.suppress(AttributeError, OSError):  # not on every platform
        os.nice(NICENESS)
    from dphil.report.plots import _pyplot

    _pyplot()


def _ready() -> bool:
    return True


def _draw(name: str, data: FigureData | None, out: str) -> str:
    from dphil.report.plots import draw

    return str(draw(name, data, Path(out)))


class FigurePool:
    """Processes drawing run figures; a context manager (closed on exit).  With ``out``, the
    figures that need no run (Fig. 1) are drawn into it at once, while the run goes on."""

    def __init__(self, workers: int = WORKERS, out: Path | None = None) -> None:
        self.workers = workers
        self.out = out
        self._ex: ProcessPoolExecutor | None = None
        self._launched = False
        self._early: dict[str, tuple[Path, Future[str]]] = {}
        self._outs: set[Path] = set() if out is None else {out}  # where workers may write

    def launch(self) -> None:
        """Start the workers (once; :meth:`start` does it too): they import matplotlib and
        draw the STATIC figures into ``out`` meanwhile.  Call it when the run's loop begins
        (its set-up, two threads, has both cores until then)."""
        from dphil.report.plots import STATIC

        if self._launched:
            return
        self._launched = True
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        with signals_blocked():  # a Ctrl-C now arrives after this, with the pool whole
            ex = None
            try:
                ex = ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_warm,
                                         initargs=(os.getpid(),))
                # the first submissions start every worker now: they import while the run goes
                for _ in range(self.workers):
                    ex.submit(_ready)
                if self.out is not None:
                    self.out.mkdir(parents=True, exist_ok=True)
                    self._early = {name: (self.out, ex.submit(_draw, name, None, str(self.out)))
                                   for name in STATIC}
                self._ex = ex
            except (OSError, RuntimeError, BrokenProcessPool) as exc:
                # no processes or threads here: draw in this process instead
                log.info("figure workers not started (%s): drawing in this process", exc)
                self._early = {}
                if ex is not None:
                    stop_pool(ex, kill=True)

    def start(self, data: FigureData, out: Path) -> Callable[[], list[Path]]:
        """Start drawing every run figure (dphil.report.plots.FIGURES) of ``data`` into
        ``out``; the returned function waits and gives the files, in FIGURES' order."""
        from dphil.report.plots import FIGURES, draw_all

        self.launch()
        if self._ex is None:
            return lambda: draw_all(data, out)
        self._outs.add(out)
        ex = self._ex
        jobs = {name: job for name, (where, job) in self._early.items() if where == out}
        rank = {name: i for i, name in enumerate(SLOWEST_FIRST)}
        order = sorted(set(FIGURES) - set(jobs), key=lambda n: rank.get(n, len(rank)))
        for name in order:
            try:
                jobs[name] = ex.submit(_draw, name, data.only(FIGURES[name][1]), str(out))
            except BrokenProcessPool:  # a worker died: _wait draws what is missing
                break
        return lambda: self._wait(jobs, data, out)

    @staticmethod
    def _wait(jobs: dict[str, Future[str]], data: FigureData, out: Path) -> list[Path]:
        """The files of ``jobs``; a figure whose worker died (killed, out of memory) is drawn
        here instead, with a warning."""
        from dphil.report.plots import FIGURES, draw

        files = []
        for name in FIGURES:
            job = jobs.get(name)
            try:
                if job is None:
                    raise BrokenProcessPool("not submitted")
                files.append(Path(job.result()))
            except BrokenProcessPool as exc:
                log.warning("figure worker lost (%s): drawing %s here", exc, name)
                files.append(draw(name, data, out))
        return files

    def close(self, abort: bool = False) -> None:
        """Stop the workers (at once if nothing is queued; killed if ``abort``)."""
        ex, self._ex = self._ex, None
        if ex is not None:
            with signals_blocked():  # a second Ctrl-C must not cut the shutdown short
                stop_pool(ex, kill=abort)
                if abort:  # a killed worker leaves the figure it was writing
                    _remove_parts(self._outs)

    def __enter__(self) -> FigurePool:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(abort=exc_type is not None)


def _remove_parts(outs: set[Path]) -> None:
    """The ``.part`` files of figures in ``outs`` (dphil.jsonio.whole_or_none's names)."""
    from dphil.jsonio import part_files
    from dphil.report.plots import FIGURES

    for out in outs:
        for name in FIGURES:
            for part in part_files(out, name):
                part.unlink(missing_ok=True)
