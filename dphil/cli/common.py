"""Arguments shared by the subcommands that run the loop."""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from dphil.config import ConfigError, FieldError, show
from dphil.errors import UsageError
from dphil.scenario import SEED_LIMIT, RunParams, Scenario, load_scenario

#: For the start-of-run estimate of a long run: measured on the paper scenario (one process).
STEP_WALL_S = 0.08e-3  # wall time per step, s (simulate, paper loop, bench/bench_simulate.py)
STEP_BYTES = 660  # disk spool of the traces per step, bytes (memory stays ~2 chunks)
LONG_RUN_STEPS = 1_000_000  # runs of at least this many steps get the estimate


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


#: nominal CAN bitrates a flag takes, bit/s (10 kbit/s classical up to CAN FD data phases)
BITRATE_RANGE_BPS = (1_000, 20_000_000)


def bitrate_arg(text: str) -> int:
    """``-b/--bitrate``: a whole number of bit/s within :data:`BITRATE_RANGE_BPS`."""
    lo, hi = BITRATE_RANGE_BPS
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"must be a whole number of bit/s from {lo:,} to "
                                         f"{hi:,}, got {text!r}")
    return value


def add_fd_args(p: argparse.ArgumentParser) -> None:
    """--fd, --data-bitrate: how a role opens its interface (python-can's conventions)."""
    p.add_argument("--fd", action="store_true",
                   help="open the interface in CAN FD mode (python-can's fd=True; dphil's own "
                        "frames stay classical, FD frames on the bus are received)")
    p.add_argument("--data-bitrate", type=bitrate_arg, default=None, metavar="B",
                   help="CAN FD data-phase bitrate to open the interface with (with --fd)")


def fd_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """python-can's FD arguments from ``--fd`` / ``--data-bitrate`` (a data bitrate without
    --fd is a usage error: it would be ignored)."""
    fd, data = bool(getattr(args, "fd", False)), getattr(args, "data_bitrate", None)
    if data is not None and not fd:
        raise ConfigError(f"--data-bitrate {data}: needs --fd (a classical bus has one bitrate)")
    if not fd:
        return {}
    return {"fd": True, **({"data_bitrate": int(data)} if data is not None else {})}


def add_output_args(p: argparse.ArgumentParser, out_required: bool = True) -> None:
    """--out, --quiet, --json, --no-plots."""
    p.add_argument("--out", required=out_required, metavar="DIR", help="output directory")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no table")
    p.add_argument("--json", action="store_true",
                   help="print only the summary JSON on stdout (for scripts)")
    p.add_argument("--no-plots", action="store_true",
                   help="skip the PNG figures (report.html is still written, with tables only)")


def check_duration(duration_s: float, flag: str = "--duration") -> None:
    """A ``--duration`` value: finite and > 0 (what else it must be depends on dt_s)."""
    if not 0.0 < duration_s < math.inf:
        raise ConfigError(f"{flag} {duration_s:g}: must be a finite number of seconds > 0")


def check_seed(seed: int, flag: str = "--seed") -> None:
    """A ``--seed`` value: 0 <= seed < 2**32."""
    if not 0 <= seed < SEED_LIMIT:
        raise ConfigError(f"{flag} {seed}: must be an integer with 0 <= seed < 2**32 "
                          "(numpy's seed range)")


def with_flags(sc: Scenario, flag: str, value: object, **changes: object) -> Scenario:
    """``sc`` with ``run`` fields changed by a flag; a value the run refuses (too many steps,
    shorter than a step, the step unstable) is a ConfigError naming the flag."""
    try:
        run = replace(sc.run, **changes)  # type: ignore[arg-type]
        return replace(sc, run=run)
    except FieldError as exc:
        key = exc.key if "." in exc.key else f"run.{exc.key}"
        given = f"{value:g}" if isinstance(value, float) else show(value)
        raise ConfigError(f"{flag} {given}: {key} = {show(exc.value)}: {exc.allowed}") from None


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Load the scenario named by the arguments, with overrides and --duration/--seed."""
    if args.duration is not None:
        check_duration(args.duration)
    if args.seed is not None:
        check_seed(args.seed)
    sc = load_scenario(args.scenario, args.overrides)
    if args.duration is not None:
        sc = with_flags(sc, "--duration", args.duration, duration_s=args.duration)
    if args.seed is not None:
        sc = with_flags(sc, "--seed", args.seed, seed=args.seed)
    return sc


def output_dir(path: str | Path, flag: str = "--out", make: bool = True) -> Path:
    """``--out DIR``, made if missing (``make``); a path that exists and is not a directory is
    a UsageError naming it (it was "[Errno 17] File exists", exit 1)."""
    out = Path(path)
    if out.is_symlink() and not out.exists():
        raise UsageError(f"{flag} {path}: a symlink to {out.readlink()}, which does not exist")
    if out.exists() and not out.is_dir():
        raise UsageError(f"{flag} {path}: exists and is not a directory (outputs go in a "
                         "directory)")
    for parent in out.parents:
        if parent.exists() and not parent.is_dir():
            raise UsageError(f"{flag} {path}: {parent} is not a directory")
    if make:
        out.mkdir(parents=True, exist_ok=True)
    return out


def check_period(period_s: float | None, trigger: str, sc: Scenario) -> None:
    """``--period``: only for the periodic policies, a finite number of seconds >= one step."""
    if period_s is None:
        return
    if trigger not in ("periodic", "periodic-matched"):
        raise ConfigError(f"--period {period_s:g}: applies only to --trigger periodic or "
                          f"periodic-matched, not {trigger!r}")
    dt = sc.run.dt_s
    if not dt <= period_s < math.inf:
        raise ConfigError(f"--period {period_s:g}: must be a finite number of seconds >= the "
                          f"step run.dt_s = {dt:g} s (a command goes out at most once a step)")


def long_run_note(run: RunParams, command: str, runs: int = 1) -> None:
    """Print, once at the start, what a long run will take (nothing for a short one)."""
    steps = run.n_steps
    if steps < LONG_RUN_STEPS:
        return
    wall_min = runs * steps * STEP_WALL_S / 60.0
    print(f"dphil {command}: {runs * steps:,} steps of {run.dt_s:g} s: expect roughly "
          f"{wall_min:.0f} min and {steps * STEP_BYTES / 1e9:.1f} GB of trace spool on disk "
          f"beside the outputs (about "
          f"{STEP_WALL_S * 1e3:g} ms and {STEP_BYTES} bytes per step on a typical machine)",
          file=sys.stderr)


def scenario_or_report(args: argparse.Namespace, command: str) -> Scenario | None:
    """:func:`scenario_from_args`, or None after printing the error (exit code 2 follows)."""
    try:
        return scenario_from_args(args)
    except ConfigError as exc:
        print(f"dphil {command}: {exc}", file=sys.stderr)
        return None
