"""One closed-loop run of any policy as plain data, and the executors that run many of them.

:func:`run_point` is a top-level function taking plain data (policy, scenario name or path,
override strings, seed, duration, period), so that it pickles to a local process pool or to Dask
workers; ``dphil sweep`` and ``dphil study`` both use it through :func:`run_jobs`, which
returns the results in job order whatever the executor and the completion order.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypedDict, TypeVar

log = logging.getLogger(__name__)

R = TypeVar("R")


class RunFigures(TypedDict):
    """What one run contributes to a sweep or a study (units in the names)."""

    hs_m: float
    duration_s: float
    total_tx: int
    mae_x_m: float
    mae_y_m: float
    mae_psi_deg: float
    rms_position_m: float
    rms_heading_deg: float
    mai_tau_u_N: float
    mai_tau_v_N: float
    mai_tau_r_Nm: float
    finite: bool
    outside_paper_condition: bool  # delta (or the event rule's delta) not in (0, 1)
    tc: dict[str, int]  # frames per channel
    tti_min_s: dict[str, float | None]
    tti_max_s: dict[str, float | None]
    events: list[dict[str, Any]]  # per scenario event: dphil.run.event_metrics, [] without


def run_point(policy: str, scenario: str, overrides: Sequence[str], seed: int,
              duration_s: float | None = None, period_s: float | None = None) -> RunFigures:
    """Run one simulation with transmission policy ``policy`` and return its figures."""
    from dphil.control.triggers import paper_condition, policy_name
    from dphil.run.sim import simulate
    from dphil.scenario import load_scenario

    name = policy_name(policy)
    sc = load_scenario(scenario, list(overrides))
    result = simulate(sc, name, duration_s=duration_s, seed=seed, period_s=period_s)
    s = result.summary()
    m = s["metrics"]
    sk = m["station_keeping"]
    chans = s["channels"]
    return RunFigures(
        hs_m=sc.environment.waves.hs_m, duration_s=s["duration_s"],
        total_tx=s["total_transmissions"],
        mae_x_m=m["mae"]["x_m"], mae_y_m=m["mae"]["y_m"], mae_psi_deg=m["mae"]["psi_deg"],
        rms_position_m=sk["rms_position_m"], rms_heading_deg=sk["rms_heading_deg"],
        mai_tau_u_N=m["mai"]["tau_u_N"], mai_tau_v_N=m["mai"]["tau_v_N"],
        mai_tau_r_Nm=m["mai"]["tau_r_Nm"], finite=s["bounded"]["finite"],
        outside_paper_condition=bool(paper_condition(name, sc.trigger)),
        tc={c["name"]: c["tc"] for c in chans},
        tti_min_s={c["name"]: c["tti_min_s"] for c in chans},
        tti_max_s={c["name"]: c["tti_max_s"] for c in chans},
        events=event_figures(result),
    )


class RunFailure(TypedDict):
    """A run that raised instead of finishing (the study records it and goes on)."""

    error: str


def run_point_or_failure(policy: str, scenario: str, overrides: Sequence[str], seed: int,
                         duration_s: float | None = None,
                         period_s: float | None = None) -> RunFigures | RunFailure:
    """:func:`run_point`, or the error it raised (logged with its traceback where it ran), so
    that one failing run of a study of hundreds does not throw the others away."""
    try:
        return run_point(policy, scenario, overrides, seed, duration_s, period_s)
    except Exception as exc:  # recorded in the study and logged, never silent
        log.exception("run failed: %s %s seed %d %s", policy, scenario, seed, list(overrides))
        return RunFailure(error=f"{type(exc).__name__}: {exc}")


def event_figures(result: Any) -> list[dict[str, Any]]:
    """Peak excursion and recovery per scenario event (:mod:`dphil.run.event_metrics`, errors
    against the set point in force), [] when the scenario has no events or that module is
    absent."""
    if not getattr(result.scenario, "events", ()):
        return []
    try:
        from dphil.run.event_metrics import run_event_metrics
    except ModuleNotFoundError as exc:  # a checkout with events but not their metrics
        if exc.name != "dphil.run.event_metrics":
            raise
        return []
    report = run_event_metrics(result)
    return [{"index": e.index, "kind": e.kind, "start_s": e.start_s, "end_s": e.end_s,
             "peak_excursion_m": e.peak_position_m, "peak_heading_deg": e.peak_heading_deg,
             "recovery_s": e.recovery_s, "band_m": report.band_m} for e in report.events]


def resolve_scenario(scenario: str) -> str:
    """A scenario file as an absolute path (workers may run elsewhere); names stay names."""
    p = Path(scenario)
    return str(p.resolve()) if p.suffix == ".toml" or p.is_file() else scenario


def run_jobs(fn: Callable[..., R], jobs: Sequence[tuple[Any, ...]], workers: int | None = None,
             scheduler: str | None = None,
             on_done: Callable[[], None] | None = None) -> list[R]:
    """``fn(*job)`` for every job on the Dask cluster at ``scheduler``, else on a local process
    pool of ``workers`` (default: the CPU count); results in job order."""
    results: list[Any] = [None] * len(jobs)
    done = [False] * len(jobs)
    if scheduler:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed

        with Client(scheduler) as client:
            futures = [client.submit(fn, *job, pure=False) for job in jobs]
            index = {f.key: i for i, f in enumerate(futures)}
            for fut in dask_completed(futures):
                results[index[fut.key]] = fut.result()
                done[index[fut.key]] = True
                if on_done:
                    on_done()
    elif jobs:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        from dphil.run.pools import leave_stops_to_parent, stop_pool

        n = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
        with ProcessPoolExecutor(max_workers=n, initializer=leave_stops_to_parent) as pool:
            futs = {pool.submit(fn, *job): i for i, job in enumerate(jobs)}
            try:
                for fut in as_completed(futs):
                    results[futs[fut]] = fut.result()
                    done[futs[fut]] = True
                    if on_done:
                        on_done()
            except BaseException:  # a job raised, or Ctrl-C: do not run the rest first
                stop_pool(pool, kill=True)  # not the running and queued jobs first
                raise
    assert all(done)
    return results


@contextmanager
def dask_local(n_workers: int) -> Iterator[str]:
    """A Dask LocalCluster of ``n_workers`` single-threaded processes; yields its address."""
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=n_workers, processes=True, threads_per_worker=1,
                      dashboard_address=None) as cluster:
        yield str(cluster.scheduler_address)
