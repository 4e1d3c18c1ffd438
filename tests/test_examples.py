"""Every script in examples/ runs as written and prints what its docstring promises."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run(script: str, *args: str) -> str:
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / script), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_run_scenario():
    out = run("run_scenario.py", "20")
    assert "MAE x" in out and "beta6" in out and "command frames in all" in out


def test_analyse_log(tmp_path):
    out = run("analyse_log.py", str(tmp_path))
    assert (tmp_path / "bus.log").stat().st_size > 0
    assert "% of 250 kbit/s" in out and "p1" in out


@pytest.mark.parametrize("script", ["node_on_your_bus.py"])
def test_node_on_your_bus(script):
    assert "ECU 1 reports pitch" in run(script)


def test_library_names_import_lazily():
    code = ("import sys, dphil; assert 'dphil.run.sim' not in sys.modules; "
            "from dphil import simulate, analyse_log, run_hil, HilOptions, load_scenario; "
            "print(dphil.__version__)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert proc.stdout.strip()
