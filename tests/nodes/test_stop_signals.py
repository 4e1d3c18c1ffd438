"""Stopping leaves pitch at zero whatever signals arrive: the real `dphil controller`, armed on
an interface that behaves like hardware (tests/support/recording_bus.py), in its own process,
interrupted by SIGINT/SIGTERM pairs at chosen delays."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from dphil.canbus.codec import Codec
from dphil.protocol.messages import CHANNELS, Command
from tests.support.recording_bus import LAUNCH, NAME

ROOT = Path(__file__).resolve().parents[2]
PITCH = [c for c in CHANNELS if c.startswith("p")]


def start_controller(tmp_path: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "DPHIL_RECORD_FILE": str(tmp_path / "sent.txt"),
           "DPHIL_RECORD_HOLD_FILE": str(tmp_path / "hold")}
    argv = [sys.executable, "-c", LAUNCH, "hw0", "controller", "--interface", NAME, "--channel",
            "hw0", "--arm", "--no-alive-check", "--duration", "60", "--ready-line",
            "--report-out", str(tmp_path / "report.json"),
            "--trace-out", str(tmp_path / "trace.npz")]
    proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], 60)
    assert ready and proc.stdout.readline().strip() == "READY", proc.stderr.read()
    sent = tmp_path / "sent.txt"
    deadline = time.monotonic() + 60.0  # until a non-zero pitch has gone out (not a fixed wait)
    while time.monotonic() < deadline:
        try:
            if sent.exists() and any(v != 0.0 for v in last_pitch(sent).values()):
                break
        except ValueError:  # a line half written: look again
            pass
        time.sleep(0.05)
    return proc


def last_pitch(path: Path) -> dict[str, float]:
    codec = Codec.from_dbc()
    last: dict[str, float] = {}
    for line in path.read_text().splitlines():
        arb, data = line.split("#")
        msg = codec.decode(can.Message(arbitration_id=int(arb, 16), data=bytes.fromhex(data),
                                       is_extended_id=False)).message
        if isinstance(msg, Command):
            last[msg.channel] = msg.value
    return last


@pytest.mark.parametrize("first,second,delay_s,rc", [
    (signal.SIGINT, signal.SIGINT, 0.001, 130),   # a double Ctrl-C 1 ms apart
    (signal.SIGINT, signal.SIGTERM, 0.02, 130),   # Ctrl-C, then a kill during the zero sends
    (signal.SIGTERM, None, 0.0, 143),
    (signal.SIGHUP, signal.SIGINT, 0.005, 129),   # the ssh session drops, then a Ctrl-C
])
def test_signals_always_leave_pitch_at_zero(first, second, delay_s, rc, tmp_path):
    proc = start_controller(tmp_path)
    before = last_pitch(tmp_path / "sent.txt")
    assert any(v != 0.0 for v in before.values())  # it was commanding pitch
    hold = tmp_path / "hold"  # while it exists, every send waits (a full transmit queue):
    if second is not None:  # the second signal surely comes before the stop sequence is done,
        hold.touch()  # however late this process runs (the stop itself takes some 60 ms)
    proc.send_signal(first)
    if second is not None:
        time.sleep(delay_s)
        proc.send_signal(second)
        hold.unlink()
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == rc, err
    assert "Traceback" not in err
    last = last_pitch(tmp_path / "sent.txt")
    assert {ch: last[ch] for ch in PITCH} == {ch: 0.0 for ch in PITCH}  # bearing may stay
    report = json.loads((tmp_path / "report.json").read_text())
    # a signal that arrives while the same one is still pending is merged with it (by the kernel,
    # or by Python's handler, which runs once for any number of trips): 1 ms apart under load,
    # two can count as one
    sent = 2 if second is not None else 1
    assert 1 <= report["signals"] <= sent
    if second is not None and second != first:
        assert report["signals"] == 2  # different signals are never merged
    assert report["safety"]["armed"] is True
    import numpy as np  # the trace holds every step that was run, also the last ones

    with np.load(tmp_path / "trace.npz") as tr:  # (no row before the first measurement)
        finite = np.isfinite(tr["lambda_hat"]).all(axis=1)
        last, first = int(tr["tx_step"].max()), int(np.argmax(finite))
        assert tr["tx_step"].size and finite[first:last + 1].all(), (first, last)
