"""dphil report: one self-contained HTML file from a real run directory."""

from __future__ import annotations

import logging
import re

import pytest

from dphil.cli.main import main
from dphil.report.html import write_report


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert main(["simulate", "--duration", "10", "--out", str(out), "--quiet"]) == 0
    return out


def _busload_json(path):
    from dphil.busload.meter import BusLoadMeter
    from dphil.busload.report import to_json

    meter = BusLoadMeter()
    for k in range(200):
        meter.add_classical(k * 0.01, 0x120, False, False, 8, bytes(8))
        if k % 10 == 0:
            meter.add_classical(k * 0.01 + 0.001, 0x101, False, False, 4, bytes(4))
    path.write_text(to_json(meter.report().data))


def test_report_is_self_contained(run_dir):
    path = write_report(run_dir)
    assert path == run_dir / "report.html"
    text = path.read_text()
    assert not re.search(r"https?://", text)
    assert "<link" not in text and "<script" not in text
    assert not re.search(r"src=['\"](?!data:)", text)  # every image is a data URI
    n_figs = len(list(run_dir.glob("fig*.png")))
    assert n_figs >= 7 and (run_dir / "fig1_hysteresis.png").exists()
    assert text.count("src='data:image/png;base64,") == n_figs  # Fig. 1 once, from its file
    for caption in ("Fig. 1", "Fig. 4a", "Fig. 4b", "Fig. 4c", "Fig. 5", "Fig. 6", "Fig. 7"):
        assert caption in text
    assert "Table 2" in text and "Table 3" in text and "<td>1.406</td>" in text  # paper MAE x
    assert "269" in text  # paper TC of p1
    assert "real-time factor" in text and "<td>paper</td>" in text
    assert "Bus load" not in text


def test_report_cli_with_busload(run_dir, capsys):
    _busload_json(run_dir / "busload.json")
    try:
        assert main(["report", str(run_dir), "--title", "T1"]) == 0
        text = (run_dir / "report.html").read_text()
        assert "<title>T1</title>" in text and "Bus load" in text and "Per CAN ID" in text
        assert not re.search(r"https?://", text)
    finally:
        (run_dir / "busload.json").unlink()


def test_report_missing_dir(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "summary.json" in capsys.readouterr().err


def test_report_of_a_compare_directory(tmp_path, caplog):
    out = tmp_path / "cmp"
    assert main(["compare", "--duration", "3", "--no-plots", "--out", str(out), "--quiet"]) == 0
    text = write_report(out).read_text()
    assert "Self-triggered against baselines" in text and "periodic-matched" in text
    assert "<title>dphil compare: paper" in text
    # --no-plots: the report is written, with its tables and no figure at all
    assert text.count("src='data:image/png;base64,") == 0 and "Table 2" in text
    with_plots = write_report(out, plots=True).read_text()  # Fig. 1 and the overlay
    assert with_plots.count("src='data:image/png;base64,") == 2
    assert "The runs of the comparison overlaid" in with_plots
    # a damaged archive: the overlay without that run's line, said in one warning, no traceback
    (out / "self" / "timeseries.npz").write_bytes(b"PK\x03\x04 not a zip")
    (out / "periodic" / "timeseries.npz").write_bytes(b"")
    with caplog.at_level(logging.WARNING, logger="dphil.report.html"):
        damaged = write_report(out, plots=True).read_text()
    assert damaged.count("src='data:image/png;base64,") == 2
    warned = [r.getMessage() for r in caplog.records]
    assert len(warned) == 2 and all("its line is left out" in m for m in warned), warned


def test_faults_section_lists_injections_detections_and_reactions():
    from dphil.report.faults import MAX_REACTIONS, faults_section

    timeline = [{"t_s": 0.01 * i, "node": "controller", "event": "injected drop on p1",
                 "arbitration_id": "0x101"} for i in range(300)]
    timeline += [{"t_s": 5.0 + i, "node": "ecu2", "event": f"watchdog {i}"} for i in range(60)]
    s = {"faults": {"specs": ["drop:p1:0.2"], "injected_totals": {"dropped": 300, "delayed": 0},
                    "injected": {}, "detected": {"Cmd_p1": {"OK": 900, "OK_SOME_LOST": 40}},
                    "lost_by_counter": {"Cmd_p1": 290}, "rejected": 0, "timeline": timeline,
                    "unbalanced": []}}
    page = faults_section(s)
    assert "<h2>Faults</h2>" in page and "300 injection events" in page
    assert "dropped" in page and "delayed" not in page  # what was asked for, 0 or not
    zero = {**s["faults"], "specs": ["drop:p1:0.2", "delay:p2:0.1@0.05"]}
    assert "<td>delayed</td><td>0</td>" in faults_section({"faults": zero}).replace(" ", "")
    assert "OK_SOME_LOST" in page and "290" in page
    assert page.count("watchdog") == MAX_REACTIONS and "10 more in summary.json" in page
    assert faults_section({"faults": {**s["faults"], "specs": []}}) == ""
    assert faults_section({}) == ""


def test_table2_numbers_have_one_precision_and_names_a_reader_knows():
    from dphil.report.html import ITEM_LABELS, sig4

    assert [sig4(x) for x in (1.4060, 36.7429, 1435.8208, 8.622e5, None)] == [
        "1.406", "36.74", "1,436", "862,200", "-"]
    assert ITEM_LABELS["tau_r_Nm"] == "tau_r (yaw), N m"


def test_an_interrupted_run_says_so_at_the_top(run_dir, tmp_path):
    import json
    import shutil

    from dphil.report.html import header_section

    s = json.loads((run_dir / "summary.json").read_text())
    assert "interrupted" not in header_section(s, None)
    s["interrupted"] = True
    row = header_section(s, None)
    assert "<th>interrupted</th>" in row and f"after {s['duration_s']:.2f} s" in row
    cut = tmp_path / "cut"
    shutil.copytree(run_dir, cut)
    (cut / "summary.json").write_text(json.dumps(s))
    assert "covers only the steps done" in write_report(cut).read_text()
