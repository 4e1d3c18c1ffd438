"""HIL on a real SocketCAN vcan0 (runs inside the QEMU guest, see .ci/vcan): one OS process per
node in lockstep, equivalent frame for frame to the in-process simulation; a real-time run;
dphil's bus log and bus-load figures against can-utils' candump and canbusload -e; a node
killed mid-run."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from dphil.buslog import FrameTap
from dphil.hil import HilOptions, frames_from_log, run_hil
from dphil.orchestrator import NodeFailure
from dphil.scenario import load_scenario
from dphil.sim import simulate

from . import canutils

pytestmark = pytest.mark.vcan

COMMAND_IDS = set(range(0x101, 0x108))
SLOW_START_S = 600.0  # Python under software emulation starts slowly: generous timeouts


def opts(**kw) -> HilOptions:
    return HilOptions(interface="socketcan", channel=canutils.interface(),
                      timeout_s=SLOW_START_S, **kw)


def test_multiprocess_lockstep_equals_simulation(artefact_dir: Path) -> None:
    sc = load_scenario("paper", ["run.duration_s=3.0"])
    with canutils.start_candump(artefact_dir / "candump.log") as dump:
        hil = run_hil(sc, opts(processes=True), artefact_dir / "hil")
        theirs = dump.stop()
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
    sc = load_scenario("paper", ["run.duration_s=3.0"])
    hil = run_hil(sc, opts(processes=True, mode="realtime"), artefact_dir / "rt")
    for role, node in hil.nodes.items():
        lat = node["lateness"]
        assert lat["steps"] == sc.run.n_steps, role
        assert lat["p50_ms"] <= lat["p99_ms"] <= lat["max_ms"]
    assert hil.busload["total"]["frames"] > sc.run.n_steps  # measurements at least
    (artefact_dir / "lateness.json").write_text(
        json.dumps({r: n["lateness"] for r, n in hil.nodes.items()}, indent=1))


def _pids_of(pattern: str) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if pattern in cmd:
                pids.append(int(entry.name))
    return pids


def test_killed_node_stops_the_run(artefact_dir: Path) -> None:
    sc = load_scenario("paper", ["run.duration_s=600.0"])
    out = artefact_dir / "killed"
    workdir = out / "nodes"

    def killer() -> None:
        deadline = time.monotonic() + SLOW_START_S
        while time.monotonic() < deadline:
            if (workdir / "plant.stderr").exists():
                time.sleep(3.0)  # let the run get going
                for pid in _pids_of(f"--trace-out {workdir}/ecu1.npz"):
                    os.kill(pid, signal.SIGKILL)
                return
            time.sleep(0.2)

    th = threading.Thread(target=killer, daemon=True)
    th.start()
    with pytest.raises(NodeFailure, match="node ecu1 killed by signal 9"):
        run_hil(sc, opts(processes=True), out)
    th.join(5)
    time.sleep(1.0)
    assert _pids_of(f"{workdir}/") == []  # no orphan node process left


def test_faults_same_in_processes_as_in_one_process(artefact_dir: Path) -> None:
    specs = '["drop:p1:0.3", "corrupt:fb2:0.05", "duplicate:pos:0.01"]'
    sc = load_scenario("paper", ["run.duration_s=3.0", f"faults.specs={specs}"])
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
