"""What users of python-can's and can-utils' tools expect of every command: --version, short
bus flags, one-line errors for a missing interface or a kernel without CAN, Ctrl-C exit 130."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from dphil.cli.main import SUBCOMMANDS, build_parser, main


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith("dphil ")


@pytest.mark.parametrize("cmd", [["controller"], ["plant"], ["ecu", "--thruster", "1"], ["hil"]])
def test_short_bus_flags_as_python_can(cmd):
    args = build_parser().parse_args([*cmd, "-i", "virtual", "-c", "x", "-b", "500000"])
    assert (args.interface, args.channel, args.bitrate) == ("virtual", "x", 500000)


def test_no_interface_configured_is_one_clear_line(monkeypatch, tmp_path, capsys):
    monkeypatch.delenv("CAN_INTERFACE", raising=False)
    monkeypatch.delenv("CAN_CHANNEL", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.canrc
    monkeypatch.chdir(tmp_path)  # no ./can.ini
    assert main(["controller", "--duration", "0.1"]) == 1
    err = capsys.readouterr().err
    assert "no CAN interface given: use -i/--interface" in err and "Traceback" not in err


def _kernel_has_can() -> bool:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (AttributeError, OSError):
        return False
    return True


@pytest.mark.skipif(_kernel_has_can(), reason="this kernel has SocketCAN")
def test_kernel_without_can_points_to_the_guest(capsys):
    assert main(["ecu", "--thruster", "1", "-i", "socketcan", "-c", "vcan0",
                 "--duration", "0.1"]) == 1
    err = capsys.readouterr().err
    assert "this kernel has no SocketCAN" in err and "docs/vcan.md" in err


def test_ctrl_c_exits_130_without_traceback(tmp_path):
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "dphil", "simulate", "--duration", "300",
                             "--out", str(tmp_path)], stderr=subprocess.PIPE, text=True)
    log = tmp_path / "bus.log"
    deadline = time.monotonic() + 120.0  # imports done and the run going: frames written
    while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 10_000):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err


@pytest.mark.parametrize("sig,rc", [("SIGINT", 130), ("SIGTERM", 143)])
def test_hil_stopped_by_a_signal_writes_what_it_ran(tmp_path, sig, rc):
    import json
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "dphil", "hil", "--duration", "300",
                             "--no-plots", "--quiet", "--out", str(tmp_path)],
                            stderr=subprocess.PIPE, text=True)
    log = tmp_path / "bus.log"
    deadline = time.monotonic() + 120.0  # imports done and the loop running: frames logged
    while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 10_000):
        time.sleep(0.05)
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == rc, err
    assert "Traceback" not in err and "interrupted after" in err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert 0 < summary["duration_s"] < 300.0
    assert (tmp_path / "bus.log").stat().st_size > 0 and (tmp_path / "busload.json").exists()
    # the figures cover the steps done: none of them is NaN (no trace row left unwritten)
    assert summary["bounded"]["finite"] is True
    assert all(v is not None for v in summary["metrics"]["mai"].values())


@pytest.mark.parametrize("sig,rc,said", [("SIGTERM", 143, "terminated (SIGTERM)"),
                                         ("SIGHUP", 129, "hung up (SIGHUP)")])
def test_sigterm_or_sighup_on_simulate_ends_it_as_ctrl_c(tmp_path, monkeypatch, capsys, sig,
                                                         rc, said):
    """SIGTERM, or SIGHUP (the terminal or ssh session closed), during `dphil simulate` ends it
    as Ctrl-C does: one line, no traceback, exit 128 + the signal, no trace spool left."""
    import os
    import signal

    import dphil.cli.progress as progress

    def bar(*args, **kwargs):
        def update(step, n_steps, frames):
            if step == 100:
                os.kill(os.getpid(), getattr(signal, sig))  # arrives in the middle of the run
        return update, lambda: None

    monkeypatch.setattr(progress, "progress_bar", bar)
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP)}
    assert main(["simulate", "--duration", "5", "--no-plots", "--out", str(tmp_path)]) == rc
    err = capsys.readouterr().err
    assert said in err and "Traceback" not in err
    assert {s: signal.getsignal(s) for s in before} == before  # the handlers are put back
    assert not list(tmp_path.glob(".traces-*"))  # the spool went with the run


def test_a_second_ctrl_c_in_the_clean_up_leaves_no_spool(tmp_path, monkeypatch, capsys):
    """A burst of Ctrl-C: the second lands while the trace spool is removed (it was left,
    half removed, in 6 of 20 tries: review); every later signal is only counted now."""
    import os
    import shutil
    import signal

    import dphil.cli.progress as progress
    import dphil.cli.simulate as simulate

    def bar(*args, **kwargs):
        def update(step, n_steps, frames):
            if step == 100:
                os.kill(os.getpid(), signal.SIGINT)
        return update, lambda: None

    real = shutil.rmtree

    def rmtree(path, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # the second Ctrl-C, as the removal begins
        real(path, *args, **kwargs)

    monkeypatch.setattr(progress, "progress_bar", bar)
    monkeypatch.setattr(simulate.shutil, "rmtree", rmtree)
    assert main(["simulate", "--duration", "5", "--no-plots", "--out", str(tmp_path)]) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["dphil simulate: interrupted"]
    assert not list(tmp_path.glob(".traces-*"))


def test_ready_timeout_and_json_out_flags():
    from dphil.run.hilresult import HilOptions

    args = build_parser().parse_args(["hil", "--processes", "--ready-timeout", "300"])
    assert args.ready_timeout == 300.0
    assert HilOptions(ready_timeout_s=300.0).ready_wait_s() == 300.0
    assert HilOptions(timeout_s=90.0).ready_wait_s() == 90.0  # default: 60 s or --timeout
    assert HilOptions().ready_wait_s() == 60.0
    with pytest.raises(SystemExit):
        build_parser().parse_args(["hil", "--ready-timeout", "nan"])
    assert build_parser().parse_args(["busload", "x.log", "--json-out", "r.json"]).json == "r.json"


def test_fd_flags_as_python_can_takes_them():
    from dphil.cli.common import fd_kwargs
    from dphil.config import ConfigError

    p = build_parser()
    assert fd_kwargs(p.parse_args(["ecu", "--thruster", "1"])) == {}
    assert fd_kwargs(p.parse_args(["ecu", "--thruster", "1", "--fd"])) == {"fd": True}
    assert fd_kwargs(p.parse_args(["controller", "--fd", "--data-bitrate", "2000000"])) == {
        "fd": True, "data_bitrate": 2_000_000}
    with pytest.raises(ConfigError, match="needs --fd"):
        fd_kwargs(p.parse_args(["plant", "--data-bitrate", "2000000"]))
    assert p.parse_args(["busload", "-i", "virtual", "-c", "x", "--fd"]).fd is True


def test_a_subcommand_imports_only_its_own_module(tmp_path, capsys):
    """``dphil busload`` starts without the simulation's modules (issue 12: a small log
    analysed in under 0.4 s); every subcommand is still listed where none is named."""
    log = tmp_path / "small.log"
    log.write_text("(0.000000) vcan0 123#00 R\n(0.010000) vcan0 123#01 R\n")
    code = ("import sys; from dphil.cli.main import main; "
            f"rc = main(['busload', {str(log)!r}, '-b', '500000', '-q']); "
            "sys.exit(10 * rc + any(m in sys.modules for m in "
            "('dphil.scenario', 'dphil.run.sim', 'matplotlib', 'dphil.cli.simulate')))")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
    for argv in (["simulat"], ["-h", "simulate"], ["--help", "busload"]):
        with pytest.raises(SystemExit):
            main(argv)
        cap = capsys.readouterr()
        out = cap.out + cap.err  # a misspelling (error) or the top-level help
        assert all(name in out for name in SUBCOMMANDS), (argv, out)


def test_a_quiet_run_imports_no_progress_bar_and_looks_up_no_version(tmp_path):
    """tqdm only for a bar that is drawn; the package version only for --version."""
    code = ("import sys; from dphil.cli import main as m; "
            "m._version = lambda: sys.exit(99); "
            f"rc = m.main(['simulate', '--duration', '0.05', '-q', '--no-plots', '--no-bus-log', "
            f"'--out', {str(tmp_path)!r}]); sys.exit(10 * rc + ('tqdm' in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


GARBAGE = """
import gc, io, sys, types
from dphil.cli.main import main
rc = main(sys.argv[1:])
def live(o):  # what a finalizer would still have to close or finish (not memory buffers)
    return ((isinstance(o, io.IOBase) and not isinstance(o, (io.BytesIO, io.StringIO))
             and not o.closed)
            or (isinstance(o, types.GeneratorType) and o.gi_frame is not None))
before = {id(o) for o in gc.get_objects() if live(o)}
gc.set_debug(gc.DEBUG_SAVEALL)  # the unreachable cycles, kept (their finalizers have run)
gc.collect()
bad = [repr(o)[:80] for o in gc.garbage if id(o) in before]
print(rc, bad)
sys.exit(10 * rc + bool(bad))
"""


@pytest.mark.slow  # two commands in fresh interpreters; .ci/run runs it
@pytest.mark.parametrize("argv", [["simulate", "--duration", "1"],
                                  ["hil", "--duration", "0.5", "--no-plots"]])
def test_a_command_leaves_no_open_file_in_cyclic_garbage(tmp_path, argv):
    """What console_main's gc.freeze() would leave unfinalized at exit: nothing that holds
    output (an open file, a generator inside a ``with``)."""
    res = subprocess.run([sys.executable, "-c", GARBAGE, *argv, "-q", "--out", str(tmp_path)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_the_cli_shows_warnings_only_also_of_libraries_that_log_info(tmp_path):
    log = tmp_path / "small.log"
    log.write_text("(0.000000) vcan0 123#00 R\n")
    code = ("import logging; from dphil.cli.main import main; "
            f"main(['busload', {str(log)!r}, '-b', '500000', '-q']); "
            "lg = logging.getLogger('distributed.scheduler'); lg.setLevel(logging.INFO); "
            "lg.info('State start'); lg.warning('a warning')")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0 and res.stderr == "dphil: a warning\n", res.stderr


def test_a_run_with_stdout_closed_exits_cleanly(tmp_path):
    res = subprocess.run(f"{sys.executable} -m dphil simulate --duration 1 -q --no-plots "
                         f"--out {tmp_path} >&-", shell=True, capture_output=True, text=True)
    assert res.returncode == 0 and res.stderr == "", res.stderr


_FULL, _CLOSED = ("> /dev/full", "No space left on device"), (">&-", "it is closed")


@pytest.mark.parametrize("args,to,why", [("--version", *_FULL), ("--version", *_CLOSED),
                                         ("--help", *_FULL), ("simulate --help", *_CLOSED),
                                         ("busload -h", *_FULL), ("", *_CLOSED)])
def test_what_cannot_be_printed_is_one_line(args, to, why):
    """Version or help to a full disk or a closed stdout: argparse drops the error (exit 0, no
    word); here one line and exit 1."""
    res = subprocess.run(f"{sys.executable} -m dphil {args} {to}", shell=True,
                         capture_output=True, text=True)
    assert res.returncode == 1 and "Traceback" not in res.stderr, res.stderr
    assert res.stderr.strip().splitlines() == [f"dphil: cannot write to standard output: {why}"]


@pytest.mark.parametrize("to,why", [_FULL, _CLOSED])
def test_json_asked_for_and_not_written_is_an_error(tmp_path, to, why):
    """``--json`` that cannot be written: one line naming standard output, exit 1 (closed,
    the JSON was dropped with exit 0: review)."""
    res = subprocess.run(f"{sys.executable} -m dphil simulate --duration 1 --no-plots --json "
                         f"--out {tmp_path} {to}", shell=True, capture_output=True, text=True)
    assert res.returncode == 1 and "Traceback" not in res.stderr, res.stderr
    errno = 28 if "full" in to else 9
    assert res.stderr.strip().splitlines() == [
        f"dphil simulate: [Errno {errno}] {why}: '<stdout>'"]


def test_help_to_a_reader_that_leaves_is_quiet():
    res = subprocess.run(f"{sys.executable} -m dphil simulate --help | head -1", shell=True,
                         capture_output=True, text=True)
    assert res.stdout.startswith("usage: dphil simulate") and res.stderr == "", res.stderr


def test_a_file_that_cannot_be_written_is_one_line(tmp_path, monkeypatch, capsys):
    """Disk full under transmissions.csv's buffer: one line naming it, exit 1, and no earlier
    run's summary beside this one."""
    import dphil.report.output as output

    class FullDisk:
        def __init__(self, fh: object) -> None:
            pass

        def writerow(self, row: object) -> None:
            raise OSError(28, "No space left on device")

    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text('{"an earlier run": true}\n')
    monkeypatch.setattr(output.csv, "writer", FullDisk)
    assert main(["simulate", "--duration", "1", "-q", "--no-plots", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left" in err[0] and "transmissions.csv" in err[0], err
    assert not (out / "summary.json").exists()
    assert not list(out.glob("transmissions.csv*"))  # no cut file (nor its .part) left


@pytest.mark.parametrize("command", ["simulate", "compare", "hil", "sweep", "study"])
def test_an_out_that_is_a_file_is_a_usage_error_before_any_run(command, tmp_path, capsys):
    (tmp_path / "afile").write_text("mine")
    assert main([command, "--out", str(tmp_path / "afile"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"dphil {command}: --out {tmp_path / 'afile'}: exists and is not a directory "
                   "(outputs go in a directory)"]
    assert (tmp_path / "afile").read_text() == "mine"


def test_a_scenario_that_is_no_regular_file_is_refused(capsys):
    assert main(["simulate", "--scenario", "/dev/null", "--out", "unused"]) == 2
    assert "is not a regular file" in capsys.readouterr().err


def test_an_out_that_is_a_dangling_symlink_is_a_usage_error(tmp_path, capsys):
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere" / "x")
    assert main(["sweep", "--out", str(tmp_path / "dangling"), "-q"]) == 2  # before any run
    assert "which does not exist" in capsys.readouterr().err


def test_a_bus_log_cut_by_a_full_disk_is_not_left(tmp_path):
    """A file-size limit (as a full disk) while hil writes bus.log: one line naming it, exit
    1, and no cut log left that would read as the run's first part (review)."""
    import resource

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))

    res = subprocess.run([sys.executable, "-m", "dphil", "hil", "--duration", "30", "--no-plots",
                          "-q", "--out", str(tmp_path)], preexec_fn=limit,
                         capture_output=True, text=True)
    assert res.returncode == 1 and "Traceback" not in res.stderr, res.stderr
    assert res.stderr.strip().splitlines() == [
        f"dphil hil: [Errno 27] File too large: '{tmp_path / 'bus.log'}'"]
    assert not (tmp_path / "bus.log").exists()
