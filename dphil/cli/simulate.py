"""``dphil simulate``: the closed loop in one process, one transmission policy on every channel."""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from dphil.cli.common import (
    add_output_args,
    add_scenario_args,
    check_period,
    long_run_note,
    output_dir,
    scenario_or_report,
)

if TYPE_CHECKING:
    from dphil.run.schema import RunSummary


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand."""
    p = sub.add_parser(
        "simulate",
        help="run the closed loop in one process and write summary, time series and plots",
        description="Run the paper's closed loop (plant, thruster ECUs, NN observer, "
                    "backstepping controller) in one process. Writes DIR/summary.json, "
                    "DIR/timeseries.npz, DIR/transmissions.csv, DIR/bus.log (candump format: "
                    "every frame the run would put on the bus) and PNG figures.",
    )
    add_scenario_args(p)
    p.add_argument("--trigger", default="self",
                   choices=["self", "periodic", "periodic-matched", "event"],
                   help="transmission policy: self-triggered eq. (23)-(24) (default), periodic "
                        "every step, periodic at the self-triggered frame budget, or "
                        "relative-threshold event-triggered")
    p.add_argument("--period", type=float, default=None, metavar="S",
                   help="period for --trigger periodic / periodic-matched (default: dt, or "
                        "matched to a self-triggered run)")
    add_output_args(p)
    p.add_argument("--no-bus-log", action="store_true",
                   help="do not write DIR/bus.log (the frames the run would put on the bus)")
    p.set_defaults(func=run)


def print_summary(summary: RunSummary, file: TextIO | None = None) -> None:
    """Human-readable key figures of a run."""
    file = file or sys.stdout
    m = summary["metrics"]
    sk = m["station_keeping"]
    print(f"scenario {summary['scenario']}  trigger {summary['trigger']}  seed {summary['seed']}  "
          f"{summary['duration_s']:.0f} s simulated in {summary['wall_s']:.1f} s "
          f"({summary['realtime_factor']:.0f}x real time)", file=file)
    print(f"MAE x {m['mae']['x_m']:.3f} m  y {m['mae']['y_m']:.3f} m  "
          f"psi {m['mae']['psi_deg']:.3f} deg;  last {sk['window_s']:.0f} s RMS position "
          f"{sk['rms_position_m']:.3f} m, heading {sk['rms_heading_deg']:.3f} deg", file=file)
    print(f"{'channel':8} {'TC':>7} {'TTI_min s':>10} {'TTI_max s':>10}", file=file)
    for c in summary["channels"]:
        lo = "-" if c["tti_min_s"] is None else f"{c['tti_min_s']:.2f}"
        hi = "-" if c["tti_max_s"] is None else f"{c['tti_max_s']:.2f}"
        print(f"{c['name']:8} {c['tc']:7d} {lo:>10} {hi:>10}", file=file)
    print(f"total transmissions {summary['total_transmissions']}", file=file)


def run(args: argparse.Namespace) -> int:
    """Run the simulation and write its outputs."""
    from dphil.cli.progress import progress_bar
    from dphil.report.figpool import FigurePool
    from dphil.report.output import clear_outputs, write_run
    from dphil.run.signals import stops_held
    from dphil.run.sim import simulate

    sc = scenario_or_report(args, "simulate")
    if sc is None:
        return 2
    check_period(args.period, args.trigger, sc)
    if not args.quiet:
        long_run_note(sc.run, "simulate", runs=2 if args.trigger == "periodic-matched" else 1)
    from dphil.canbus.buslog import FrameTap

    if sc.faults.active:
        print(f"dphil simulate: the scenario's faults ({', '.join(sc.faults.specs)}) act on a "
              "bus and are ignored here; run it with `dphil hil`", file=sys.stderr)

    out = output_dir(args.out)
    clear_outputs(out)  # no earlier run's files beside this one's, even if it is stopped
    tap = FrameTap(out / "bus.log", sc.run.dt_s) if not args.no_bus_log else None
    update, close = progress_bar(sc.run.dt_s, enabled=not (args.quiet or args.json))
    # traces spool beside the outputs (a 24-h run spools ~5.7 GB), not in a small /tmp
    spool = Path(tempfile.mkdtemp(prefix=".traces-", dir=out))
    # the figure workers import matplotlib while the loop runs, then draw in parallel
    with contextlib.ExitStack() as stack:
        pool = None if args.no_plots else stack.enter_context(FigurePool(out=out))
        try:
            def step(k: int, n: int, frames: int) -> None:
                if k == 0 and pool is not None:  # the loop begins: the workers start
                    pool.launch()
                update(k, n, frames)

            try:
                res = simulate(sc, args.trigger, progress=step, period_s=args.period,
                               tap=tap, trace_dir=spool)
            finally:
                close()
                if tap is not None:
                    tap.close()
            summary = write_run(res, out, plots=not args.no_plots, pool=pool)
            del res
        finally:
            with stops_held():  # a stop signal now comes after the spool is gone
                shutil.rmtree(spool, ignore_errors=True)
    from dphil.report.html import write_report

    summary["report"] = write_report(out, plots=not args.no_plots).name
    if args.json:
        print(json.dumps(summary, indent=2))
    elif not args.quiet:
        print_summary(summary)
        print(f"written to {args.out}/")
    return 0
