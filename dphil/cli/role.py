"""Running one role (plant, controller or one thruster ECU) alone against a bus.

Used by ``dphil controller``, ``dphil ecu``, ``dphil plant`` (and ``python -m firmware_sim``),
both by the HIL orchestrator (one process per node) and by a user attaching one simulated role
to a real bus, e.g. dphil's controller against real thruster ECUs.
"""

from __future__ import annotations

import argparse
import contextlib
import time
from pathlib import Path
from typing import Any

from dphil.canbus.codec import FrameCodec
from dphil.canbus.listen_only import NotSilent
from dphil.cli.common import (
    add_fd_args,
    add_scenario_args,
    bitrate_arg,
    check_period,
    fd_kwargs,
    scenario_from_args,
)
from dphil.cli.role_codec import make_codec
from dphil.cli.role_stop import alive_check, tell, write_outputs, zero_pitch
from dphil.config import ConfigError
from dphil.control.triggers import policy_name
from dphil.errors import BusError

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def add_role_args(p: argparse.ArgumentParser) -> None:
    """Options every role takes."""
    add_scenario_args(p)
    p.add_argument("-i", "--interface", default=None,
                   help="python-can interface (socketcan, virtual, ...; default: python-can's "
                        "configuration, CAN_INTERFACE or ~/.canrc)")
    p.add_argument("-c", "--channel", default=None, help="bus channel, e.g. can0 or vcan0")
    p.add_argument("-b", "--bitrate", type=bitrate_arg, default=None,
                   help="bitrate to open the interface with, bit/s (if it needs one)")
    add_fd_args(p)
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
    p.add_argument("-q", "--quiet", action="store_true",
                   help="only errors on stderr (and the NOT ARMED notice, always)")
    p.add_argument("--arm", action="store_true",
                   help="allow transmitting on a bus that can reach hardware (anything but "
                        "virtual and vcan*); unarmed, no frame of any kind is sent there, and "
                        "the CAN controller is opened listen-only (docs/safety.md, H2)")
    p.add_argument("--allow-acks", action="store_true",
                   help="unarmed on an interface that dphil cannot open listen-only (or a "
                        "SocketCAN link not set listen-only): run with the controller active, "
                        "acknowledging frames and sending error frames (refused without this)")


def _usage(role: str, text: str) -> int:
    tell(f"dphil {role}: {text}")
    return EXIT_USAGE


def _limits(role: str, args: argparse.Namespace) -> Any:
    """The controller's pitch limits, checked before any bus is opened."""
    from dphil.nodes.safety import SafetyLimits

    return SafetyLimits(getattr(args, "max_pitch", 1.0), getattr(args, "max_pitch_rate", 0.0))


def _check_flags(args: argparse.Namespace) -> None:
    """Timing flags finite and sane, output files writable: checked before any bus is opened
    (a ValueError names the flag)."""
    import math

    def positive(flag: str, value: float | None) -> None:
        if value is not None and not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{flag} {value!r}: must be a finite number of seconds > 0")

    positive("--timeout", args.timeout)
    positive("--alive-timeout", getattr(args, "alive_timeout", None))
    if args.start_at is not None and not (math.isfinite(args.start_at)
                                          and abs(args.start_at - time.time()) <= 86400.0):
        raise ValueError(f"--start-at {args.start_at!r}: must be a Unix time within a day of "
                         f"now ({time.time():.0f})")
    for flag, path in (("--report-out", args.report_out), ("--trace-out", args.trace_out)):
        if path is not None and not Path(path).resolve().parent.is_dir():
            raise ValueError(f"{flag} {path}: its directory does not exist")
        if path is not None and Path(path).is_dir():
            raise ValueError(f"{flag} {path}: is a directory (a file is written there)")


def _open_role_bus(role: str, args: argparse.Namespace, codec: FrameCodec,
                   accept: set[int]) -> Any:
    """The bus of the role (kernel filters for its IDs where the interface has them); unarmed
    on hardware, with its CAN controller listen-only (dphil.canbus.listen_only)."""
    from dphil.canbus.listen_only import Silence, silence
    from dphil.canbus.port import id_filters, open_bus, resolve_bus
    from dphil.nodes.safety import reaches_hardware

    kwargs: dict[str, Any] = fd_kwargs(args)
    cfg, _ = resolve_bus(args.interface, args.channel, args.bitrate)
    if not args.arm and reaches_hardware(str(cfg["interface"]), cfg.get("channel")):
        try:
            quiet = silence(str(cfg["interface"]), cfg.get("channel"))
        except NotSilent as exc:
            if not args.allow_acks:
                raise NotSilent(f"refused unarmed on {cfg['interface']} channel "
                                f"{cfg.get('channel')}: {exc}; or accept an active controller "
                                "with --allow-acks (or --arm to transmit)") from None
            quiet = Silence("its CAN controller ACTIVE (--allow-acks): it acknowledges frames "
                            "and may send error frames")
        kwargs.update(quiet.kwargs)
        args.silence = quiet.how
    if args.interface == "socketcan":
        kwargs["receive_own_messages"] = False
    filters = (id_filters(accept, filter(codec.is_extended, accept))
               if args.interface != "virtual" else None)
    return open_bus(args.interface, args.channel, args.bitrate, can_filters=filters, **kwargs)


def _arm(role: str, args: argparse.Namespace, bus: Any, info: Any, hw: bool,
         say: Any) -> tuple[Any, bool]:
    """On a bus that reaches hardware an unarmed role only listens: its bus is wrapped so
    that no frame of any kind leaves (said even with --quiet).  Returns (bus, armed)."""
    from dphil.canbus.listen_only import ListenOnlyBus

    armed = bool(getattr(args, "arm", False)) or not hw
    if hw and not armed:
        tell(f"dphil {role}: NOT ARMED on {info.describe()}: listening only, no frame of any "
             f"kind will be sent ({getattr(args, 'silence', 'held back')}). Re-run with --arm "
             "to transmit on this bus.")
        return ListenOnlyBus(bus, controller=getattr(args, "silence", "")), False
    if hw:
        say(f"ARMED on {info.describe()}")
    return bus, armed


def _refusal_on_hardware(args: argparse.Namespace, sc: Any, info: Any) -> str | None:
    """Why this run must not touch the hardware bus ``info`` was opened on, or None."""
    if args.mode == "lockstep":  # the configuration named a hardware bus
        return f"lockstep is refused on {info.describe()} (reaches hardware)"
    if sc.faults.active:  # injected faults could swallow the zero-pitch commands
        return (f"fault injection ([faults] of the scenario) is refused on {info.describe()}, "
                "a bus that reaches hardware: a real bus has real faults, and injected ones "
                "could eat the zero-pitch commands")
    return None


def _with_faults(role: str, args: argparse.Namespace, sc: Any, bus: Any,
                 codec: FrameCodec) -> Any:
    """``bus`` wrapped so that the scenario's faults act on what this node sends."""
    from dphil.canbus.faults import wrap_bus

    t_start = time.monotonic()
    clock = None if args.mode == "lockstep" else (lambda: time.monotonic() - t_start)
    return wrap_bus(bus, role, sc.faults.specs, sc.faults.seed_for(sc.run.seed), clock,
                    codec=codec)


def run_role(role: str, args: argparse.Namespace, arm_needed: bool = False) -> int:
    """Run ``role`` on the bus given by ``args`` until the scenario's duration is over."""
    from dphil.canbus.port import BusPort
    from dphil.canbus.rxqueue import RxQueue
    from dphil.nodes.safety import GatedController, reaches_hardware
    from dphil.run.roles import accepted_ids, make_node

    def say(text: str) -> None:
        if not args.quiet:
            tell(f"dphil {role}: {text}")

    try:
        sc = scenario_from_args(args)
        codec = make_codec(args, role)
        trigger = policy_name(getattr(args, "trigger", "self"))
        check_period(getattr(args, "period", None), trigger, sc)  # as simulate and hil do
        node = make_node(role, sc, trigger, getattr(args, "period", None))
        limits = _limits(role, args) if role == "controller" else None
        _check_flags(args)
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        return _usage(role, str(exc))
    if args.mode == "lockstep" and args.interface is not None and \
            reaches_hardware(args.interface, args.channel):
        return _usage(role, f"lockstep (SimSync/SimAck traffic) is for all-simulated runs "
                            f"only, never on {args.interface} {args.channel}, a bus that can "
                            "reach hardware; use --mode realtime")
    accept = accepted_ids(role, codec)
    try:
        bus, info = _open_role_bus(role, args, codec, accept)
    except BusError as exc:  # open_bus names the bus and, where it knows one, the fix
        tell(f"dphil {role}: {exc}")
        return EXIT_ERROR
    except NotSilent as exc:  # unarmed, and its controller would take part in the bus
        return _usage(role, str(exc))
    # always say which bus was opened: python-can may have taken it from the environment
    tell(f"dphil {role}: opened {info.describe()}")
    hw = reaches_hardware(info.interface, info.channel)
    refusal = _refusal_on_hardware(args, sc, info) if hw else None
    if refusal is not None:
        bus.shutdown()
        return _usage(role, refusal)
    rx = RxQueue.attach(bus, name=role)  # SocketCAN: a large queue, its drops counted
    bus, armed = _arm(role, args, bus, info, hw, say)
    if sc.faults.active:  # the scenario's faults act on what this node sends (and a cut)
        bus = _with_faults(role, args, sc, bus, codec)
    gate = None
    if limits is not None:
        gate = _gate(limits, armed, hw, codec, say)
        if hw and armed:
            clock_fn = time.time if args.mode == "realtime" else None  # frame stamps
            node = GatedController(node, gate, sc.run.dt_s, clock_fn)  # type: ignore[assignment]
    port = BusPort(node, bus, codec, accept, outgoing=gate.filter if gate else None, rx=rx)
    commanding = hw and armed and gate is not None  # the controller, transmitting
    return _run_and_stop(role, args, sc, node, port, bus, info, gate, commanding, say)


def _gate(limits: Any, armed: bool, hw: bool, codec: FrameCodec, say: Any) -> Any:
    """The controller's command gate: ``limits``, and each pitch channel's range on the wire
    (a mapping's ``range`` may be narrower than --max-pitch: clipped to it, said)."""
    from dphil.errors import EncodeError
    from dphil.nodes.safety import CommandGate
    from dphil.protocol.messages import CHANNELS

    bounds = {}
    for ch in (c for c in CHANNELS if c.startswith("p")):
        with contextlib.suppress(EncodeError):  # a channel the bus does not carry
            bounds[ch] = codec.command_range(ch)
    gate = CommandGate(limits, armed, bounds)
    if hw and armed:
        m = limits.max_pitch
        narrower = [f"{ch} [{max(lo, -m):g}, {min(hi, m):g}]" for ch, (lo, hi) in bounds.items()
                    if lo > -m or hi < m]
        say(f"pitch limited to +-{m:g}" + (
            f", rate {limits.max_pitch_rate_per_s:g}/s" if limits.max_pitch_rate_per_s else "")
            + (f"; by the wire's range: {', '.join(narrower)}" if narrower else ""))
    return gate


def _drive(role: str, args: argparse.Namespace, sc: Any, port: Any, n: int, dt: float) -> None:
    """The run itself: lockstep follower/master or the wall clock."""
    from dphil.run.lockstep import TRIGGER_OF_ROLE, run_follower, run_master
    from dphil.run.realtime import run_realtime
    from dphil.run.roles import ROLES, node_id

    if args.mode == "lockstep":
        if role == "plant":
            run_master(port, [node_id(r) for r in ROLES if r != "plant"], n, dt, args.timeout)
        else:
            run_follower(port, node_id(role), n, dt, TRIGGER_OF_ROLE[role], args.timeout)
    else:
        start = args.start_at if args.start_at is not None else time.time()
        run_realtime(port, n, dt, time.monotonic() + (start - time.time()))


def _run_and_stop(role: str, args: argparse.Namespace, sc: Any, node: Any, port: Any,
                  bus: Any, info: Any, gate: Any, commanding: bool, say: Any) -> int:
    """Run, then stop: whatever happened (an error, any number of signals) an armed
    controller on a hardware bus commands zero pitch three times before the bus is shut."""
    from dphil.run.lockstep import LockstepTimeout
    from dphil.run.signals import StopSignals

    n, dt = sc.run.n_steps, sc.run.dt_s
    node.start(n)
    signals = StopSignals()
    signals.install()
    rc, started = EXIT_OK, False
    try:
        if commanding and not getattr(args, "no_alive_check", False):
            alive_check(port, port.codec, getattr(args, "alive_timeout", 3.0), say)
        started = True  # from here on commands may have gone out: zero them on exit
        if args.ready_line:
            print("READY", flush=True)
        _drive(role, args, sc, port, n, dt)
    except KeyboardInterrupt:
        rc = signals.exit_code()
    except (LockstepTimeout, RuntimeError) as exc:
        signals.stop_begun = True  # (a signal now is only counted: the stop is on its way)
        tell(f"dphil {role}: {exc}")
        rc = EXIT_ERROR
    except Exception as exc:  # a bus gone away, a value the wire cannot carry: say, and report
        signals.stop_begun = True
        tell(f"dphil {role}: {type(exc).__name__}: {exc}")
        rc = EXIT_ERROR
    finally:
        # first, and as a statement (a call checks for pending signals on entry, and a stop
        # signal would raise there): from here no signal can cut the stop sequence short
        signals.stop_begun = True
        signals.stopping()
        if commanding and started and gate is not None:
            zero_pitch(port, gate, args, n * dt, say)
        port.release_held()
        if port.count_rx_drops():
            tell(f"dphil {role}: warning: the kernel dropped {port.stats.rx_dropped} received "
                 "frames (this socket's receive queue was full)")
        bus.shutdown()
    try:  # the rows a node still holds, also after a stop
        node.finish(n)
    except Exception as exc:  # the outputs are written all the same
        tell(f"dphil {role}: finishing the trace: {type(exc).__name__}: {exc}")
    if rc > 128:
        say("interrupted" + (f" ({signals.received} signals)" if signals.received > 1 else ""))
    write_outputs(role, args, node, port, bus, info, gate, signals.received)
    signals.restore()
    if rc == EXIT_OK:
        held = sum(getattr(layer, "held_back", 0) for layer in (bus, getattr(bus, "inner", None)))
        sent = f"{port.stats.sent - held} frames sent" + (
            f", {held} held back (listen-only)" if held else "")
        say(f"done: {sent}, {port.codec.stats.rejected()} received frames rejected")
    return rc
