"""dphil.run.signals: a stop signal inside a held step stops the run at the step's end; the
stop begins even when a signal lands as it is called; the dphil command ignores late ones."""

from __future__ import annotations

import signal
import time

import pytest

from dphil.run.signals import StopSignals, begin_stop, stops_held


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


def test_begin_stop_when_a_signal_lands_on_the_call(monkeypatch):
    sig = StopSignals()
    sig.install()
    real, calls = StopSignals.stopping, []

    def stopping(self):
        calls.append(1)
        if len(calls) == 1:
            _arrive()  # raised on entry, before the stop has begun
        real(self)

    monkeypatch.setattr(StopSignals, "stopping", stopping)
    try:
        assert begin_stop(sig) is True and sig._stopping
        assert len(calls) == 2
        _arrive()  # the stop has begun: only counted
        assert sig.received == 2
    finally:
        sig.restore()
    assert begin_stop(StopSignals()) is False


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
