"""Arguments shared by the subcommands that run the loop."""

from __future__ import annotations

import argparse

from dphil.config import ConfigError
from dphil.scenario import Scenario, load_scenario


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    """--scenario, --set, --duration, --seed."""
    p.add_argument("--scenario", default="paper",
                   help="scenario name (paper, calm, storm, thruster-failure) or TOML file "
                        "(default: paper)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. --set controller.k_v=[0.3,0.3,0.3] "
                        "(repeatable)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulated duration in seconds (default: the scenario's)")
    p.add_argument("--seed", type=int, default=None, metavar="N",
                   help="random seed of the environment (default: the scenario's)")


def add_output_args(p: argparse.ArgumentParser, out_required: bool = True) -> None:
    """--out, --quiet, --json, --no-plots."""
    p.add_argument("--out", required=out_required, metavar="DIR", help="output directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    p.add_argument("--json", action="store_true",
                   help="print only the summary JSON on stdout (for scripts)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Load the scenario named by the arguments, with overrides and --duration/--seed."""
    from dataclasses import replace

    sc = load_scenario(args.scenario, args.overrides)
    run = sc.run
    if args.duration is not None:
        if args.duration <= 0:
            raise ConfigError("--duration must be > 0")
        run = replace(run, duration_s=args.duration)
    if args.seed is not None:
        run = replace(run, seed=args.seed)
    return replace(sc, run=run)


def scenario_or_report(args: argparse.Namespace, command: str) -> Scenario | None:
    """:func:`scenario_from_args`, or None after printing the error (exit code 2 follows)."""
    import sys

    try:
        return scenario_from_args(args)
    except ConfigError as exc:
        print(f"dphil {command}: {exc}", file=sys.stderr)
        return None
