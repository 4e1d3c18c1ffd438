"""dphil.run.signals: a stop signal inside a held step stops the run at the step's end; the
stop begins even when a signal lands as it is called; the dphil command ignores late ones."""

from __future__ import annotations

import signal
import time

import pytest

from dphil.run.signals import StopSignals, stops_held


def _arrive(sig: int = signal.SIGINT) -> None:
    signal.raise_signal(sig)  # the Python handler runs at once, here
    time.sleep(0.001)


def test_a_stop_inside_a_held_step_comes_at_its_end():
    sig = StopSignals()
    assert sig.install()
    try:
        assert StopSignals.active is sig
        done = []
        with pytest.raises(KeyboardInterrupt), stops_held():
            _arrive()
            done.append("the rest of the step")  # not cut short
        assert done == ["the rest of the step"] and sig.first == signal.SIGINT
        with stops_held():  # later signals: counted only, as ever
            _arrive(signal.SIGTERM)
        assert sig.received == 2
    finally:
        sig.restore()
    assert StopSignals.active is None
    assert stops_held().__enter__() is None  # nothing installed: no hold at all


def test_a_stop_inside_a_held_step_after_the_stop_began_is_only_counted():
    sig = StopSignals()
    sig.install()
    try:
        with stops_held():
            _arrive()
            sig.stopping()
        assert sig.received == 1  # and no KeyboardInterrupt at the block's end
    finally:
        sig.restore()


def test_once_the_stop_has_begun_a_signal_is_only_counted():
    """``stop_begun`` is set as a plain statement (a call checks for signals on entry: a
    stop signal raised on the call to a function that begins the stop; review)."""
    sig = StopSignals()
    sig.install()
    try:
        sig.stop_begun = True
        _arrive()  # no KeyboardInterrupt
        sig.stopping()
        _arrive(signal.SIGTERM)
        assert sig.received == 2 and sig.first is None
    finally:
        sig.restore()


def test_a_held_block_that_fails_keeps_its_error():
    """A stop inside a held block whose own code fails: the error, not the interrupt."""
    sig = StopSignals()
    sig.install()
    try:
        with pytest.raises(ZeroDivisionError), stops_held():
            _arrive()
            1 / 0  # noqa: B018
        assert sig.first == signal.SIGINT and sig.received == 1
    finally:
        sig.restore()


def test_the_dphil_command_ignores_stop_signals_once_its_stop_is_over(monkeypatch):
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setattr(StopSignals, "process_ends", True)
    outer, inner = StopSignals(), StopSignals()
    outer.install()
    inner.install()
    inner.restore()  # an outer instance's handlers come back, not SIG_IGN
    assert signal.getsignal(signal.SIGINT) == outer._on_signal
    outer.restore()
    try:
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        for s, h in before.items():
            signal.signal(s, h)
