"""HIL with all nodes in this process, on dphil's in-process bus (the default) and on
python-can's virtual bus: equivalence with the in-process simulation, real-time lateness,
per-channel bus load on the bus itself."""

import json

import pytest

from dphil.canbus.buslog import FrameTap
from dphil.run.hil import HilOptions, frames_from_log, run_hil
from dphil.run.sim import simulate
from dphil.scenario import load_scenario

COMMAND_IDS = set(range(0x101, 0x108))


@pytest.fixture(scope="module")
def short():
    return load_scenario("paper", ["run.duration_s=20.0"])


@pytest.fixture(scope="module", params=["inproc", "virtual"])
def lockstep(request, short, tmp_path_factory):
    out = tmp_path_factory.mktemp(f"hil-{request.param}")
    hil = run_hil(short, HilOptions(interface=request.param), out)
    assert hil.bus.interface == request.param
    return hil, out


def test_inproc_is_the_default():
    assert HilOptions().interface == "inproc"


def test_lockstep_equals_simulation_frame_for_frame(short, lockstep, tmp_path):
    hil, out = lockstep
    tap = FrameTap(tmp_path / "sim.log", short.run.dt_s)
    sim = simulate(short, "self", tap=tap)
    tap.close()
    a = frames_from_log(tmp_path / "sim.log", COMMAND_IDS)
    b = frames_from_log(out / "bus.log", COMMAND_IDS)
    assert len(a) == len(sim.tx) > 40
    assert a == b  # same command frames, same sim instants, same payloads (counter + CRC)
    assert sim.tx == hil.run.tx
    sa, sb = sim.summary(), hil.run.summary()
    assert json.dumps(sa["metrics"]) == json.dumps(sb["metrics"])
    assert sa["channels"] == sb["channels"]


def test_bus_load_measured_on_the_bus(lockstep):
    hil, _ = lockstep
    s = hil.summary()
    bl = s["busload"]
    assert bl["bitrate"] == 250000 and bl["stuffing"] == "exact"
    chans = {c["channel"]: c for c in bl["channels"]}
    tx = hil.run.channel_times()
    for ch in ("p1", "p2", "p3", "p4", "p5", "p6", "beta6"):
        assert chans[ch]["frames"] == len(tx[ch])  # the bus saw every transmission
    assert chans["sync"]["frames"] == hil.run.n_steps
    assert bl["sim_only"]["frames"] == hil.run.n_steps
    assert bl["total"]["frames"] == bl["operational"]["frames"] + bl["sim_only"]["frames"]
    # nothing was rejected by any receiver on a clean bus
    for node in s["nodes"].values():
        totals = node["decode"]["totals"]
        assert set(totals) <= {"OK"}, totals


@pytest.mark.parametrize("interface", ["inproc", "virtual"])
def test_realtime_reports_lateness(tmp_path, interface):
    sc = load_scenario("paper", ["run.duration_s=1.0"])
    hil = run_hil(sc, HilOptions(interface=interface, mode="realtime"), tmp_path)
    assert hil.run.wall_s > 0.9  # it ran on the wall clock (1 s), not as fast as possible
    for role, node in hil.nodes.items():
        lat = node["lateness"]
        assert lat["steps"] == 100, role
        assert 0.0 <= lat["p50_ms"] <= lat["p99_ms"] <= lat["max_ms"]  # figures: bench/
    s = hil.summary()
    assert s["busload"]["total"]["frames"] > 100
    rt = s["realtime"]  # how it was scheduled: one pacing thread, SCHED_FIFO if permitted
    assert rt["pacing"] == "one pacing thread" and rt["nodes"] == 8
    assert rt["policy"] in ("SCHED_FIFO", "SCHED_OTHER")
    assert (rt["policy"] == "SCHED_FIFO") == (rt["sched_fifo"] == "used")


def test_cli_hil_writes_outputs(tmp_path, capsys):
    from dphil.cli.main import main

    out = tmp_path / "run"
    assert main(["hil", "--duration", "5", "--out", str(out), "--no-plots"]) == 0
    printed = capsys.readouterr().out
    assert "Cmd_p1" in printed and "operational" in printed  # the per-channel bus-load table
    s = json.loads((out / "summary.json").read_text())
    assert {"metrics", "channels", "busload", "nodes"} <= set(s)
    b = json.loads((out / "busload.json").read_text())
    assert {"bitrate", "stuffing", "duration_s", "total", "ids"} <= set(b)
    assert (out / "bus.log").stat().st_size > 0


def test_cli_hil_processes_need_socketcan(tmp_path, capsys):
    from dphil.cli.main import main

    assert main(["hil", "--processes", "--out", str(tmp_path)]) == 2
    assert "socketcan" in capsys.readouterr().err


def test_realtime_spin_is_the_one_asked_for_and_ctrl_c_keeps_the_scheduling(tmp_path):
    sc = load_scenario("paper", ["run.duration_s=2.0"])

    def stop_at_half(k: int, *_: object) -> None:
        if k >= 100:
            raise KeyboardInterrupt

    hil = run_hil(sc, HilOptions(mode="realtime", spin_s=0.002), tmp_path, progress=stop_at_half)
    s = hil.summary()
    assert s["interrupted"] is True and 0.9 < s["duration_s"] < 2.0  # the 100 steps done
    assert s["bounded"]["finite"] is True  # the controller's last rows were written too
    rt = s["realtime"]  # an interrupted run still says how it was paced
    assert rt is not None and rt["spin_ms"] == 2.0 and rt["nodes"] == 8


def test_cli_spin_ms_out_of_range_is_one_line(capsys):
    from dphil.cli.main import main

    for bad in ("11", "-1", "nan", "fast"):
        with pytest.raises(SystemExit) as stop:
            main(["hil", "--mode", "realtime", "--spin-ms", bad, "--duration", "1"])
        assert stop.value.code == 2
        err = capsys.readouterr().err
        assert "--spin-ms" in err and "0 to 10" in err and "Traceback" not in err, err


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_ctrl_c_before_the_first_step_is_done_reports_nothing(tmp_path, mode):
    sc = load_scenario("paper", ["run.duration_s=1.0"])

    def stop_at_once(k: int, *_: object) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):  # no step done: no result to summarise
        run_hil(sc, HilOptions(mode=mode), tmp_path, progress=stop_at_once)


def test_spin_that_leaves_no_sleep_or_does_not_apply_is_refused(capsys):
    from dphil.cli.main import main
    from dphil.errors import UsageError

    for argv, says in ((["--mode", "realtime", "--spin-ms", "6"], "to half a step"),
                       (["--spin-ms", "1"], "only for --mode realtime")):
        assert main(["hil", *argv, "--duration", "1", "--no-plots", "-q"]) == 2
        err = capsys.readouterr().err
        assert says in err and "--spin-ms" in err and "Traceback" not in err, err
    sc = load_scenario("paper", ["run.duration_s=1.0"])
    for bad in (float("nan"), -0.001, 0.006):
        with pytest.raises(UsageError, match=r"HilOptions\.spin_s"):
            run_hil(sc, HilOptions(mode="realtime", spin_s=bad))


def test_the_default_spin_fits_any_step(tmp_path):
    """No --spin-ms: 1 ms, or half a step where steps are shorter than 2 ms."""
    sc = load_scenario("paper", ["run.dt_s=0.001", "run.duration_s=0.2"])
    assert run_hil(sc, HilOptions(), tmp_path / "a").run.n_steps == 200  # lockstep
    hil = run_hil(sc, HilOptions(mode="realtime"), tmp_path / "b")
    assert hil.realtime is not None and hil.realtime["spin_ms"] == 0.5


def test_hil_puts_the_signal_handlers_back_whichever_way_it_ends():
    import signal
    import sys

    from dphil.cli.main import main

    before = sys.unraisablehook, signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    assert main(["hil", "-i", "socketcan", "-c", "can0", "--duration", "1", "-q"]) == 2  # refused
    assert (sys.unraisablehook, signal.getsignal(signal.SIGINT),
            signal.getsignal(signal.SIGTERM)) == before


@pytest.mark.parametrize("interface", ["inproc", "virtual"])
def test_the_same_run_writes_the_same_bus_log(tmp_path, interface):
    """Each run has a private channel of its own (a random name): it is not in the log, so
    two runs of the same scenario and seed write the same bus.log, byte for byte."""
    sc = load_scenario("paper", ["run.duration_s=1.0"])
    for d in ("a", "b"):
        run_hil(sc, HilOptions(interface=interface), tmp_path / d)
    a, b = (tmp_path / d / "bus.log" for d in ("a", "b"))
    assert a.read_bytes() == b.read_bytes() and a.read_text().startswith("(0.000000) vcan0 ")
