"""dphil sweep: local pool and Dask cluster give the same table; the Pareto front; outputs."""

from __future__ import annotations

import csv
import json

import pytest

from dphil.cli.main import main
from dphil.run.sweep import busload_pct, command_frame_bits, grid, pareto_front

TINY = ["sweep", "--delta", "0.5,1.0", "--epsilon", "0.1", "--d", "0.1", "--seeds", "1",
        "--duration", "5", "--quiet"]


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as c:
        yield c


def test_pareto_front_hand_made():
    pts = [(10, 5.0), (20, 3.0), (15, 6.0), (30, 3.0), (40, 1.0), (20, 3.0), (5, 9.0), (25, 4)]
    front = pareto_front(pts)
    assert front == [6, 0, 1, 5, 4]  # by increasing x; the duplicate (20, 3) stays
    assert pareto_front([]) == []
    assert pareto_front([(1, 1)]) == [0]
    assert pareto_front([(1, 2), (1, 1)]) == [1]  # same x, worse y: dominated


def test_grid_sorted_and_overrides():
    pts = grid([1.0, 0.5], [0.1], [0.2, 0.1], [2, 1], hs=[6.0, 4.0])
    assert len(pts) == 16
    assert pts == sorted(pts)
    assert pts[0].hs_m == 4.0 and pts[0].delta == 0.5 and pts[0].d == 0.1 and pts[0].seed == 1
    ov = pts[0].overrides()
    assert "trigger.delta=[0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]" in ov
    assert "environment.waves.hs_m=4.0" in ov


def test_busload_estimate_uses_the_command_frame():
    assert command_frame_bits() == 55 + 10 * 4  # 11-bit ID, 4 bytes, worst-case stuffing
    # all 7 channels every 10 ms for 1 s at 250 kbit/s
    assert busload_pct(700, 1.0) == pytest.approx(100 * 700 * 95 / 250_000)


def test_local_pool_and_dask_give_the_same_table(tmp_path, cluster):
    local, dask = tmp_path / "local", tmp_path / "dask"
    assert main([*TINY, "--workers", "2", "--out", str(local)]) == 0
    assert main([*TINY, "--scheduler", cluster.scheduler_address, "--out", str(dask)]) == 0
    for name in ("sweep.csv", "sweep.json", "sweep.md"):
        assert (local / name).read_text() == (dask / name).read_text(), name
    assert (local / "pareto.png").stat().st_size > 1000
    rows = list(csv.DictReader((local / "sweep.csv").read_text().splitlines()))
    assert [float(r["delta"]) for r in rows] == [0.5, 1.0]
    for r in rows:
        assert int(r["total_tx"]) == sum(int(r[f"tc_{c}"]) for c in
                                         ("p1", "p2", "p3", "p4", "p5", "p6", "beta6"))
        assert float(r["rms_position_m"]) > 0
    doc = json.loads((local / "sweep.json").read_text())
    assert doc["bus"]["bits_per_frame"] == 95 and doc["bus"]["stuffing"] == "worst"
    assert doc["pareto"] and all(a["pareto"] for a in doc["pareto"])
    assert "## Pareto front" in (local / "sweep.md").read_text()


def test_json_output_and_bad_input(tmp_path, capsys):
    assert main([*TINY[:-1], "--duration", "2", "--workers", "1", "--json",
                 "--out", str(tmp_path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["points"]) == 2
    assert main(["sweep", "--epsilon", "0", "--out", str(tmp_path), "--quiet"]) == 2
    assert "epsilon" in capsys.readouterr().err


@pytest.mark.slow
def test_27_point_sweep_on_a_cluster(tmp_path, cluster):
    out = tmp_path / "big"
    assert main(["sweep", "--delta", "0.5,1.0,1.5", "--epsilon", "0.05,0.1,0.2",
                 "--d", "0.05,0.1,0.2", "--seeds", "1", "--duration", "20", "--quiet",
                 "--scheduler", cluster.scheduler_address, "--out", str(out)]) == 0
    assert (out / "pareto.png").stat().st_size > 10_000
    rows = list(csv.DictReader((out / "sweep.csv").read_text().splitlines()))
    assert len(rows) == 27
    md = (out / "sweep.md").read_text()
    assert md.count("\n| ") >= 27 + 27 + 1
