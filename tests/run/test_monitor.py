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
    assert "DROPPED: 7 frames" in render_html(rep, title="t")
    json.dumps(rep.data, allow_nan=False)


@pytest.mark.parametrize(("dropped", "shown"), [
    (0, "receive queue: no frame dropped"),
    (None, "receive queue: drops not counted (this kernel cannot say)")])
def test_no_drops_and_drops_not_counted_are_told_apart(dropped, shown) -> None:
    mon = Monitor(None, "vcan0", 250_000, "exact")
    assert "rx_dropped" not in mon.meter.report().data  # no kernel queue watched: no key
    mon.note_dropped(dropped, 4 << 20)
    data = mon.meter.report().data
    assert "rx_dropped" in data and data["rx_dropped"] == dropped
    assert shown in format_table(data)
    assert json.loads(json.dumps(data, allow_nan=False))["rx_dropped"] == dropped


def test_hil_summary_carries_the_monitors_drops(monkeypatch: pytest.MonkeyPatch) -> None:
    class Counted:
        rcvbuf_bytes = 8 << 20

        def dropped(self) -> int:
            return 3

    monkeypatch.setattr(RxQueue, "attach", classmethod(lambda cls, bus, *a, **kw: Counted()))
    sc = load_scenario("paper", ["run.duration_s=0.05"])
    res = run_hil(sc, HilOptions())
    s = res.summary()
    assert s["busload"]["rx_dropped"] == 3
    assert all(node["port"]["rx_dropped"] == 3 for node in s["nodes"].values())


def test_no_kernel_queue_no_key() -> None:
    res = run_hil(load_scenario("paper", ["run.duration_s=0.05"]), HilOptions())
    s = res.summary()
    assert "rx_dropped" not in s["busload"]
    assert all("rx_dropped" not in node["port"] for node in s["nodes"].values())


def test_cannot_say_stays_cannot_say() -> None:
    mon = Monitor(None, "vcan0", 250_000, "exact")
    mon.meter.note_rx_dropped(None)
    mon.meter.note_rx_dropped(5)
    assert mon.meter.report().data["rx_dropped"] is None
    mon.meter.note_rx_dropped(2)  # counts are totals so far, not increments
    assert mon.meter.report().data["rx_dropped"] is None


def test_a_nodes_drops_are_a_warning(monkeypatch: pytest.MonkeyPatch, caplog) -> None:
    class Counted:
        rcvbuf_bytes = 8 << 20

        def __init__(self, n: int) -> None:
            self.n = n

        def dropped(self) -> int:
            return self.n

    monkeypatch.setattr(RxQueue, "attach", classmethod(
        lambda cls, bus, *a, name="", **kw: Counted(0 if name == "bus monitor" else 5)))
    res = run_hil(load_scenario("paper", ["run.duration_s=0.05"]), HilOptions())
    assert res.summary()["busload"]["rx_dropped"] == 0
    warned = [r.getMessage() for r in caplog.records if "received frames" in r.getMessage()]
    assert len(warned) == 8 and any("the controller's socket dropped 5" in w for w in warned)


def _frame(k: int) -> can.Message:
    return can.Message(timestamp=k * 0.01, arbitration_id=0x101, data=b"\x01\x02\x03\x04",
                       is_extended_id=False)


def test_a_log_that_cannot_be_written_stops_the_run_naming_it() -> None:
    """/dev/full fails the write that reaches it: raised where the run is, named; the frames
    are still measured, the log is not written again, and the error is kept for the end of
    the run (the notifier's thread hands it to on_error, which is not a listener error)."""
    from pathlib import Path

    mon = Monitor(Path("/dev/full"), "vcan0", 250_000, "exact")
    with pytest.raises(OSError) as caught:
        for k in range(100_000):  # more than the writer's buffer holds
            mon.on_message_received(_frame(k))
    assert caught.value.filename == "/dev/full"
    mon.on_error(caught.value)  # as python-can's Notifier does
    failed_at = k
    for j in range(failed_at + 1, failed_at + 11):  # later: measured, not written, no error
        mon.on_message_received(_frame(j))
    mon.stop()
    assert mon.meter.report().data["total"]["frames"] == failed_at + 11
    assert mon.meter.report().data["listener_errors"] == 0
    with pytest.raises(OSError) as again:
        mon.check_written()
    assert again.value is caught.value


def test_a_log_whose_last_buffer_cannot_be_written_is_an_error_at_the_end() -> None:
    from pathlib import Path

    mon = Monitor(Path("/dev/full"), "vcan0", 250_000, "exact")
    mon.on_message_received(_frame(0))  # fits in the buffer
    mon.stop()  # (no exception here: it would replace one on its way out)
    with pytest.raises(OSError) as caught:
        mon.check_written()
    assert caught.value.filename == "/dev/full"


@pytest.mark.parametrize("interface", ["inproc", "virtual"])
def test_hil_on_a_full_disk_stops_naming_its_bus_log(tmp_path, monkeypatch, interface) -> None:
    import dphil.run.monitor as monitor

    monkeypatch.setattr(monitor, "open_writer",
                        lambda path, channel: can.CanutilsLogWriter("/dev/full", channel))
    sc = load_scenario("paper", ["run.duration_s=20"])
    with pytest.raises(OSError) as caught:
        run_hil(sc, HilOptions(interface=interface), tmp_path)
    assert caught.value.filename == str(tmp_path / "bus.log")
