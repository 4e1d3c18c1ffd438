"""The bus monitor of a HIL run counts and says the frames its socket lost (its receive queue
full): in the bus-load report, its table and page, and the run's summary."""

from __future__ import annotations

import json

import can
import pytest

from dphil.busload.report import format_table, render_html
from dphil.canbus.rxqueue import RxQueue
from dphil.run.hil import HilOptions, run_hil
from dphil.run.monitor import Monitor
from dphil.scenario import load_scenario


def test_dropped_frames_are_in_the_report_table_html_and_summary() -> None:
    mon = Monitor(None, "vcan0", 250_000, "exact")
    mon.on_message_received(can.Message(timestamp=0.0, arbitration_id=0x101, data=b"\x01",
                                        is_extended_id=False))
    mon.note_dropped(7, 4 << 20)
    rep = mon.meter.report()
    assert rep.data["rx_dropped"] == 7
    assert "DROPPED: 7 frames" in format_table(rep.data)
    assert "7 frames dropped by the kernel" in render_html(rep, title="t")
    json.dumps(rep.data, allow_nan=False)


def test_no_drops_no_key() -> None:
    mon = Monitor(None, "vcan0", 250_000, "exact")
    mon.note_dropped(0, 4 << 20)
    assert "rx_dropped" not in mon.meter.report().data


def test_hil_summary_carries_the_monitors_drops(monkeypatch: pytest.MonkeyPatch) -> None:
    class Counted:
        rcvbuf_bytes = 4 << 20

        def dropped(self) -> int:
            return 3

    monkeypatch.setattr(RxQueue, "attach", classmethod(lambda cls, bus, *a: Counted()))
    sc = load_scenario("paper", ["run.duration_s=0.05"])
    res = run_hil(sc, HilOptions())
    assert res.summary()["busload"]["rx_dropped"] == 3
