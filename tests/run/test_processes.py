"""The process group that runs one node per process: readiness, failure of a node, no orphans."""

import sys
import time

import pytest

from dphil.run.processes import NodeFailure, ProcessGroup, role_argv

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


NODE_MODULE = """
import atexit, logging, os, sys, threading, time
mode = sys.argv[1]
if mode == "early-exit":
    sys.exit(0)
if mode == "two-lines":
    sys.stdout.write("hello\\nREADY\\n")
    sys.stdout.flush()
    time.sleep(60)
print("READY", flush=True)
if mode == "fds":
    sys.stderr.write(" ".join(sorted(os.listdir("/proc/self/fd"), key=int)) + "\\n")
    sys.exit(0)
if mode == "message":
    sys.exit("fatal: the message a user must see")
if mode == "logging":
    logging.getLogger("x").warning("child warning")
    logging.getLogger("x").info("child info")
    sys.exit(0)
if mode == "atexit":
    out = sys.argv[2]
    atexit.register(lambda: open(out + ".atexit", "w").close())
    threading.Thread(target=lambda: (time.sleep(0.3), open(out + ".thread", "w").close())).start()
    sys.exit(0)
if mode == "env":
    sys.stderr.write(os.environ.get("DPHIL_TEST_VALUE", "unset") + "\\n")
    sys.exit(0)
if mode == "exit":
    sys.exit(int(sys.argv[2]))
if mode == "raise":
    raise RuntimeError("broken node")
time.sleep(60)
"""


@pytest.fixture
def node_module(tmp_path, monkeypatch):
    """A module ``fakenode`` importable by forked children: prints READY, then acts on argv."""
    (tmp_path / "fakenode.py").write_text(NODE_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    return ["python", "-m", "fakenode"]


def test_forked_node_runs_the_module_with_its_argv_and_env(tmp_path, node_module):
    g = ProcessGroup(tmp_path)
    a = g.start("ecu1", [*node_module, "exit", "0"], launch="fork")
    b = g.start("ecu2", [*node_module, "env"], {"DPHIL_TEST_VALUE": "forty-two"}, launch="fork")
    g.wait_ready([a, b], timeout_s=20)
    g.wait_all(timeout_s=20)
    assert a.proc.poll() == 0 and b.proc.poll() == 0
    assert b.stderr_tail() == "forty-two"
    g.stop()


def test_forked_node_failures_are_named(tmp_path, node_module):
    g = ProcessGroup(tmp_path)
    p = g.start("plant", [*node_module, "raise"], launch="fork")
    g.wait_ready([p], timeout_s=20)
    with pytest.raises(NodeFailure, match=r"node plant exited with code 1.*broken node"):
        g.wait_all(timeout_s=20)
    g.stop()
    g = ProcessGroup(tmp_path)
    q = g.start("ecu5", [*node_module, "sleep"], launch="fork")
    g.wait_ready([q], timeout_s=20)
    q.proc.kill()
    with pytest.raises(NodeFailure, match="node ecu5 killed by signal 9"):
        g.wait_all(timeout_s=20)
    g.stop()


def test_gated_fork_waits_for_release(tmp_path, node_module):
    g = ProcessGroup(tmp_path)
    p = g.start("plant", [*node_module, "exit", "0"], launch="fork", gated=True)
    with pytest.raises(TimeoutError, match="plant"):
        g.wait_ready([p], timeout_s=0.5)  # held at the gate: no READY
    p.proc.release()
    g.wait_ready([p], timeout_s=20)
    assert p.proc.wait(timeout=20) == 0
    g.stop()


def test_fork_launcher_needs_a_module_command(tmp_path):
    with pytest.raises(ValueError, match="python -m MODULE"):
        ProcessGroup(tmp_path).start("ecu1", [sys.executable, "-c", "pass"], launch="fork")


def test_forked_node_sees_only_its_own_descriptors(tmp_path, node_module):
    g = ProcessGroup(tmp_path)
    a = g.start("ecu1", [*node_module, "sleep"], launch="fork")
    b = g.start("plant", [*node_module, "sleep"], launch="fork", gated=True)
    c = g.start("ecu2", [*node_module, "fds"], launch="fork")  # forked after a and b
    g.wait_ready([a, c], timeout_s=20)
    assert c.proc.wait(timeout=20) == 0
    # /proc/self/fd lists the descriptor os.listdir itself opened: 0-2 and that one
    assert len(c.stderr_tail().split()) == 4, c.stderr_tail()
    b.proc.release()
    g.wait_ready([b], timeout_s=20)
    g.stop()


def test_forked_node_exit_message_is_printed(tmp_path, node_module):
    g = ProcessGroup(tmp_path)
    p = g.start("ecu1", [*node_module, "message"], launch="fork")
    g.wait_ready([p], timeout_s=20)
    with pytest.raises(NodeFailure, match="fatal: the message a user must see"):
        g.wait_all(timeout_s=20)
    g.stop()


def test_forked_node_logs_to_its_own_stderr(tmp_path, node_module, caplog):
    import logging

    caplog.set_level(logging.INFO)  # the parent captures INFO: the child must not inherit it
    g = ProcessGroup(tmp_path)
    p = g.start("ecu1", [*node_module, "logging"], launch="fork")
    g.wait_ready([p], timeout_s=20)
    assert p.proc.wait(timeout=20) == 0
    assert p.stderr_tail() == "child warning"
    assert "child" not in caplog.text
    g.stop()


def test_forked_node_runs_atexit_and_waits_for_its_threads(tmp_path, node_module):
    g = ProcessGroup(tmp_path)
    p = g.start("ecu1", [*node_module, "atexit", str(tmp_path / "mark")], launch="fork")
    g.wait_ready([p], timeout_s=20)
    assert p.proc.wait(timeout=20) == 0
    assert (tmp_path / "mark.atexit").exists() and (tmp_path / "mark.thread").exists()
    g.stop()


@pytest.mark.parametrize("launch", ["fork", "exec"])
def test_ready_after_another_line_in_one_write(tmp_path, node_module, launch):
    argv = [*node_module, "two-lines"] if launch == "fork" else [
        sys.executable, "-c", "import sys, time; sys.stdout.write('hello\\nREADY\\n'); "
        "sys.stdout.flush(); time.sleep(60)"]
    g = ProcessGroup(tmp_path)
    p = g.start("ecu1", argv, launch=launch)
    g.wait_ready([p], timeout_s=20)
    assert p.ready
    g.stop()


def test_node_ending_before_ready_fails_at_once(tmp_path, node_module):
    g = ProcessGroup(tmp_path)
    p = g.start("ecu1", [*node_module, "early-exit"], launch="fork")
    t0 = time.monotonic()
    with pytest.raises(NodeFailure, match="ecu1 ended its output before READY"):
        g.wait_ready([p], timeout_s=20)
    assert time.monotonic() - t0 < 5.0
    g.stop()
