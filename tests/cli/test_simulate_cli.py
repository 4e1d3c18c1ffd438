"""``dphil simulate`` and ``dphil compare`` write the documented files and schema."""

import json
from pathlib import Path

import pytest

from dphil.cli.main import main


def test_simulate_writes_summary_timeseries_and_plots(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "--duration", "20", "--seed", "2", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["trigger"] == "self" and s["duration_s"] == 20.0 and s["wall_s"] > 0
    assert set(s["metrics"]["mae"]) == {"x_m", "y_m", "psi_deg"}
    assert set(s["metrics"]["mai"]) == {"tau_u_N", "tau_v_N", "tau_r_Nm"}
    assert set(s["metrics"]["mtv"]) == {"tau_u_N", "tau_v_N", "tau_r_Nm"}
    assert [c["name"] for c in s["channels"]] == ["p1", "p2", "p3", "p4", "p5", "p6", "beta6"]
    assert all({"tc", "tti_min_s", "tti_max_s"} <= set(c) for c in s["channels"])
    assert (out / "timeseries.npz").exists() and (out / "transmissions.csv").exists()
    for name in s["figures"]:
        assert (out / name).stat().st_size > 1000


def test_simulate_rejects_bad_override(tmp_path, capsys):
    rc = main(["simulate", "--out", str(tmp_path), "--set", "controller.k_vv=1", "--quiet"])
    assert rc == 2
    assert "unknown key 'k_vv'" in capsys.readouterr().err


def test_compare_writes_tables(tmp_path):
    out = tmp_path / "cmp"
    assert main(["compare", "--duration", "10", "--out", str(out), "--quiet", "--no-plots"]) == 0
    md = (out / "compare.md").read_text()
    assert "Table 2" in md and "Table 3" in md and "1.4060" in md  # paper's MAE x beside ours
    data = json.loads((out / "compare.json").read_text())
    assert set(data) == {"self", "periodic", "periodic-matched", "event"}
    assert data["periodic"]["channels"][0]["tc"] == 1000


@pytest.mark.slow
def test_two_ctrl_c_stop_simulate_with_its_figure_workers(tmp_path):
    """Two Ctrl-C at the terminal (SIGINT to the process group, 50 ms apart) while the figure
    workers run: exit 130 at once, one line, no process left."""
    import os
    import signal
    import subprocess
    import sys
    import time

    p = subprocess.Popen([sys.executable, "-m", "dphil", "simulate", "--duration", "120",
                          "--out", str(tmp_path / "run")], start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # until the workers are up (the loop has begun)
        kids = subprocess.run(["ps", "-o", "pid=", "--ppid", str(p.pid)],
                              capture_output=True, text=True).stdout.split()
        if len(kids) >= 2:
            break
        time.sleep(0.05)
    assert len(kids) >= 2, "the figure workers did not start"
    for _ in range(2):
        os.killpg(p.pid, signal.SIGINT)
        time.sleep(0.05)
    try:
        _, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130 and err.strip() == "dphil simulate: interrupted", err
    for pid in kids:
        stat = Path(f"/proc/{pid}/stat")
        assert not stat.exists() or stat.read_text().split()[2] == "Z", pid


def test_a_directory_used_again_holds_only_the_new_run(tmp_path):
    """An earlier run's or comparison's files are removed before a command writes: a report of
    the directory cannot mix two runs (nor show the figures of a run drawn before)."""
    out = tmp_path / "d"
    assert main(["compare", "--duration", "1", "--no-plots", "--out", str(out), "-q"]) == 0
    (out / "fig4a_trajectory.png").write_bytes(b"an earlier run's figure")
    (out / "fig5_trigger_intervals.png.part").write_bytes(b"a killed run's, half written")
    assert main(["simulate", "--duration", "1", "--seed", "7", "--no-plots", "--out", str(out),
                 "-q"]) == 0
    top = {p.name for p in out.iterdir() if p.is_file()}
    assert not {"compare.json", "compare.md", "fig4a_trajectory.png",
                "fig5_trigger_intervals.png.part"} & top, top
    assert json.loads((out / "summary.json").read_text())["seed"] == 7
    assert main(["compare", "--duration", "1", "--no-plots", "--out", str(out), "-q"]) == 0
    for run in ("self", "periodic", "periodic-matched", "event"):
        assert json.loads((out / run / "summary.json").read_text())["seed"] != 7
    assert "summary.json" not in {p.name for p in out.iterdir()}  # the simulate run's, gone
