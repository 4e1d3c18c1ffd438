"""The process group that runs one node per process: readiness, failure of a node, no orphans."""

import sys
import time

import pytest

from dphil.orchestrator import NodeFailure, ProcessGroup, role_argv

READY_AND_SLEEP = "print('READY', flush=True); import time; time.sleep(60)"


def test_a_dead_node_stops_the_others(tmp_path):
    g = ProcessGroup(tmp_path)
    nodes = [g.start(f"ecu{i}", [sys.executable, "-c", READY_AND_SLEEP]) for i in (1, 2)]
    dying = g.start("plant", [sys.executable, "-c",
                              "import sys, time; print('READY', flush=True); time.sleep(0.3); "
                              "sys.stderr.write('boom: lost the bus\\n'); sys.exit(3)"])
    g.wait_ready([*nodes, dying], timeout_s=20)
    with pytest.raises(NodeFailure, match=r"node plant exited with code 3.*boom: lost the bus"):
        g.wait_all(timeout_s=20)
    stopped = g.stop(grace_s=2)
    assert sorted(stopped) == ["ecu1", "ecu2"]
    assert all(p.proc.poll() is not None for p in g.procs)  # no orphan left


def test_killed_node_is_reported(tmp_path):
    g = ProcessGroup(tmp_path)
    a = g.start("ecu3", [sys.executable, "-c", READY_AND_SLEEP])
    b = g.start("controller", [sys.executable, "-c", READY_AND_SLEEP])
    g.wait_ready([a, b], timeout_s=20)
    a.proc.kill()
    time.sleep(0.2)
    with pytest.raises(NodeFailure, match="node ecu3 killed by signal 9"):
        g.wait_all(timeout_s=20)
    g.stop(grace_s=2)
    assert b.proc.poll() is not None


def test_not_ready_in_time(tmp_path):
    g = ProcessGroup(tmp_path)
    p = g.start("ecu1", [sys.executable, "-c", "import time; time.sleep(30)"])
    with pytest.raises(TimeoutError, match="ecu1"):
        g.wait_ready([p], timeout_s=0.5)
    g.stop(grace_s=1)


def test_role_argv(tmp_path):
    argv = role_argv("ecu4", "py", tmp_path / "s.json", "vcan0", "lockstep", "self", None, 5.0,
                     tmp_path, None)
    assert argv[:5] == ["py", "-m", "firmware_sim", "--thruster", "4"]
    assert "--ready-line" in argv and argv[argv.index("--channel") + 1] == "vcan0"
    argv = role_argv("controller", "py", tmp_path / "s.json", "vcan0", "lockstep", "periodic",
                     0.5, 5.0, tmp_path, None)
    assert argv[argv.index("--trigger") + 1] == "periodic" and "--period" in argv
