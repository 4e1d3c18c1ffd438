"""``dphil compare``: the self-triggered scheme against the three baselines on one seed, with
the paper's Table 2 and Table 3 beside ours."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dphil.run.schema import RunSummary
    from dphil.scenario import Scenario

from dphil.cli.common import (
    add_output_args,
    add_scenario_args,
    long_run_note,
    output_dir,
    scenario_or_report,
)
from dphil.control.triggers import policy_name
from dphil.errors import naming
from dphil.jsonio import write_text
from dphil.report.paper import RUNS, markdown


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``compare`` subcommand."""
    p = sub.add_parser(
        "compare",
        help="self-triggered vs periodic, periodic at the same frame budget, event-triggered",
        description="Run the self-triggered scheme and the three baselines (periodic every "
                    "step, periodic at the self-triggered frame budget, relative-threshold "
                    "event-triggered) on one seed; write DIR/compare.md with the paper's "
                    "Table 2 and Table 3 beside ours, DIR/compare.json and each run's outputs "
                    "(with its bus.log) in DIR/<trigger>/.",
    )
    add_scenario_args(p)
    add_output_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the four policies and write the comparison."""
    from dphil.canbus.buslog import FrameTap
    from dphil.cli.progress import progress_bar
    from dphil.report.output import clear_outputs, write_json, write_run
    from dphil.run.sim import matched_period, simulate

    sc = scenario_or_report(args, "compare")
    if sc is None:
        return 2
    if not args.quiet:
        long_run_note(sc.run, "compare", runs=len(RUNS))
    out = output_dir(args.out)
    if out.is_dir():
        clear_outputs(out, runs=True)  # no earlier comparison's runs beside this one's
    summaries: dict[str, RunSummary] = {}
    period = None
    for trig in RUNS:
        update, close = progress_bar(sc.run.dt_s, enabled=not (args.quiet or args.json),
                                     desc=trig)
        (out / trig).mkdir(parents=True, exist_ok=True)
        tap = FrameTap(out / trig / "bus.log", sc.run.dt_s)  # what the run puts on the bus
        try:
            res = simulate(sc, policy_name(trig), progress=update,
                           period_s=period if trig == "periodic-matched" else None, tap=tap)
        finally:
            close()
            tap.close()
        if trig == "self":
            period = matched_period(len(res.tx), 7, sc.run.duration_s, sc.run.dt_s)
        summaries[trig] = write_run(res, out / trig, plots=not args.no_plots)
        if not (args.quiet or args.json):
            print(f"{trig:17} done in {res.wall_s:.1f} s", file=sys.stderr)
    # a paper-faithful scenario (the DP filter on) is set beside the tuned loop, `paper`
    tuned = _tuned_reference(sc, out, args) if sc.dp_filter.enabled else None
    md = markdown(summaries, tuned)
    with naming(out / "compare.md"):
        write_text(out / "compare.md", md)
    write_json(out / "compare.json", summaries)
    from dphil.report.html import write_report

    write_report(out, plots=not args.no_plots)
    if args.json:
        import json

        print(json.dumps(summaries, indent=2))
    elif not args.quiet:
        print(md)
    return 0


def _tuned_reference(sc: Scenario, out: Path, args: argparse.Namespace) -> RunSummary:
    """The tuned loop (scenario ``paper``, self-triggered) on the run's seed and duration,
    written to DIR/tuned-paper/: the reference of the paper-faithful table."""
    from dataclasses import replace

    from dphil.report.output import write_run
    from dphil.run.sim import simulate
    from dphil.scenario import load_scenario

    base = load_scenario("paper")
    base = replace(base, run=replace(base.run, seed=sc.run.seed, duration_s=sc.run.duration_s))
    res = simulate(base, policy_name("self"))
    if not (args.quiet or args.json):
        print(f"{'tuned (paper)':17} done in {res.wall_s:.1f} s", file=sys.stderr)
    return write_run(res, out / "tuned-paper", plots=not args.no_plots)
