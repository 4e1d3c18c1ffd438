"""Local process pools that stop at once: the figure workers of a run and the runs of a sweep
or study.  Their workers leave the stop signals to the parent (a Ctrl-C at the terminal
reaches the whole process group; a worker that took it would send it back as its job's result
and go on with the next job), and a parent that stops kills them rather than waiting for the
jobs they run and the ones queued behind."""

from __future__ import annotations

import contextlib
import os
import signal
from concurrent.futures import ProcessPoolExecutor

from dphil.run.signals import STOP_SIGNALS


def leave_stops_to_parent() -> None:
    """A pool worker's start: SIGINT, SIGHUP and SIGQUIT ignored (the forked worker had the
    parent's handlers), SIGTERM kills it as any process, and the stop signals unblocked (it
    may be forked while the parent held them back)."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_DFL if sig == signal.SIGTERM else signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


def stop_pool(ex: ProcessPoolExecutor, kill: bool) -> None:
    """Shut ``ex`` down, nothing more started; ``kill``: its workers first (a run that failed
    or was stopped)."""
    procs = dict(getattr(ex, "_processes", None) or {})
    if kill:
        for pid in procs:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
    try:
        ex.shutdown(wait=True, cancel_futures=True)
    except RuntimeError:  # its manager thread never started: reap the workers here
        for proc in procs.values():
            with contextlib.suppress(OSError):
                proc.kill()
            proc.join(timeout=5)
