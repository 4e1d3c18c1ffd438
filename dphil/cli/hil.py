"""``dphil hil``: the closed loop over a CAN bus, every node a bus node; prints the per-channel
bus-load table at the end."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dphil.canbus.faults import fault_argtype
from dphil.canbus.logformats import LOG_FORMATS, log_name
from dphil.cli.common import (
    add_output_args,
    add_scenario_args,
    bitrate_arg,
    check_period,
    output_dir,
    scenario_or_report,
)
from dphil.config import ConfigError
from dphil.jsonio import dumps, write_text

if TYPE_CHECKING:
    from dphil.run.hilresult import HilResult
    from dphil.run.schema import RunSummary
    from dphil.scenario import Scenario


def _finite(text: str) -> float | None:
    """``text`` as a finite float, else None."""
    import math

    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _spin_ms(text: str) -> float:
    value = _finite(text)
    if value is None or not 0 <= value <= 10:
        raise argparse.ArgumentTypeError(f"must be a number of milliseconds from 0 to 10, got "
                                         f"{text!r}")
    return value + 0.0  # -0 is 0


def _positive_seconds(text: str) -> float:
    value = _finite(text)
    if value is None or not value > 0:
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text!r}")
    return value


def _add_timing_args(p: argparse.ArgumentParser) -> None:
    """--mode and --spin-ms: how the run keeps time."""
    p.add_argument("--mode", default="lockstep", choices=["lockstep", "realtime"],
                   help="lockstep: plant is time master, deterministic, as fast as possible; "
                        "realtime: every node on the wall clock")
    p.add_argument("--spin-ms", type=_spin_ms, default=None, metavar="MS",
                   help="--mode realtime in one process: busy-wait this long before each step "
                        "instead of sleeping (default 1; 0 to 10 and at most half a step); a "
                        "longer spin cuts the lateness of a late wake-up and costs that share "
                        "of a core (5 ms of a 10-ms step is half)")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``hil`` subcommand."""
    p = sub.add_parser(
        "hil",
        help="run controller, thruster ECUs and plant as nodes on a CAN bus (default: virtual)",
        description="Hardware-in-the-loop run, every node simulated (on the virtual bus or "
                    "a vcan* interface; attach single roles to real buses with dphil "
                    "controller/ecu/plant): the controller sends pitch-ratio and bearing "
                    "frames only at its self-triggered instants, the simulated thruster ECUs "
                    "apply the hysteresis and report thrust, the plant integrates the ship and "
                    "sends position and heading. Writes DIR/summary.json (simulate schema plus "
                    "bus-load totals), DIR/busload.json, DIR/bus.log (candump; --log-format "
                    "for ASC, BLF, TRC, CSV) and the plots.",
    )
    add_scenario_args(p)
    p.add_argument("-i", "--interface", default="inproc",
                   choices=["inproc", "virtual", "socketcan"],
                   help="inproc (default): every node in this process on dphil's in-process "
                        "python-can bus (one frame to every receiver, no copies); virtual: "
                        "python-can's virtual bus; socketcan: vcan0 and the like")
    p.add_argument("-c", "--channel", default=None,
                   help="bus channel (default: a private virtual channel, or vcan0); only "
                        "virtual and vcan* buses: every node here is simulated")
    p.add_argument("-b", "--bitrate", type=bitrate_arg, default=250_000,
                   help="nominal bitrate for bus-load figures, bit/s (default 250000)")
    p.add_argument("--stuffing", default="exact", choices=["exact", "worst", "none"],
                   help="bit-stuffing model of the bus-load figures (default exact)")
    _add_timing_args(p)
    p.add_argument("--processes", action="store_true",
                   help="run each node as its own OS process (needs socketcan)")
    p.add_argument("--launch", default="fork", choices=["fork", "exec"],
                   help="with --processes: fork each node from this process, which has "
                        "imported everything once (default), or exec a fresh interpreter")
    p.add_argument("--trigger", default="self",
                   choices=["self", "periodic", "periodic-matched", "event"],
                   help="transmission policy of the controller (default self)")
    p.add_argument("--period", type=float, default=None, metavar="S",
                   help="period for periodic policies (default dt)")
    p.add_argument("--timeout", type=_positive_seconds, default=30.0, metavar="S",
                   help="lockstep: how long a node waits for its next frame (default 30 s)")
    p.add_argument("--ready-timeout", type=_positive_seconds, default=None, metavar="S",
                   help="--processes: how long each node process may take to start listening "
                        "(default: 60 s or --timeout, the longer; an emulator may need more)")
    p.add_argument("--fault", action="append", default=[], type=fault_argtype,
                   metavar="KIND:TARGET:ARG",
                   help="inject a fault (repeatable), e.g. drop:p1:0.05, 'corrupt:*:0.01', "
                        "cut:ecu1:150-200, delay:pos:0.1@0.05 (see docs/faults.md); adds to the "
                        "scenario's [faults] specs")
    p.add_argument("--fault-seed", type=int, default=None, metavar="N",
                   help="seed of the fault draws (default: the scenario's, else the run seed)")
    p.add_argument("--log-format", choices=sorted(LOG_FORMATS), default="candump",
                   help="format of the bus log in DIR: " + "; ".join(
                       f"{name} (bus{f.suffix}): {f.description}"
                       for name, f in sorted(LOG_FORMATS.items())) + " (default candump)")
    p.set_defaults(out=None)
    add_output_args(p, out_required=False)
    p.set_defaults(func=run)


def _options(args: argparse.Namespace, sc: Any) -> tuple[Any, Any]:
    """The scenario with --fault/--fault-seed applied and the HilOptions; ConfigError if the
    flags do not go together."""
    from dphil.run.hil import HilOptions

    if args.fault or args.fault_seed is not None:
        faults = sc.faults.with_specs(args.fault)
        if args.fault_seed is not None:
            if not 0 <= args.fault_seed < 2**32:
                raise ConfigError(f"--fault-seed {args.fault_seed}: must be an integer with "
                                  "0 <= seed < 2**32 (as --seed)")
            faults = replace(faults, seed=args.fault_seed)
        sc = replace(sc, faults=faults)
    if args.processes and args.interface in ("virtual", "inproc"):
        raise ConfigError("--processes needs a bus that crosses processes (--interface "
                          f"socketcan); {args.interface} works within one process")
    check_period(args.period, args.trigger, sc)
    spin = _spin_option(args, sc.run.dt_s)
    if args.trigger == "periodic-matched" and args.period is None:
        raise ConfigError("periodic-matched needs --period (take it from `dphil compare`)")
    opts = HilOptions(interface=args.interface, channel=args.channel, bitrate=args.bitrate,
                      mode=args.mode, processes=args.processes, trigger=args.trigger,
                      period_s=args.period, stuffing=args.stuffing, timeout_s=args.timeout,
                      launch=args.launch, log_format=args.log_format,
                      ready_timeout_s=args.ready_timeout)
    if spin is not None:
        opts = replace(opts, spin_s=spin)
    return sc, opts


def _spin_option(args: argparse.Namespace, dt_s: float) -> float | None:
    """HilOptions' spin_s from --spin-ms (None: the default); ConfigError where it does not
    apply or leaves no sleep in a step."""
    if args.spin_ms is None:
        return None
    if args.mode != "realtime" or args.processes:
        raise ConfigError(f"--spin-ms {args.spin_ms:g}: only for --mode realtime in one "
                          "process (the pacing loop that steps every node)")
    from dphil.errors import UsageError
    from dphil.run.hil import check_spin

    spin_s = float(args.spin_ms) / 1e3
    try:  # the very comparison run_hil makes
        check_spin(spin_s, dt_s, "--spin-ms")
    except UsageError as exc:
        raise ConfigError(str(exc)) from None
    return spin_s


def run(args: argparse.Namespace) -> int:
    """Run the HIL loop and write its outputs."""
    import can

    from dphil.cli.progress import progress_bar
    from dphil.errors import DphilError, SafetyError, UsageError
    from dphil.report.output import clear_outputs
    from dphil.run.hil import check_options, run_hil
    from dphil.run.signals import StopSignals

    sc = scenario_or_report(args, "hil")
    if sc is None:
        return 2
    try:
        sc, opts = _options(args, sc)
        check_options(sc, opts)  # refused before an earlier run's outputs are removed
    except (ConfigError, SafetyError, UsageError) as exc:
        print(f"dphil hil: {exc}", file=sys.stderr)
        return 2
    out = output_dir(args.out if args.out else Path("out") / "hil")
    if out.is_dir():
        clear_outputs(out)  # no earlier run's files beside this one's, even if it is stopped
    quiet = args.quiet or args.json
    if not quiet:
        _announce(sc, args)
    update, close = progress_bar(sc.run.dt_s, enabled=not quiet, desc="hil")
    signals = StopSignals()  # SIGTERM stops the run like Ctrl-C; later signals are counted
    signals.install()
    try:
        try:
            res = run_hil(sc, opts, out, update)
        except (SafetyError, UsageError) as exc:
            print(f"dphil hil: {exc}", file=sys.stderr)
            return 2
        except (DphilError, can.CanError, OSError) as exc:  # a node died, timed out, a bus
            print(f"dphil hil: {exc}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:  # --processes, or before the first step: nothing to write
            signals.stopping()
            (out / log_name(opts.log_format)).unlink(missing_ok=True)  # what it began
            print("dphil hil: interrupted; nodes stopped, nothing written", file=sys.stderr)
            return signals.exit_code()
        finally:  # the run is over: writing the outputs is not cut short by a later signal
            signals.stop_begun = True  # (a statement, not a call: StopSignals.stop_begun)
            signals.stopping()
            close()
        summary = _write(res, out, args)
        if args.json:
            print(dumps(summary))
        elif not args.quiet:
            _print(res, summary, sc, out, args.mode)
    finally:
        signals.restore()  # whichever way this ends
    if res.interrupted:
        print(f"dphil hil: interrupted after {res.run.n_steps} of {sc.run.n_steps} steps; "
              f"what was run is written to {out}/ (summary.json \"interrupted\": true)",
              file=sys.stderr)
        return signals.exit_code()
    return 0


def _announce(sc: Scenario, args: argparse.Namespace) -> None:
    """The run's first line: scenario, duration, mode, bus."""
    print(f"dphil hil: {sc.name}, {sc.run.duration_s:g} s, {args.mode}, "
          f"{args.interface}{' ' + args.channel if args.channel else ''}"
          f"{', one process per node' if args.processes else ''}", file=sys.stderr)


def _write(res: HilResult, out: Path, args: argparse.Namespace) -> RunSummary:
    """summary.json, busload.json, the run files and (unless --no-plots) the report."""
    from dphil.busload.report import to_json
    from dphil.report.output import write_json, write_run

    summary = write_run(res.run, out, plots=not args.no_plots, extra=res.summary())
    write_text(out / "busload.json", to_json(res.busload) + "\n")
    write_json(out / "summary.json", summary)
    from dphil.report.html import write_report

    write_report(out, plots=not args.no_plots)
    return summary


#: node reactions (fail-safe, thruster lost, ...) printed after a run
MAX_REACTIONS_SHOWN = 10


def _print(res: HilResult, summary: RunSummary, sc: Scenario, out: Path, mode: str) -> None:
    """The key figures, lateness (real time), faults and the bus-load table."""
    from dphil.busload.report import format_table
    from dphil.cli.simulate import print_summary

    print_summary(summary)
    if mode == "realtime":
        print(f"{'node':12} {'steps':>6} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}  "
              "(lateness of each step's sends against its scheduled instant)")
        for role, node in res.nodes.items():
            lat = node.get("lateness") or {}
            if lat.get("steps"):
                print(f"{role:12} {lat['steps']:>6} {lat['p50_ms']:>8.2f} "
                      f"{lat['p99_ms']:>8.2f} {lat['max_ms']:>8.2f}")
    if sc.faults.active:
        f = summary["faults"]
        done = ", ".join(f"{kind} {n}" for kind, n in f["injected_totals"].items() if n)
        print(f"faults: injected {done or 'nothing'}; rejected by receivers {f['rejected']}; "
              f"unbalanced ID/receiver pairs {len(f['unbalanced'])} (report.html: Faults)")
    reactions = [e for e in summary.get("faults", {}).get("timeline", summary["events"])
                 if not e["event"].startswith("injected ")]
    for e in reactions[:MAX_REACTIONS_SHOWN]:  # what the nodes did, in words
        print(f"{e['t_s']:9.2f} s {e['node']}: {e['event']}")
    if len(reactions) > MAX_REACTIONS_SHOWN:
        print(f"... and {len(reactions) - MAX_REACTIONS_SHOWN} more (summary.json, report.html)")
    print(format_table(res.busload))
    print(f"bus: {res.bus.describe()}; written to {out}/")
