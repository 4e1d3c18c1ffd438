"""Running one role (plant, controller or one thruster ECU) alone against a bus.

Used by ``dphil controller``, ``dphil ecu``, ``dphil plant`` (and ``python -m firmware_sim``),
both by the HIL orchestrator (one process per node) and by a user attaching one simulated role
to a real bus, e.g. dphil's controller against real thruster ECUs.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from dphil.cli.common import add_scenario_args, scenario_from_args
from dphil.config import ConfigError
from dphil.control.triggers import policy_name
from dphil.run.traces import save_trace

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def add_role_args(p: argparse.ArgumentParser) -> None:
    """Options every role takes."""
    add_scenario_args(p)
    p.add_argument("--interface", default=None,
                   help="python-can interface (socketcan, virtual, ...; default: python-can's "
                        "configuration, CAN_INTERFACE or ~/.canrc)")
    p.add_argument("--channel", default=None, help="bus channel, e.g. can0 or vcan0")
    p.add_argument("--bitrate", type=int, default=None,
                   help="bitrate to open the interface with, bit/s (if it needs one)")
    p.add_argument("--mode", default="realtime", choices=["lockstep", "realtime"],
                   help="realtime (default): step on the wall clock; lockstep: follow the "
                        "plant's sync frames (all-simulated runs only)")
    p.add_argument("--dbc", default=None, metavar="FILE",
                   help="DBC of the bus (default: the packaged dphil.dbc)")
    p.add_argument("--mapping", default=None, metavar="FILE",
                   help="TOML mapping of channels to the messages and signals of --dbc "
                        "(see docs/mapping.md)")
    p.add_argument("--start-at", type=float, default=None, metavar="EPOCH",
                   help="realtime: wall-clock time (Unix seconds) of step 0 (default: now)")
    p.add_argument("--timeout", type=float, default=30.0, metavar="S",
                   help="lockstep: longest wait for the next sync/ack frame (default 30)")
    p.add_argument("--trace-out", default=None, metavar="FILE",
                   help="write the node's trace (npz) here at the end")
    p.add_argument("--report-out", default=None, metavar="FILE",
                   help="write the node's statistics (JSON) here at the end")
    p.add_argument("--ready-line", action="store_true",
                   help="print READY on stdout once the bus is open (for the orchestrator)")
    p.add_argument("--quiet", action="store_true", help="only errors on stderr")


def make_codec(args: argparse.Namespace) -> Any:
    """The codec for the bus: dphil.dbc, or the user's DBC through a mapping file."""
    from dphil.canbus.codec import Codec

    if args.mapping:
        from dphil.canbus.mapping import MappedCodec

        if not args.dbc:
            raise ConfigError("--mapping needs --dbc (the DBC the mapping refers to)")
        return MappedCodec.from_files(args.dbc, args.mapping)
    return Codec.from_dbc(args.dbc)


def run_role(role: str, args: argparse.Namespace, arm_needed: bool = False) -> int:
    """Run ``role`` on the bus given by ``args`` until the scenario's duration is over."""
    from dphil.canbus.port import BusPort, id_filters, open_bus
    from dphil.nodes.safety import CommandGate, GatedController, SafetyLimits, reaches_hardware
    from dphil.run.lockstep import TRIGGER_OF_ROLE, LockstepTimeout, run_follower, run_master
    from dphil.run.realtime import lateness_stats, run_realtime
    from dphil.run.roles import ROLES, accepted_ids, make_node, node_id

    def say(text: str) -> None:
        if not args.quiet:
            print(f"dphil {role}: {text}", file=sys.stderr, flush=True)

    try:
        sc = scenario_from_args(args)
        codec = make_codec(args)
        trigger = policy_name(getattr(args, "trigger", "self"))
        node = make_node(role, sc, trigger, getattr(args, "period", None))
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        print(f"dphil {role}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    accept = accepted_ids(role, codec)
    kwargs: dict[str, Any] = {}
    if args.interface == "socketcan":
        kwargs["receive_own_messages"] = False
    try:
        bus, info = open_bus(args.interface, args.channel, args.bitrate,
                             can_filters=id_filters(accept, filter(codec.is_extended, accept))
                             if args.interface != "virtual" else None, **kwargs)
    except Exception as exc:  # python-can raises many kinds; say which bus failed
        print(f"dphil {role}: cannot open bus ({args.interface or 'from config'}, "
              f"{args.channel or 'from config'}): {exc}", file=sys.stderr)
        return EXIT_ERROR
    if sc.faults.active:  # the scenario's faults act on what this node sends (and a cut)
        from dphil.canbus.faults import wrap_bus

        t_start = time.monotonic()
        clock = None if args.mode == "lockstep" else (lambda: time.monotonic() - t_start)
        bus = wrap_bus(bus, role, sc.faults.specs, sc.faults.seed_for(sc.run.seed), clock,
                       codec=codec)
    # always say which bus was opened: python-can may have taken it from the environment
    print(f"dphil {role}: opened {info.describe()}", file=sys.stderr, flush=True)
    gate = None
    if role == "controller":
        hw = reaches_hardware(info.interface, info.channel)
        armed = bool(getattr(args, "arm", False)) or not hw
        limits = SafetyLimits(getattr(args, "max_pitch", 1.0),
                              getattr(args, "max_pitch_rate", 0.0))
        gate = CommandGate(limits, armed)
        if hw and not armed:
            say("NOT ARMED: listening only, no command will be sent. Re-run with --arm to "
                "transmit to the thrusters on this bus.")
        elif hw:
            say(f"ARMED on {info.describe()}: pitch limited to +-{limits.max_pitch:g}"
                + (f", rate {limits.max_pitch_rate_per_s:g}/s" if limits.max_pitch_rate_per_s
                   else ""))
    if gate is not None and gate.armed and reaches_hardware(info.interface, info.channel):
        clock = time.time if args.mode == "realtime" else None  # what frames are stamped with
        node = GatedController(node, gate, sc.run.dt_s, clock)  # type: ignore[assignment]
    port = BusPort(node, bus, codec, accept, outgoing=gate.filter if gate else None)
    n, dt = sc.run.n_steps, sc.run.dt_s
    node.start(n)
    interrupted = False

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():  # signal handlers: main only
        signal.signal(signal.SIGTERM, on_term)
    rc = EXIT_OK
    started = False
    try:
        if role == "controller" and gate is not None and gate.armed and \
                reaches_hardware(info.interface, info.channel) and \
                not getattr(args, "no_alive_check", False):
            _alive_check(port, codec, getattr(args, "alive_timeout", 3.0), say)
        started = True  # from here on commands may have gone out: zero them on exit
        if args.ready_line:
            print("READY", flush=True)
        if args.mode == "lockstep":
            if role == "plant":
                followers = [node_id(r) for r in ROLES if r != "plant"]
                run_master(port, followers, n, dt, args.timeout)
            else:
                run_follower(port, node_id(role), n, dt, TRIGGER_OF_ROLE[role], args.timeout)
        else:
            start = args.start_at if args.start_at is not None else time.time()
            t0 = time.monotonic() + (start - time.time())
            run_realtime(port, n, dt, t0)
        if role == "plant":
            node.finish(n)
    except KeyboardInterrupt:
        interrupted = True
        rc = EXIT_INTERRUPTED
        say("interrupted")
    except (LockstepTimeout, RuntimeError) as exc:
        print(f"dphil {role}: {exc}", file=sys.stderr)
        rc = EXIT_ERROR
    except Exception as exc:  # a bus gone away, a value the wire cannot carry: say, and report
        print(f"dphil {role}: {type(exc).__name__}: {exc}", file=sys.stderr)
        rc = EXIT_ERROR
    finally:
        if gate is not None and gate.armed and started and \
                reaches_hardware(info.interface, info.channel):
            zero = gate.zero()
            port.outgoing = None
            for _ in range(3):  # repeated (fresh counters): one lost frame must not leave pitch
                port.send(zero, time.time() if args.mode == "realtime" else n * dt)
                time.sleep(0.02)
            say(f"commanded zero pitch on {len(zero)} channels")
        release = getattr(bus, "release_all", None)
        if release is not None:
            release()
        bus.shutdown()
    report: dict[str, Any] = {"role": role, "bus": info.describe(), **port.report(),
                              "events": [[k, text] for k, text in node.events]}
    if hasattr(bus, "report"):
        report["faults"] = bus.report()
    if gate is not None:
        report["safety"] = gate.report()
    if args.mode == "realtime":
        report["lateness"] = lateness_stats(port.stats.lateness_s)
    if args.report_out:
        Path(args.report_out).write_text(json.dumps(report, indent=1) + "\n")
    if args.trace_out:
        save_trace(node, Path(args.trace_out))
    if not interrupted and rc == EXIT_OK:
        say(f"done: {port.stats.sent} frames sent, "
            f"{port.codec.stats.rejected()} received frames rejected")
    return rc


def _alive_check(port: Any, codec: Any, timeout_s: float, say: Any) -> None:
    """Listen first: every expected ECU must send a heartbeat before we transmit."""
    from dphil.protocol.messages import Heartbeat

    expected = {0x10 + i for i in range(1, 7)}
    seen: set[int] = set()
    node = port.node
    original = node.handle

    def spy(msg: Any) -> None:
        if isinstance(msg, Heartbeat):
            seen.add(msg.node)
        original(msg)

    node.handle = spy
    deadline = time.monotonic() + timeout_s
    try:
        while not expected <= seen and time.monotonic() < deadline:
            port.wait(0.1)
    finally:
        node.handle = original
    missing = sorted(expected - seen)
    if missing:
        raise RuntimeError("thruster ECUs not alive (no heartbeat within "
                           f"{timeout_s:g} s): " + ", ".join(f"node 0x{m:02X}" for m in missing)
                           + "; use --no-alive-check to override")
    say(f"all {len(expected)} thruster ECUs alive")
