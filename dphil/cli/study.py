"""``dphil study``: every policy's grid x seeds x scenarios, the Pareto fronts of frames against
error, and per scenario and budget which front is lower, with bootstrap intervals."""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

#: List flags: (flag, StudySpec field, element type, help).
LISTS: tuple[tuple[str, str, type, str], ...] = (
    ("--scenarios", "scenarios", str, "scenario names or TOML files (default: "
                                      "paper,squall,setpoint-moves)"),
    ("--seeds", "seeds", int, "environment seeds (default: 1,2,3,4,5)"),
    ("--policies", "policies", str, "policies to study, among self,periodic,event (default: all)"),
    ("--periods", "periods_s", float, "periodic: periods in s, one budget each "
                                      "(default: 0.5,0.75,1,1.5,2,3,4,6,10)"),
    ("--eps-over-d", "eps_over_d_s", float, "self-triggered: epsilon/D in s, the hold floor "
                                            "(default: 0.5,1,2,5,10)"),
    ("--delta-over-d", "delta_over_d_s", float, "self-triggered: delta/D in s per unit |v| "
                                                "(default: 2,10,30)"),
    ("--d", "d_per_s", float, "self-triggered: D of eq. (24) in 1/s (default: 0.1,0.01)"),
    ("--event-delta", "event_delta", float, "event-triggered: delta (default: 0.1,0.3,0.6,0.9)"),
    ("--event-epsilon", "event_epsilon", float, "event-triggered: epsilon "
                                                "(default: 0.01,0.03,0.1)"),
    ("--budgets", "budgets", int, "frame budgets at which to compare the fronts (default: "
                                  "the periodic grid's frame counts)"),
)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``study`` subcommand."""
    p = sub.add_parser(
        "study",
        help="self-triggered vs periodic vs event-triggered: Pareto fronts at equal budget",
        description="Run each policy's grid x seeds x scenarios (on a Dask cluster, a Dask "
                    "LocalCluster or the local process pool), build each policy's Pareto front "
                    "of command frames against error, and state per scenario and budget which "
                    "front is lower, with a seed-paired bootstrap interval. Writes "
                    "DIR/runs.json (as soon as the runs are done), study.json, study.md, "
                    "fronts.png, study.html and timing.json.",
    )
    for flag, _, _kind, text in LISTS:
        p.add_argument(flag, default=None, metavar="LIST", help=f"{text}; comma-separated")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value in every run (repeatable)")
    p.add_argument("--duration", default=None, metavar="S",
                   help="simulated duration per run in s (default: 300)")
    p.add_argument("--boot", default=None, metavar="N",
                   help="bootstrap replicates (default: 2000)")
    p.add_argument("--boot-seed", default=None, metavar="N",
                   help="seed of the bootstrap's generator (default: fixed)")
    p.add_argument("--workers", default=None, metavar="N",
                   help="local worker processes (default: os.cpu_count())")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on the Dask cluster at ADDRESS (e.g. tcp://host:8786)")
    p.add_argument("--dask-local", default=None, metavar="N",
                   help="run on a Dask LocalCluster of N worker processes (not with "
                        "--scheduler)")
    p.add_argument("--from", dest="source", default=None, metavar="JSON",
                   help="no runs: analyse the runs of an earlier study.json or runs.json "
                        "again (only --budgets, --boot and --boot-seed may change)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no verdict lines")
    p.add_argument("--json", action="store_true", help="print only study.json on stdout")
    p.set_defaults(func=run)


def _parse(flag: str, text: str, kind: type) -> list[Any]:
    from dphil.config import ConfigError

    try:
        vals = [kind(x.strip()) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"{flag} {text!r}: expected comma-separated {kind.__name__} "
                          "values") from None
    if not vals:
        raise ConfigError(f"{flag} {text!r}: expected at least one value")
    return vals


def _number(flag: str, text: str | None, kind: type, low: float) -> Any:
    from dphil.config import ConfigError

    if text is None:
        return None
    (v,) = _parse(flag, text, kind)
    if not v >= low or v != v or v == float("inf"):
        raise ConfigError(f"{flag} {text}: must be a finite {kind.__name__} >= {low:g}")
    return v


def spec_from_args(args: argparse.Namespace) -> Any:
    """The :class:`StudySpec` of the flags; a bad value is a ConfigError naming the flag."""
    from dphil.config import ConfigError, FieldError, show
    from dphil.run.study import StudySpec

    given: dict[str, Any] = {}
    flag_of = {"duration_s": "--duration", "n_boot": "--boot", "boot_seed": "--boot-seed"}
    for flag, name, kind, _ in LISTS:
        flag_of[name] = flag
        text = getattr(args, flag[2:].replace("-", "_"))
        if text is not None:
            given[name] = tuple(_parse(flag, text, kind))
    for name, text, kind, low in (("duration_s", args.duration, float, 1e-9),
                                  ("n_boot", args.boot, int, 0),
                                  ("boot_seed", args.boot_seed, int, 0)):
        v = _number(flag_of[name], text, kind, low)
        if v is not None:
            given[name] = v
    given["overrides"] = tuple(args.overrides)
    assert set(given) <= {f.name for f in fields(StudySpec)}
    try:
        return StudySpec(**given)
    except FieldError as exc:
        flag = flag_of.get(exc.key, exc.key)
        raise ConfigError(f"{flag} {show(exc.value)}: {exc.allowed}") from None


def check_runs(spec: Any) -> None:
    """Every scenario loads with every config's overrides (and takes --duration) before any
    run starts: a bad value is one line, not a failure an hour in."""
    from dphil.cli.common import with_flags
    from dphil.run.study import configs
    from dphil.scenario import load_scenario

    for scenario in spec.scenarios:
        for c in configs(spec):
            sc = load_scenario(scenario, [*spec.overrides, *c.overrides()])
            if spec.duration_s is not None:
                with_flags(sc, "--duration", spec.duration_s, duration_s=spec.duration_s)


def _execute(spec: Any, args: argparse.Namespace, workers: int | None) -> Any:
    from tqdm import tqdm

    from dphil.run.study import jobs, run_study
    from dphil.run.study_runs import dask_local

    n = len(jobs(spec))
    tty = sys.stderr.isatty()
    bar = tqdm(total=n, unit="run", desc="study", file=sys.stderr,
               disable=args.quiet or args.json or not tty)
    t0, done = time.perf_counter(), [0]

    def tick() -> None:
        bar.update(1)
        done[0] += 1
        if not (tty or args.quiet or args.json) and done[0] % max(1, n // 20) == 0:
            print(f"dphil study: {done[0]}/{n} runs, {time.perf_counter() - t0:.0f} s",
                  file=sys.stderr, flush=True)  # a log's progress, one line per 5 %

    try:
        if args.dask_local is not None:
            with dask_local(_number("--dask-local", args.dask_local, int, 1)) as address:
                return run_study(spec, scheduler=address, on_done=tick)
        return run_study(spec, workers, args.scheduler, on_done=tick)
    finally:
        bar.close()


def from_file(args: argparse.Namespace) -> tuple[Any, list[Any]]:
    """The spec and runs of ``--from``'s study.json, with --budgets/--boot/--boot-seed."""
    from dphil.config import ConfigError, FieldError, show
    from dphil.run.study import spec_of

    fixed = [flag for flag, *_ in LISTS if flag != "--budgets"
             and getattr(args, flag[2:].replace("-", "_")) is not None]
    fixed += [flag for flag, v in (("--duration", args.duration), ("--set", args.overrides),
                                   ("--scheduler", args.scheduler),
                                   ("--dask-local", args.dask_local)) if v]
    if fixed:
        raise ConfigError(f"--from {args.source}: {', '.join(fixed)} would change the runs; "
                          "only --budgets, --boot and --boot-seed apply")
    try:
        doc = json.loads(Path(args.source).read_text())
        runs = doc["runs"]
    except (OSError, ValueError, KeyError, TypeError, RecursionError) as exc:
        raise ConfigError(f"--from {args.source}: not a readable study.json ({exc})") from None
    given = spec_from_args(args)
    changes = {k: getattr(given, k) for k, flag in (("budgets", args.budgets),
                                                    ("n_boot", args.boot),
                                                    ("boot_seed", args.boot_seed)) if flag}
    try:
        spec = spec_of(doc, **changes)
    except (FieldError, TypeError) as exc:
        raise ConfigError(f"--from {args.source}: its spec does not load ({show(exc)})") \
            from None
    check_records(args.source, spec, runs)
    return spec, runs


NUMERIC = ("rms_position_m", "rms_heading_deg", "peak_excursion_m", "recovery_s", "tti_max_s")


def check_records(source: str, spec: Any, runs: Any) -> None:
    """The stored runs are the spec's grid x scenarios x seeds, each once, with numbers where
    numbers belong: else one ConfigError naming the first record that is not."""
    import math

    from dphil.config import ConfigError
    from dphil.run.study import jobs

    want = {(c.label, sc, seed) for c, sc, seed in jobs(spec)}
    if not isinstance(runs, list):
        raise ConfigError(f"--from {source}: runs must be a list of run records")
    seen: set[tuple[Any, ...]] = set()
    for i, r in enumerate(runs):
        if not isinstance(r, dict):
            raise ConfigError(f"--from {source}: runs[{i}] is not a run record")
        key = (r.get("config"), r.get("scenario"), r.get("seed"))
        if key not in want or key in seen:
            raise ConfigError(f"--from {source}: runs[{i}] {key} is "
                              f"{'a duplicate' if key in seen else 'not in the spec grid'}")
        seen.add(key)
        frames = r.get("frames")
        if frames is not None and (not isinstance(frames, int) or isinstance(frames, bool)
                                   or frames < 0):
            raise ConfigError(f"--from {source}: runs[{i}].frames = {frames!r}: must be a "
                              "whole number >= 0 or null")
        for k in NUMERIC:
            v = r.get(k)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                                  or not math.isfinite(v)):
                raise ConfigError(f"--from {source}: runs[{i}].{k} = {v!r}: must be a finite "
                                  "number or null")
    if len(seen) != len(want):
        raise ConfigError(f"--from {source}: {len(want) - len(seen)} of the spec's "
                          f"{len(want)} runs are missing")


def run(args: argparse.Namespace) -> int:
    """Build the spec, run the study (or read its runs with --from), write the outputs."""
    from dphil.cli.common import output_dir
    from dphil.config import ConfigError
    from dphil.jsonio import write_json
    from dphil.report.study import write_study_html
    from dphil.run.study import analyse, jobs, study_document, write_outputs, write_runs

    output_dir(args.out, make=False)  # one that cannot be a directory: now, not after the runs
    if args.source is not None:
        spec, records = from_file(args)
        doc = study_document(spec, records, analyse(spec, records))
        write_outputs(Path(args.out), doc)
        write_study_html(Path(args.out))
        if not args.quiet:
            _print_verdicts(doc)
        return 0
    spec = spec_from_args(args)
    workers = _number("--workers", args.workers, int, 1)
    if args.dask_local is not None:
        _number("--dask-local", args.dask_local, int, 1)
        if args.scheduler is not None:
            raise ConfigError(f"--dask-local {args.dask_local}: not with --scheduler "
                              f"{args.scheduler} (one executor)")
    check_runs(spec)
    t0 = time.perf_counter()
    try:
        records = _execute(spec, args, workers)
    except (OSError, ValueError, TypeError) as exc:
        if args.scheduler is None:
            raise
        print(f"dphil study: cannot use the Dask scheduler {args.scheduler}: {exc}",
              file=sys.stderr)
        return 2 if isinstance(exc, (ValueError, TypeError)) else 1
    wall = time.perf_counter() - t0
    out = Path(args.out)
    write_runs(out, spec, records)
    doc = study_document(spec, records, analyse(spec, records))
    write_outputs(out, doc)
    write_study_html(out)
    executor = (f"dask LocalCluster x{args.dask_local}" if args.dask_local else
                f"dask {args.scheduler}" if args.scheduler else f"process pool x{workers or 'cpu'}")
    write_json(out / "timing.json", {"wall_s": wall, "runs": len(jobs(spec)),
                                     "executor": executor})
    if args.json:
        print(json.dumps(doc, indent=2))
    elif not args.quiet:
        _print_verdicts(doc)
        print(f"{len(records)} runs in {wall:.0f} s written to {out}/ (study.json, study.md, "
              f"fronts.png, study.html)")
    return 0


def _print_verdicts(doc: dict[str, Any]) -> None:
    from dphil.run.study_md import verdict_line

    for v in doc["verdicts"]:
        for c in v["comparisons"]:
            if "periodic" in (c["a"], c["b"]):
                print(f"{v['scenario']} {v['metric']} @ {v['budget']} frames: "
                      f"{verdict_line(c)}")
