"""SIGINT, SIGTERM, SIGHUP and SIGQUIT for a role process: the first one stops the run, every
later one is counted and ignored, so that the stop sequence (zero pitch three times, bus shut
down, report written) always completes, however many signals arrive and however fast."""

from __future__ import annotations

import signal
import threading
from types import FrameType
from typing import Any

#: what stops a role: Ctrl-C, kill, a closed terminal or ssh session, Ctrl-\\
STOP_SIGNALS: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)


class StopSignals:
    """Install with :meth:`install`; call :meth:`stopping` first thing when the stop sequence
    begins (after that no signal raises); :meth:`restore` puts the old handlers back."""

    def __init__(self) -> None:
        self.received = 0
        self.first: int | None = None  # the signal that stopped the run
        self._stopping = False
        self._old: dict[int, Any] = {}

    def install(self) -> bool:
        """Install the handlers (main thread only; returns False elsewhere)."""
        if threading.current_thread() is not threading.main_thread():
            return False
        for sig in STOP_SIGNALS:
            self._old[sig] = signal.signal(sig, self._on_signal)
        return True

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self.received += 1
        if not self._stopping:
            self.first = signum
            self._stopping = True
            raise KeyboardInterrupt

    def stopping(self) -> None:
        """From now on signals are only counted."""
        self._stopping = True

    def exit_code(self) -> int:
        """The shell's code for a run stopped by a signal: 128 + its number (130 for SIGINT,
        143 for SIGTERM, 129 for SIGHUP)."""
        return 128 + int(self.first if self.first is not None else signal.SIGINT)

    def restore(self) -> None:
        """The handlers from before :meth:`install`."""
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}
