"""HIL on a real SocketCAN vcan0 (runs inside the QEMU guest, see .ci/vcan): one OS process per
node in lockstep, equivalent frame for frame to the in-process simulation; a real-time run;
dphil's bus log and bus-load figures against can-utils' candump and canbusload -e; a node
killed mid-run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dphil.canbus.buslog import FrameTap
from dphil.run.hil import HilOptions, frames_from_log, run_hil
from dphil.run.processes import NodeFailure
from dphil.run.sim import simulate
from dphil.scenario import load_scenario

from . import canutils

pytestmark = pytest.mark.vcan

COMMAND_IDS = set(range(0x101, 0x108))
#: how much slower than the host this machine runs Python (measured by the guest at boot)
SLOWDOWN = max(1.0, float(os.environ.get("DPHIL_VCAN_SLOWDOWN") or 1.0))
WAIT_S = 10.0 * SLOWDOWN  # the longest a node waits for a frame, or a test for a node


def opts(**kw) -> HilOptions:
    return HilOptions(interface="socketcan", channel=canutils.interface(),
                      timeout_s=WAIT_S, start_margin_s=0.2 * SLOWDOWN, **kw)


def test_multiprocess_lockstep_equals_simulation(artefact_dir: Path) -> None:
    sc = load_scenario("paper", ["run.duration_s=2.0"])
    with canutils.start_candump(artefact_dir / "candump.log") as dump:
        hil = run_hil(sc, opts(processes=True), artefact_dir / "hil")
        theirs = dump.stop()
    assert hil.busload["rx_dropped"] == 0, "the monitor's socket dropped frames (or cannot say)"
    assert all(n["port"]["rx_dropped"] == 0 for n in hil.nodes.values()), hil.nodes
    tap = FrameTap(artefact_dir / "sim.log", sc.run.dt_s)
    sim = simulate(sc, "self", tap=tap)
    tap.close()
    a = frames_from_log(artefact_dir / "sim.log", COMMAND_IDS)
    b = frames_from_log(artefact_dir / "hil" / "bus.log", COMMAND_IDS)
    assert len(a) >= 7
    assert [(round(t, 6), i, d) for t, i, d in a] == [(round(t, 6), i, d) for t, i, d in b]
    assert sim.tx == hil.run.tx
    assert json.dumps(sim.summary()["metrics"]) == json.dumps(hil.run.summary()["metrics"])
    # candump saw exactly what dphil's monitor logged: the same frames, each ID's frames in
    # the same order (frames of different senders may interleave differently per socket on SMP)
    ours = [(i, d) for _, i, d in frames_from_log(artefact_dir / "hil" / "bus.log")]
    seen = [(f.arbitration_id, bytes(f.data)) for f in theirs]
    assert sorted(seen) == sorted(ours)
    for arb in {i for i, _ in ours}:
        assert [d for i, d in seen if i == arb] == [d for i, d in ours if i == arb], hex(arb)


def test_busload_equals_canbusload_exact(artefact_dir: Path) -> None:
    sc = load_scenario("paper", ["run.duration_s=2.0"])
    box: dict[str, object] = {}

    def during() -> None:
        box["hil"] = run_hil(sc, opts(), artefact_dir / "hil")

    run = canutils.run_canbusload(2.5, during=during, mode="-e")
    (artefact_dir / "canbusload.txt").write_text(run.text)
    frames, bits, _ = run.totals()
    total = box["hil"].busload["total"]  # type: ignore[attr-defined]
    assert frames == total["frames"] > 0
    assert bits == total["bits"]


def test_realtime_multiprocess_few_seconds(artefact_dir: Path) -> None:
    sc = load_scenario("paper", ["run.duration_s=2.0"])
    hil = run_hil(sc, opts(processes=True, mode="realtime"), artefact_dir / "rt")
    for role, node in hil.nodes.items():
        lat = node["lateness"]
        assert lat["steps"] == sc.run.n_steps, role
        assert lat["p50_ms"] <= lat["p99_ms"] <= lat["max_ms"]
    assert hil.busload["total"]["frames"] > sc.run.n_steps  # measurements at least
    (artefact_dir / "lateness.json").write_text(
        json.dumps({r: n["lateness"] for r, n in hil.nodes.items()}, indent=1))


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


KILLER = """
import os, signal, sys, time
workdir, wait_s, settle_s = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
deadline = time.monotonic() + wait_s
while time.monotonic() < deadline:
    try:
        pid = int(open(os.path.join(workdir, "ecu1.pid")).read())
        open(os.path.join(workdir, "plant.pid")).close()
    except (OSError, ValueError):
        time.sleep(0.05)
        continue
    time.sleep(settle_s)  # let the run get going
    os.kill(pid, signal.SIGKILL)
    sys.exit(0)
sys.exit(1)
"""


def test_killed_node_stops_the_run(artefact_dir: Path) -> None:
    sc = load_scenario("paper", ["run.duration_s=600.0"])
    out = artefact_dir / "killed"
    workdir = out / "nodes"
    # the killer is a process, not a thread: nothing may run beside the orchestrator's forks
    killer = subprocess.Popen([sys.executable, "-c", KILLER, str(workdir), str(WAIT_S),
                               str(0.2 * SLOWDOWN)])
    with pytest.raises(NodeFailure, match="node ecu1 killed by signal 9"):
        run_hil(sc, opts(processes=True), out)
    assert killer.wait(timeout=WAIT_S) == 0
    pids = [int(f.read_text()) for f in workdir.glob("*.pid")]
    assert len(pids) == 8
    assert [p for p in pids if _alive(p)] == []  # no orphan node process left


def test_faults_same_in_processes_as_in_one_process(artefact_dir: Path) -> None:
    specs = '["drop:p1:0.3", "corrupt:fb2:0.05", "duplicate:pos:0.01"]'
    sc = load_scenario("paper", ["run.duration_s=2.0", f"faults.specs={specs}"])
    multi = run_hil(sc, opts(processes=True), artefact_dir / "multi")
    single = run_hil(sc, HilOptions(), artefact_dir / "single")  # python-can virtual
    fm, fs = multi.summary()["faults"], single.summary()["faults"]
    assert fm["injected_totals"] == fs["injected_totals"]
    assert fm["injected_totals"]["dropped"] > 0
    assert fm["unbalanced"] == [] and fs["unbalanced"] == []
    def operational(d):  # acks exist only across processes
        return {k: v for k, v in d.items() if not k.startswith(("Sim_ack", "Sim_sync"))}

    assert operational(fm["detected"]) == operational(fs["detected"])
    a = frames_from_log(artefact_dir / "multi" / "bus.log", COMMAND_IDS)
    b = frames_from_log(artefact_dir / "single" / "bus.log", COMMAND_IDS)
    assert [(round(t, 6), i, d) for t, i, d in a] == [(round(t, 6), i, d) for t, i, d in b]


def test_live_busload_equals_canbusload_on_cangen_traffic(artefact_dir: Path) -> None:
    """dphil's live meter and canbusload -e, both listening while can-utils' cangen (a
    generator dphil did not write) sends 400 random frames: the same frames and bits."""
    import threading

    import can

    from dphil.busload.live import measure_live
    from dphil.busload.meter import BusLoadMeter
    from dphil.canbus.rxqueue import RxQueue

    bus = can.Bus(interface="socketcan", channel=canutils.interface())
    meter = BusLoadMeter(bitrate=250_000, stuffing="exact")
    stop = threading.Event()
    # at the stop, the frames still queued are read first: under TCG beside a CPU-bound job
    # the reader lagged, and 19 of 400 were still queued, unread, at the stop
    th = threading.Thread(target=measure_live, args=(bus, meter),
                          kwargs={"stop": stop, "tick_s": 0.1,
                                  "rx": RxQueue.attach(bus, sees_all=True)}, daemon=True)

    def during() -> None:
        th.start()
        time.sleep(0.5)
        subprocess.run([canutils.require_tool("cangen"), canutils.interface(), "-n", "400",
                        "-g", "1", "-L", "r", "-D", "r", "-I", "r"], check=True, timeout=WAIT_S)

    run = canutils.run_canbusload(2.5, during=during, mode="-e")
    stop.set()
    th.join(WAIT_S)
    bus.shutdown()
    (artefact_dir / "canbusload.txt").write_text(run.text)
    frames, bits, _ = run.totals()
    assert frames == meter.frames == 400
    assert bits == meter.report().data["total"]["bits"]
