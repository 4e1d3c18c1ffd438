"""``dphil sweep``: a grid over the trigger parameters delta, epsilon, D x seeds (x sea states),
run on a local process pool or a Dask cluster, with table, JSON and Pareto plot."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _list(text: str, kind: type) -> list:
    try:
        vals = [kind(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated {kind.__name__} values, got {text!r}") from None
    if not vals:
        raise argparse.ArgumentTypeError("expected at least one value")
    return vals


def _floats(text: str) -> list[float]:
    return _list(text, float)


def _ints(text: str) -> list[int]:
    return _list(text, int)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``sweep`` subcommand."""
    p = sub.add_parser(
        "sweep",
        help="grid over the trigger parameters delta, epsilon, D x seeds (x Hs), Pareto front",
        description="Run the self-triggered closed loop over a grid of trigger parameters "
                    "(each value on all 7 channels) x seeds x optional sea states, on a local "
                    "process pool or a Dask cluster. Writes DIR/sweep.csv, DIR/sweep.json, "
                    "DIR/sweep.md and DIR/pareto.png (bus load vs RMS position error).",
    )
    p.add_argument("--delta", type=_floats, default=None, metavar="LIST",
                   help="delta values, e.g. 0.5,1.0,1.5 (default: the scenario's)")
    p.add_argument("--epsilon", type=_floats, default=None, metavar="LIST",
                   help="epsilon values (default: the scenario's)")
    p.add_argument("--d", type=_floats, default=None, metavar="LIST",
                   help="D values (default: the scenario's)")
    p.add_argument("--seeds", type=_ints, default=None, metavar="LIST",
                   help="environment seeds, e.g. 1,2 (default: the scenario's)")
    p.add_argument("--hs", type=_floats, default=None, metavar="LIST",
                   help="significant wave heights in m (environment.waves.hs_m); default: the "
                        "scenario's")
    p.add_argument("--scenario", default="paper",
                   help="scenario name or TOML file (default: paper); Dask workers need the "
                        "file at the same path")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value for every point (repeatable)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulated duration per point (default: the scenario's)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: os.cpu_count())")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on the Dask cluster at ADDRESS (e.g. tcp://host:8786)")
    p.add_argument("--color-by", choices=["delta", "epsilon"], default="delta",
                   help="colour of the points in pareto.png (default: delta)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no table")
    p.add_argument("--json", action="store_true", help="print only the sweep JSON on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Build the grid, run it and write the outputs."""
    from tqdm import tqdm

    from dphil.cli.common import check_duration, check_seed, output_dir, with_flags
    from dphil.config import ConfigError
    from dphil.run.sweep import grid, run_sweep, sweep_document, write_outputs
    from dphil.scenario import load_scenario

    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers {args.workers}: must be >= 1")
    if args.duration is not None:
        check_duration(args.duration)
    for seed in args.seeds or []:
        check_seed(seed, "--seeds")
    sc = load_scenario(args.scenario, args.overrides)
    spec = {
        "delta": args.delta or [sc.trigger.delta[0]],
        "epsilon": args.epsilon or [sc.trigger.epsilon[0]],
        "d": args.d or [sc.trigger.d[0]],
        "seeds": args.seeds or [sc.run.seed],
        "hs_m": args.hs,
    }
    points = grid(spec["delta"], spec["epsilon"], spec["d"], spec["seeds"], spec["hs_m"])
    output_dir(args.out, make=False)  # one that cannot be a directory: now, not after the runs
    # every point's scenario must load (and take --duration) before anything runs
    for p in {(p.hs_m, p.delta, p.epsilon, p.d): p for p in points}.values():
        psc = load_scenario(args.scenario, [*args.overrides, *p.overrides()])
        if args.duration is not None:
            with_flags(psc, "--duration", args.duration, duration_s=args.duration)
    duration = args.duration if args.duration is not None else sc.run.duration_s
    bar = tqdm(total=len(points), unit="run", desc="sweep", file=sys.stderr,
               disable=args.quiet or args.json or not sys.stderr.isatty())  # no \r in logs
    try:
        rows = run_sweep(args.scenario, points, args.overrides, args.duration, args.workers,
                         args.scheduler, on_done=lambda: bar.update(1))
    except OSError as exc:
        if args.scheduler is None:
            raise
        print(f"dphil sweep: cannot use the Dask scheduler {args.scheduler}: {exc}",
              file=sys.stderr)
        return 1
    finally:
        bar.close()
    doc = sweep_document(sc.name, rows, spec, duration)
    write_outputs(Path(args.out), doc, args.color_by)
    if args.json:
        print(json.dumps(doc, indent=2))
    elif not args.quiet:
        for a in doc["pareto"]:
            hs = f"Hs {a['hs_m']:g} m  " if args.hs else ""
            print(f"pareto: {hs}delta {a['delta']:g}  epsilon {a['epsilon']:g}  D {a['d']:g}  "
                  f"frames {a['total_tx_mean']:.0f} ({a['busload_pct_mean']:.3f} %)  "
                  f"RMS position {a['rms_position_m_mean']:.3f} m")
        print(f"{len(rows)} runs written to {args.out}/ (sweep.csv, sweep.json, sweep.md, "
              f"pareto.png)")
    return 0
