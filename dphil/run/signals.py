"""SIGINT, SIGTERM, SIGHUP and SIGQUIT for a role process: the first one stops the run, every
later one is counted and ignored, so that the stop sequence (zero pitch three times, bus shut
down, report written) always completes, however many signals arrive and however fast.

A KeyboardInterrupt raised where Python cannot pass it on (a weakref callback or ``__del__``
that the garbage collector runs) would be printed as "Exception ignored" and lost, and with it
every later signal; :class:`StopSignals` takes it from ``sys.unraisablehook`` and delivers the
signal again, so that it stops the run at the next point that can raise."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from types import FrameType
from typing import Any

#: what stops a role: Ctrl-C, kill, a closed terminal or ssh session, Ctrl-\\
STOP_SIGNALS: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)


@contextlib.contextmanager
def signals_blocked() -> Iterator[None]:
    """The stop signals held back in this thread (where the OS can); delivered at the end.
    For a wait that a second Ctrl-C must not cut short: in CPython 3.11 a join interrupted by
    KeyboardInterrupt marks the thread still running as stopped, and the interpreter then
    exits without it (python/cpython#90882)."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, [])  # read only: nothing to undo yet
    try:  # a signal handled as the block begins raises here, and the mask is restored
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


#: a swallowed stop signal is sent again after this long
REDELIVER_S = 0.005


def process_ends_with_command() -> None:
    """This process ends when its command returns (the ``dphil`` command, not a library
    caller): a stop signal after a stop sequence has nothing left to stop, so
    :meth:`StopSignals.restore` ignores the stop signals from then on instead of putting back
    the handlers from before (under which a late Ctrl-C was a traceback, a SIGTERM a kill)."""
    StopSignals.process_ends = True


def ignore_stop_signals() -> None:
    """From here on the process is ending: SIGINT, SIGTERM, SIGHUP and SIGQUIT are ignored."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


class StopSignals:
    """Install with :meth:`install`; call :meth:`stopping` first thing when the stop sequence
    begins (after that no signal raises: set :attr:`stop_begun` first); :meth:`restore` puts the old
    handlers back."""

    #: set by :func:`process_ends_with_command` (the ``dphil`` command, not a library caller)
    process_ends = False
    #: the installed instance (the innermost), whose stops :func:`stops_held` holds
    active: StopSignals | None = None

    def __init__(self) -> None:
        self.hold = _Hold(self)  # ``with signals.hold:`` a stop waits for the block's end
        self._held = 0  # blocks inside ``hold`` now
        self._pending = False  # a stop came inside one: raised at its end
        self._outer: StopSignals | None = None
        self.received = 0
        self.first: int | None = None  # the signal that stopped the run
        self._raised = False  # the KeyboardInterrupt of the first signal is on its way
        #: the stop sequence has begun: from then on a signal is only counted.  Set it as a
        #: plain statement first thing in a ``finally`` (``signals.stop_begun = True``): a call
        #: (even to :meth:`stopping`) checks for pending signals on entry, and a stop signal
        #: would raise there, before the stop has begun
        self.stop_begun = False
        self._old: dict[int, Any] = {}
        self._old_hook: Any = None
        self._installed = False
        self._again: threading.Timer | None = None  # a swallowed signal, to be sent again

    def install(self) -> bool:
        """Install the handlers (main thread only; returns False elsewhere; a second call
        changes nothing)."""
        if threading.current_thread() is not threading.main_thread():
            return False
        if self._installed:
            return True
        for sig in STOP_SIGNALS:
            self._old[sig] = signal.signal(sig, self._on_signal)
        self._old_hook, sys.unraisablehook = sys.unraisablehook, self._on_unraisable
        self._outer, StopSignals.active = StopSignals.active, self
        self._installed = True
        return True

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self.received += 1
        if not (self.stop_begun or self._raised):
            self.first = signum
            self._raised = True
            if self._held:  # a node's step is not cut in two: the stop comes at its end
                self._pending = True
                return
            raise KeyboardInterrupt

    def _release(self, failing: bool) -> None:
        """The end of a held block: the stop that came inside it, now (unless the block is
        failing: its error stops the run, and is not replaced by the interrupt)."""
        self._held -= 1
        if self._pending and not self._held:
            self._pending = False
            if not (self.stop_begun or failing):
                raise KeyboardInterrupt

    def _on_unraisable(self, unraisable: Any) -> None:
        """Our KeyboardInterrupt, swallowed: the signal once more (counted once)."""
        if (unraisable.exc_type is KeyboardInterrupt and self._raised and not self.stop_begun
                and self.first is not None):
            self.received -= 1
            # sent a little later from another thread (sent from here, the handler would run,
            # and raise, inside this hook); ``_raised`` stays set until then, so that a signal
            # landing in this hook is only counted; if the next KeyboardInterrupt is swallowed
            # too, this hook runs again
            self._again = threading.Timer(REDELIVER_S, self._redeliver)
            self._again.daemon = True
            self._again.start()
            return
        (self._old_hook or sys.__unraisablehook__)(unraisable)

    def _redeliver(self) -> None:
        """The timer's thread: the stop signal again, unless the stop has begun meanwhile or
        the handlers are gone."""
        if self._installed and not self.stop_begun and self.first is not None:
            self._raised = False
            os.kill(os.getpid(), self.first)

    def _cancel(self) -> None:
        if self._again is not None:
            self._again.cancel()
            self._again = None

    def stopping(self) -> None:
        """From now on signals are only counted."""
        self.stop_begun = True
        self._cancel()

    def exit_code(self) -> int:
        """The shell's code for a run stopped by a signal: 128 + its number (130 for SIGINT,
        143 for SIGTERM, 129 for SIGHUP)."""
        return 128 + int(self.first if self.first is not None else signal.SIGINT)

    def restore(self) -> None:
        """The handlers from before :meth:`install` (a second call changes nothing; restore
        nested instances in the reverse order of their installs); in the ``dphil`` command
        (:func:`process_ends_with_command`), the stop signals ignored instead, unless an
        outer instance's."""
        self._cancel()
        if not self._installed:
            return
        self._installed = False
        if StopSignals.active is self:
            StopSignals.active = self._outer
        for sig, old in self._old.items():
            outer = isinstance(getattr(old, "__self__", None), StopSignals)
            signal.signal(sig, signal.SIG_IGN if self.process_ends and not outer else old)
        self._old = {}
        if sys.unraisablehook == self._on_unraisable:  # not replaced since: ours to put back
            sys.unraisablehook = self._old_hook or sys.__unraisablehook__
        self._old_hook = None


class _Hold:
    """``with signals.hold:``: a stop signal inside the block stops the run at its end."""

    __slots__ = ("_signals",)

    def __init__(self, signals: StopSignals) -> None:
        self._signals = signals

    def __enter__(self) -> None:
        self._signals._held += 1

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self._signals._release(exc_type is not None)


_NO_HOLD: contextlib.nullcontext[None] = contextlib.nullcontext()


def stops_held() -> _Hold | contextlib.nullcontext[None]:
    """A context for one node's step (and its catch-up): a stop signal inside it stops the
    run at its end, so that a stopped run's trace has a row for every step whose commands
    were recorded (a KeyboardInterrupt inside ``catch_up`` lost the row).  Nothing where no
    :class:`StopSignals` is installed (``dphil simulate``: Ctrl-C stops it anywhere)."""
    active = StopSignals.active
    if active is None or threading.current_thread() is not threading.main_thread():
        return _NO_HOLD  # (signal handlers run in the main thread only)
    return active.hold
