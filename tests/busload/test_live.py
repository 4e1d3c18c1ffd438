"""Live bus load (`dphil busload -i -c`) equals the analysis of a log of the same frames."""

from __future__ import annotations

import json
import threading
import time

import can
import pytest

from dphil.cli.main import main


def _sender(channel: str, n: int, started: threading.Event) -> None:
    from can.interfaces import virtual

    bus = can.Bus(interface="virtual", channel=channel)
    started.wait(5)
    deadline = time.monotonic() + 30.0
    while len(virtual.channels.get(channel, ())) < 2 and time.monotonic() < deadline:
        time.sleep(0.005)  # until the meter's bus is on the channel (python-can's own list)
    for k in range(n):
        data = bytes((k * 7 + i) & 0xFF for i in range(k % 9))
        bus.send(can.Message(arbitration_id=0x100 + k % 5, data=data, is_extended_id=False))
        if k % 50 == 0:
            time.sleep(0.01)
    bus.shutdown()


@pytest.mark.parametrize("suffix", [".log", ".blf"])
def test_live_equals_the_log_of_the_same_frames(suffix, tmp_path, capsys):
    """Also recorded as BLF (python-can's BLF writer cannot be stopped twice)."""
    channel = f"live-test{suffix}"
    started = threading.Event()
    th = threading.Thread(target=_sender, args=(channel, 600, started), daemon=True)
    th.start()
    started.set()
    live_json, rec = tmp_path / "live.json", tmp_path / f"rec{suffix}"
    assert main(["busload", "-i", "virtual", "-c", channel, "--duration", "1", "--quiet",
                 "--json", str(live_json), "--log", str(rec)]) == 0
    th.join(5)
    log_json = tmp_path / "log.json"
    assert main(["busload", str(rec), "--quiet", "--json", str(log_json)]) == 0
    live, log = json.loads(live_json.read_text()), json.loads(log_json.read_text())
    assert live["total"]["frames"] == 600
    per_id = {r["arbitration_id"]: (r["frames"], r["bits"]) for r in live["ids"]}
    assert per_id == {r["arbitration_id"]: (r["frames"], r["bits"]) for r in log["ids"]}
    assert "600 frames" in capsys.readouterr().err


def test_live_needs_a_log_or_a_bus(capsys):
    assert main(["busload"]) == 2
    assert "-i/--interface" in capsys.readouterr().err


@pytest.mark.parametrize("sig,rc", [("SIGTERM", 143), ("SIGHUP", 129)])
def test_live_stopped_by_a_signal_exits_as_every_command(sig, rc, tmp_path, capsys):
    """A live measurement stopped by SIGTERM or SIGHUP: reported and written, and the exit
    status says which signal (it was 130 for any; review)."""
    import os
    import signal

    threading.Timer(0.5, os.kill, (os.getpid(), getattr(signal, sig))).start()
    out = tmp_path / "live.json"
    assert main(["busload", "-i", "virtual", "-c", f"live-{sig}", "--duration", "30", "-q",
                 "--json", str(out)]) == rc
    assert json.loads(out.read_text())["total"]["frames"] == 0


def test_frames_queued_at_the_stop_are_read_first():
    """The stop waits for the reader to take what the kernel queue already holds (rx): a slow
    reader under load was stopped with frames waiting, in no figure (the vcan guest: 19 of
    400). Here a stand-in queue: its wait runs before the reader stops."""
    from dphil.busload.live import measure_live
    from dphil.busload.meter import BusLoadMeter

    channel = "live-drain"
    rx_bus, tx = (can.Bus(interface="virtual", channel=channel) for _ in range(2))
    meter = BusLoadMeter(bitrate=250_000)
    stop = threading.Event()
    waited = []

    class Queue:
        def wait_read(self, timeout_s: float) -> bool:
            deadline = time.monotonic() + timeout_s
            while meter.frames < 300 and time.monotonic() < deadline:
                time.sleep(0.01)
            waited.append(meter.frames)
            return True

    for k in range(300):
        tx.send(can.Message(arbitration_id=0x100, data=bytes([k & 0xFF]), is_extended_id=False))
    stop.set()  # stopped at once: the frames are all queued, none read yet
    measure_live(rx_bus, meter, stop=stop, rx=Queue())
    tx.shutdown()
    rx_bus.shutdown()
    assert waited == [300] and meter.frames == 300
