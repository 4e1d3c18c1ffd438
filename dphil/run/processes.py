"""One OS process per node: start them, watch them, stop them, and put the run back together.

The orchestrator starts the followers (ECUs, controller) first and the time-master plant last,
once every follower has said READY; it logs and measures the bus from its own socket; if a node
exits with an error or dies, it stops the others, says which node died, and fails the run.  Child
processes get PR_SET_PDEATHSIG, so they die with the orchestrator: no orphans.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from dphil.canbus.logformats import log_name
from dphil.errors import RunError, UsageError
from dphil.run.fork import ChildProcess, ForkedProcess, die_with_parent
from dphil.run.hilresult import HilOptions, HilResult, warn_node_drops
from dphil.run.roles import ROLES
from dphil.scenario import Scenario

log = logging.getLogger(__name__)


class NodeFailure(RunError):
    """A node process exited with an error or was killed."""

    def __init__(self, role: str, returncode: int, stderr_tail: str, how: str = "") -> None:
        how = how or (f"killed by signal {-returncode}" if returncode < 0
                      else f"exited with code {returncode}")
        super().__init__(f"node {role} {how}" + (f"; its last words: {stderr_tail}"
                                                  if stderr_tail else ""))
        self.role = role
        self.returncode = returncode


Launch = Literal["fork", "exec"]


class NodeTimeout(RunError, TimeoutError):
    """Nodes did not get ready, or did not finish, in time."""


@dataclass
class NodeProcess:
    """One started node."""

    role: str
    proc: ChildProcess
    stderr_path: Path
    ready: bool = False

    def stderr_tail(self, lines: int = 5) -> str:
        try:
            text = self.stderr_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])


@dataclass
class ProcessGroup:
    """Starts commands as child processes and watches them as a unit."""

    workdir: Path
    procs: list[NodeProcess] = field(default_factory=list)

    def start(self, role: str, argv: list[str], env: dict[str, str] | None = None,
              launch: Launch = "exec", gated: bool = False) -> NodeProcess:
        """Start ``argv`` for ``role``; stdout is a pipe (READY line), stderr a file.

        ``launch="fork"`` forks this process instead of executing ``argv[0]`` (``env`` is
        set in the child); ``gated`` children wait for ``release``."""
        err = self.workdir / f"{role}.stderr"
        proc: ChildProcess
        if launch == "fork":
            proc = ForkedProcess(argv, err, env, gated=gated)
        else:
            with open(err, "w") as err_file:  # the child keeps its own descriptor
                proc = subprocess.Popen(
                    argv, stdout=subprocess.PIPE, stderr=err_file, text=True, env=env,
                    preexec_fn=die_with_parent,
                )
        (self.workdir / f"{role}.pid").write_text(f"{proc.pid}\n")
        np_ = NodeProcess(role, proc, err)
        self.procs.append(np_)
        return np_

    def wait_ready(self, procs: list[NodeProcess], timeout_s: float) -> None:
        """Block until each of ``procs`` printed a READY line; a process that dies or ends
        its output first is a failure.  Reads the pipes unbuffered (os.read), so that a READY
        arriving in one write with other lines is never left unseen in a buffer."""
        deadline = time.monotonic() + timeout_s
        pending = {p.proc.stdout.fileno(): p for p in procs if p.proc.stdout}
        partial = dict.fromkeys(pending, b"")
        while pending:
            self.check()
            left = deadline - time.monotonic()
            if left <= 0:
                roles = ", ".join(p.role for p in pending.values())
                raise NodeTimeout(f"nodes not ready within {timeout_s:g} s: {roles}")
            readable, _, _ = select.select(list(pending), [], [], min(left, 0.2))
            for fd in readable:
                p = pending[fd]
                chunk = os.read(fd, 65536)
                if not chunk:  # EOF before READY: it ended or closed its output
                    if p.proc.poll() is None:
                        with contextlib.suppress(subprocess.TimeoutExpired):
                            p.proc.wait(timeout=5.0)
                    self.check()
                    raise NodeFailure(p.role, p.proc.poll() or 0, p.stderr_tail(),
                                      "ended its output before READY")
                lines = (partial[fd] + chunk).split(b"\n")
                partial[fd] = lines.pop()
                if any(line.strip() == b"READY" for line in lines):
                    p.ready = True
                    del pending[fd]

    def check(self) -> None:
        """Raise NodeFailure if any node exited with an error."""
        for p in self.procs:
            rc = p.proc.poll()
            if rc is not None and rc != 0:
                raise NodeFailure(p.role, rc, p.stderr_tail())

    def wait_all(self, timeout_s: float | None, poll_s: float = 0.2,
                 on_poll: Any = None) -> None:
        """Wait for every node to finish; the first failure raises NodeFailure."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            self.check()
            if all(p.proc.poll() is not None for p in self.procs):
                return
            if deadline is not None and time.monotonic() > deadline:
                raise NodeTimeout("nodes still running at the deadline: " + ", ".join(
                    p.role for p in self.procs if p.proc.poll() is None))
            if on_poll is not None:
                on_poll()
            time.sleep(poll_s)

    def stop(self, grace_s: float = 3.0) -> list[str]:
        """Terminate every node still running (SIGTERM, then SIGKILL); returns their roles."""
        alive = [p for p in self.procs if p.proc.poll() is None]
        for p in alive:
            p.proc.terminate()
        deadline = time.monotonic() + grace_s
        for p in alive:
            try:
                p.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.proc.kill()
                p.proc.wait()
        for p in self.procs:
            if isinstance(p.proc, ForkedProcess):
                p.proc.close_gate()
            if p.proc.stdout:
                p.proc.stdout.close()
        return [p.role for p in alive]


def role_argv(role: str, python: str, scenario_file: Path, channel: str, mode: str,
              trigger: str, period_s: float | None, timeout_s: float, workdir: Path,
              start_at: float | None) -> list[str]:
    """The command line that runs ``role`` as its own process."""
    if role.startswith("ecu"):
        argv = [python, "-m", "firmware_sim", "--thruster", role[3:]]
    else:
        argv = [python, "-m", "dphil", role]
    argv += ["--scenario", str(scenario_file), "--interface", "socketcan", "--channel", channel,
             "--mode", mode, "--timeout", str(timeout_s), "--ready-line", "--quiet",
             "--trace-out", str(workdir / f"{role}.npz"),
             "--report-out", str(workdir / f"{role}.json")]
    if role == "controller":
        argv += ["--trigger", trigger]
        if period_s is not None:
            argv += ["--period", str(period_s)]
    if start_at is not None:
        argv += ["--start-at", repr(start_at)]
    return argv


def _prepare(sc: Scenario, opts: HilOptions, out: Path | None,
             seed: int | None) -> tuple[Scenario, Path, Path]:
    """Checks, the scenario with the seed applied, the nodes' work directory and scenario file."""
    from dphil.scenario import save_scenario

    if opts.interface != "socketcan":
        raise UsageError("one process per node needs --interface socketcan (the virtual bus "
                         "works within one process only)")
    if opts.launch == "fork" and (opts.python or any(k.startswith("PYTHON")
                                                     for k in opts.extra_env)):
        raise UsageError("a forked node runs in this interpreter: an other interpreter or "
                         "PYTHON* variables need launch='exec' (--launch exec)")
    if seed is not None:
        sc = replace(sc, run=replace(sc.run, seed=seed))
    work = (out or Path("out") / "hil") / "nodes"
    work.mkdir(parents=True, exist_ok=True)
    for stale in work.glob("*.pid"):  # from an earlier run in the same directory
        stale.unlink()
    return sc, work, save_scenario(sc, work / "scenario.json")


class _BusWatch:
    """The orchestrator's own socket: logs and measures the bus while the nodes run."""

    def __init__(self, sc: Scenario, opts: HilOptions, channel: str, log_path: Path) -> None:
        import can

        from dphil.canbus.port import open_bus
        from dphil.canbus.rxqueue import RxQueue
        from dphil.run.monitor import Monitor

        self.bus, self.info = open_bus("socketcan", channel, None, receive_own_messages=False)
        # a slow orchestrator must not lose frames unseen
        self.rx = RxQueue.attach(self.bus, name="bus monitor", sees_all=True)
        self.monitor = Monitor(log_path, channel, opts.bitrate, opts.stuffing,
                               sc.run.dt_s if opts.mode == "lockstep" else None)
        self.notifier = can.Notifier(self.bus, [self.monitor], timeout=0.05)

    def close(self, read_all_s: float = 0.0) -> None:
        """Stop logging; with ``read_all_s`` (the nodes have ended) first wait, up to that
        long, until the monitor has read every frame that is queued for it: on a slow machine
        its 4-MiB queue holds a backlog of thousands at the end."""
        if read_all_s > 0.0:
            time.sleep(0.05)  # a frame sent last may still be on its way to the socket
            if self.rx is None or self.rx.queued_bytes() is None:
                time.sleep(0.2)  # the queue cannot be seen: a short linger
            elif not self.rx.wait_read(read_all_s):
                log.warning("the bus monitor had not read every frame after %g s: the last "
                            "ones are missing from the bus log", read_all_s)
        self.notifier.stop()
        if self.rx is not None:
            self.monitor.note_dropped(self.rx.dropped(), self.rx.rcvbuf_bytes)
        self.bus.shutdown()
        self.monitor.stop()


def run_processes(sc: Scenario, opts: HilOptions, out: Path | None, progress: Any,
                  seed: int | None) -> HilResult:
    """``dphil hil --processes``: every node its own process on a SocketCAN bus.

    Forked children are made before this process starts any thread (the monitor's notifier);
    the plant, the time master, is started last: gated (fork) or exec'd once the others are
    READY.  If anything fails, every node still running is stopped and the error raised."""
    sc, work, scenario_file = _prepare(sc, opts, out, seed)
    channel = opts.resolved_channel()
    start_at = time.time() + opts.start_margin_s if opts.mode == "realtime" else None
    group = ProcessGroup(work)
    env = {**os.environ, **opts.extra_env}

    def start(role: str, gated: bool = False) -> NodeProcess:
        argv = role_argv(role, opts.python or sys.executable, scenario_file, channel,
                         opts.mode, opts.trigger, opts.period_s, opts.timeout_s, work, start_at)
        return group.start(role, argv, env, launch=opts.launch, gated=gated)

    t0 = time.perf_counter()
    watch: _BusWatch | None = None
    try:
        followers = [start(r) for r in ROLES if r != "plant"]
        plant = start("plant", gated=True) if opts.launch == "fork" else None
        watch = _BusWatch(sc, opts, channel, work.parent / log_name(opts.log_format))
        group.wait_ready(followers, timeout_s=opts.ready_wait_s())
        if plant is None:
            plant = start("plant")
        elif isinstance(plant.proc, ForkedProcess):
            plant.proc.release()
        group.wait_ready([plant], timeout_s=opts.ready_wait_s())
        mon, n = watch.monitor, sc.run.n_steps  # the monitor's count (the meter's lags a block)

        def poll() -> None:
            mon.check_written()  # bus.log could not be written (a full disk): stop the run
            if progress is not None:
                progress(min(n - 1, mon.frames // 9), n, mon.frames)  # rough

        group.wait_all(timeout_s=None, on_poll=poll)
        wall = time.perf_counter() - t0
    except BaseException:
        stopped = group.stop()
        if watch is not None:
            watch.close()
        if stopped:
            log.warning("stopped nodes %s", ", ".join(stopped))
        raise
    watch.close(read_all_s=opts.timeout_s)
    group.stop()
    watch.monitor.check_written()
    return _collect(sc, opts, work, wall, watch)


def _collect(sc: Scenario, opts: HilOptions, work: Path, wall: float,
             watch: _BusWatch) -> HilResult:
    """The run put back together from each node's trace (npz) and report (JSON)."""
    import json

    from dphil.run.sim import RunResult
    from dphil.run.traces import load_trace

    traces: dict[str, Any] = {}
    tx: list[tuple[int, str, float]] = []
    nodes: dict[str, Any] = {}
    injected: dict[str, Any] = {}
    for role in ROLES:
        data, role_tx = load_trace(work / f"{role}.npz")
        traces.update({f"{role}.{k}": v for k, v in data.items()})
        if role_tx is not None:
            tx = role_tx
        nodes[role] = json.loads((work / f"{role}.json").read_text())
        if "faults" in nodes[role]:
            injected[role] = nodes[role].pop("faults")
    warn_node_drops(nodes)
    frames = {r: nodes[r]["port"]["sent"] for r in ROLES}
    events = sorted((int(k), r, str(t)) for r in ROLES for k, t in nodes[r].pop("events", []))
    res = RunResult(sc, opts.trigger, sc.run.seed, sc.run.n_steps, wall, traces, tx, frames,
                    opts.period_s, events)
    meter = watch.monitor.meter
    return HilResult(res, meter.report().data, watch.info, nodes, meter, injected)
