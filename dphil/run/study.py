"""``dphil study``: does self-triggering pay?  Every policy's grid x seeds x scenarios, each
policy's Pareto front of command frames against error, and per scenario and budget which front
is lower and by how much, with a paired bootstrap interval (docs/self-triggering.md).

The grids: periodic over periods (each one budget), self-triggered eq. (24) over epsilon/D (the
hold floor, s), delta/D (s per unit |v|) and D (below the typical |d(omega)/dt| the derivative
term acts), event-triggered over its delta (inside the paper's (0, 1)) and epsilon.  Every run
is one :func:`dphil.run.study_runs.run_point`; runs go to a Dask cluster or a local process
pool, and the records are sorted, so the same spec gives the same study.json whatever the
executor.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, TypedDict, cast

import numpy as np

from dphil.config import FieldError, require
from dphil.jsonio import write_text
from dphil.protocol.messages import CHANNELS
from dphil.run import study_stats as st
from dphil.run.study_runs import (
    RunFailure,
    RunFigures,
    resolve_scenario,
    run_jobs,
    run_point_or_failure,
)
from dphil.scenario import SEED_LIMIT

StudyPolicy = Literal["self", "periodic", "event"]
POLICIES: tuple[StudyPolicy, ...] = ("self", "periodic", "event")
#: Error metrics, in report order; the event ones only where a scenario has events.
METRICS = ("rms_position_m", "peak_excursion_m", "recovery_s")


@dataclass(frozen=True)
class StudySpec:
    """Everything that decides a study's runs and statistics (the defaults: the real study)."""

    scenarios: tuple[str, ...] = ("paper", "squall", "setpoint-moves")
    seeds: tuple[int, ...] = (1, 2, 3, 4, 5)
    duration_s: float | None = 300.0  # None: each scenario's own
    policies: tuple[StudyPolicy, ...] = POLICIES
    periods_s: tuple[float, ...] = (0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 10.0)
    eps_over_d_s: tuple[float, ...] = (0.5, 1.0, 2.0, 5.0, 10.0)  # epsilon/D: the hold floor
    delta_over_d_s: tuple[float, ...] = (2.0, 10.0, 30.0)  # delta/D: extra hold per unit |v|
    d_per_s: tuple[float, ...] = (0.1, 0.01)  # D of eq. (24); 0.01 < typical |d(omega)/dt|
    event_delta: tuple[float, ...] = (0.1, 0.3, 0.6, 0.9)
    event_epsilon: tuple[float, ...] = (0.01, 0.03, 0.1)
    budgets: tuple[int, ...] = ()  # frames; () = the periodic grid's frame counts
    overrides: tuple[str, ...] = ()  # scenario --set values for every run
    n_boot: int = 2000
    boot_seed: int = 20240613

    def __post_init__(self) -> None:
        for name in ("scenarios", "seeds", "policies"):
            if not getattr(self, name):
                raise FieldError(name, getattr(self, name), "needs at least one value")
        require(self, "seeds", lambda s: 0 <= s < SEED_LIMIT, "must be 0 <= seed < 2**32")
        require(self, "policies", lambda p: p in POLICIES, f"must be among {list(POLICIES)}")
        require(self, ("periods_s", "eps_over_d_s", "delta_over_d_s", "d_per_s"),
                lambda x: x > 0.0, "must be > 0")
        require(self, "event_delta", lambda x: x >= 0.0, "must be >= 0 (paper: 0 < delta < 1)")
        require(self, "event_epsilon", lambda x: x > 0.0, "must be > 0")
        require(self, "budgets", lambda b: b > 0, "must be > 0 frames")
        require(self, "n_boot", lambda n: 100 <= n <= 100_000, "must be in [100, 100000]")
        if self.duration_s is not None:
            require(self, "duration_s", lambda x: x > 0.0, "must be > 0 s")
        if "periodic" not in self.policies and not self.budgets:
            raise FieldError("budgets", self.budgets, "needed when periodic is not studied")


@dataclass(frozen=True)
class Config:
    """One grid point of one policy (fields that do not apply are None)."""

    policy: StudyPolicy
    period_s: float | None = None
    delta: float | None = None  # self: delta of eq. (24); event: the event rule's delta
    epsilon: float | None = None
    d: float | None = None

    @property
    def label(self) -> str:
        """A short unique name: ``periodic T=1.5``, ``self e/D=1 d/D=10 D=0.1``, ...."""
        if self.policy == "periodic":
            return f"periodic T={self.period_s:g}"
        if self.policy == "event":
            return f"event delta={self.delta:g} eps={self.epsilon:g}"
        assert self.epsilon is not None and self.delta is not None and self.d is not None
        return (f"self e/D={self.epsilon / self.d:g} d/D={self.delta / self.d:g} "
                f"D={self.d:g}")

    def overrides(self) -> list[str]:
        """Scenario overrides (each value on all 7 channels)."""
        def seven(key: str, v: float | None) -> str:
            return f"trigger.{key}=[{', '.join([repr(v)] * len(CHANNELS))}]"

        if self.policy == "self":
            return [seven("delta", self.delta), seven("epsilon", self.epsilon),
                    seven("d", self.d)]
        if self.policy == "event":
            return [seven("event_delta", self.delta), seven("event_epsilon", self.epsilon)]
        return []


def configs(spec: StudySpec) -> list[Config]:
    """Every policy's grid, in policy order, each grid sorted and without duplicates."""
    out: list[Config] = []
    for pol in spec.policies:
        if pol == "periodic":
            grid = {Config("periodic", period_s=float(p)) for p in spec.periods_s}
        elif pol == "self":
            grid = {Config("self", delta=round(dd * d, 12), epsilon=round(ed * d, 12), d=d)
                    for ed in spec.eps_over_d_s for dd in spec.delta_over_d_s
                    for d in spec.d_per_s}
        else:
            grid = {Config("event", delta=de, epsilon=ee)
                    for de in spec.event_delta for ee in spec.event_epsilon}
        out += sorted(grid, key=_key)
    return out


def _key(c: Config) -> tuple[float, ...]:
    return tuple(-1.0 if v is None else v for v in (c.period_s, c.d, c.epsilon, c.delta))


class RunRecord(TypedDict):
    """One run of the study: what ran and what it gave."""

    scenario: str
    policy: StudyPolicy
    config: str
    period_s: float | None
    delta: float | None
    epsilon: float | None
    d: float | None
    seed: int
    frames: int | None  # None: the run failed (error)
    rms_position_m: float | None
    rms_heading_deg: float | None
    peak_excursion_m: float | None  # largest over the scenario's events (None: no events)
    recovery_s: float | None  # mean over the scenario's events
    tti_max_s: float | None  # the longest hold on any channel
    finite: bool
    outside_paper_condition: bool
    events: list[dict[str, Any]]
    error: str | None  # what a failed run raised


def jobs(spec: StudySpec) -> list[tuple[Config, str, int]]:
    """(config, scenario, seed) of every run, sorted by scenario, policy grid, seed."""
    return [(c, sc, s) for sc in spec.scenarios for c in configs(spec) for s in spec.seeds]


def run_study(spec: StudySpec, workers: int | None = None, scheduler: str | None = None,
              on_done: Callable[[], None] | None = None) -> list[RunRecord]:
    """Run every job of ``spec``; the records in job order."""
    todo = jobs(spec)
    calls = [(c.policy, resolve_scenario(sc), [*spec.overrides, *c.overrides()], seed,
              spec.duration_s, c.period_s) for c, sc, seed in todo]
    figs = run_jobs(run_point_or_failure, calls, workers, scheduler, on_done)
    return [record(c, sc, seed, f) for (c, sc, seed), f in zip(todo, figs)]


def record(c: Config, scenario: str, seed: int, f: RunFigures | RunFailure) -> RunRecord:
    """A run's figures as a study record (a non-finite or failed run gives no error values)."""
    if "error" in f:
        failure = cast(RunFailure, f)
        return RunRecord(scenario=scenario, policy=c.policy, config=c.label,
                         period_s=c.period_s, delta=c.delta, epsilon=c.epsilon, d=c.d,
                         seed=seed, frames=None, rms_position_m=None, rms_heading_deg=None,
                         peak_excursion_m=None, recovery_s=None, tti_max_s=None, finite=False,
                         outside_paper_condition=False, events=[], error=failure["error"])
    ok = f["finite"]
    ev = f["events"]
    peaks = [e["peak_excursion_m"] for e in ev if e.get("peak_excursion_m") is not None]
    recs = [e["recovery_s"] for e in ev if e.get("recovery_s") is not None]
    ttis = [t for t in f["tti_max_s"].values() if t is not None]
    return RunRecord(
        scenario=scenario, policy=c.policy, config=c.label, period_s=c.period_s,
        delta=c.delta, epsilon=c.epsilon, d=c.d, seed=seed, frames=f["total_tx"],
        rms_position_m=f["rms_position_m"] if ok else None,
        rms_heading_deg=f["rms_heading_deg"] if ok else None,
        peak_excursion_m=max(peaks) if ok and peaks else None,
        recovery_s=float(np.mean(recs)) if ok and recs and len(recs) == len(ev) else None,
        tti_max_s=max(ttis) if ttis else None, finite=ok,
        outside_paper_condition=f["outside_paper_condition"], events=ev, error=None)


# --- analysis --------------------------------------------------------------------------------


class PolicyFront(TypedDict):
    """One policy's front on one scenario for one metric."""

    scenario: str
    metric: str
    policy: StudyPolicy
    configs: int
    points: list[st.FrontPoint]


class BudgetVerdict(TypedDict):
    """At one budget: every policy's front value and every pair's difference."""

    scenario: str
    metric: str
    budget: int
    values: dict[str, st.Interval]
    lowest: str | None  # the policy with the lowest value (None: none reaches the budget)
    comparisons: list[st.Comparison]


class Band(TypedDict):
    """A policy's front value with its bootstrap interval on a log grid of budgets."""

    scenario: str
    metric: str
    policy: StudyPolicy
    frames: list[float]
    value: list[float | None]
    ci_low: list[float | None]
    ci_high: list[float | None]


@dataclass
class Analysis:
    """Fronts, verdicts and bands of a study."""

    budgets: list[int]
    fronts: list[PolicyFront] = field(default_factory=list)
    verdicts: list[BudgetVerdict] = field(default_factory=list)
    bands: list[Band] = field(default_factory=list)


def budgets_of(spec: StudySpec, records: Sequence[RunRecord]) -> list[int]:
    """The spec's budgets, or the frame counts of the periodic grid (its first scenario)."""
    if spec.budgets:
        return sorted(set(spec.budgets))
    first = spec.scenarios[0]
    return sorted({r["frames"] for r in records if r["frames"] is not None
                   and r["policy"] == "periodic" and r["scenario"] == first})


def metrics_of(records: Sequence[RunRecord]) -> list[str]:
    """A scenario's metrics: RMS always, an event metric if any run has a value for it (a run
    without one, e.g. never back within the band, leaves its config off that metric's front)."""
    return [m for m in METRICS if m == "rms_position_m"
            or any(r[m] is not None for r in records)]  # type: ignore[literal-required]


def policy_runs(records: Sequence[RunRecord], policy: str, metric: str) -> st.PolicyRuns:
    """One policy's records as configs x seeds matrices (seeds sorted)."""
    rows = [r for r in records if r["policy"] == policy]
    labels = list(dict.fromkeys(r["config"] for r in rows))
    seeds = sorted({r["seed"] for r in rows})
    frames = np.full((len(labels), len(seeds)), np.nan)
    error = np.full_like(frames, np.nan)
    for r in rows:
        i, j = labels.index(r["config"]), seeds.index(r["seed"])
        frames[i, j] = np.nan if r["frames"] is None else r["frames"]
        v = r[metric]  # type: ignore[literal-required]
        error[i, j] = np.nan if v is None else v
    return st.PolicyRuns(policy, tuple(labels), frames, error)


def analyse(spec: StudySpec, records: Sequence[RunRecord], n_band: int = 40) -> Analysis:
    """Fronts, per-budget verdicts and plot bands for every scenario and metric."""
    out = Analysis(budgets_of(spec, records))
    budgets = np.asarray(out.budgets, dtype=float)
    for si, scenario in enumerate(spec.scenarios):
        recs = [r for r in records if r["scenario"] == scenario]
        counts = [r["frames"] for r in recs if r["frames"] is not None]
        lo, hi = min(counts, default=1), max(counts, default=2)
        grid = np.geomspace(max(1, lo), max(2, hi), n_band)
        for mi, metric in enumerate(metrics_of(recs)):
            runs = [policy_runs(recs, p, metric) for p in spec.policies]
            for r in runs:
                out.fronts.append(PolicyFront(scenario=scenario, metric=metric,
                                              policy=r.policy,  # type: ignore[typeddict-item]
                                              configs=len(r.configs),
                                              points=st.front_points(r)))
            xs = np.concatenate([budgets, grid])
            point, reps = st.bootstrap(runs, xs, spec.n_boot, (spec.boot_seed, si, mi))
            nb = len(budgets)
            out.verdicts += _verdicts(scenario, metric, runs, out.budgets, point[:, :nb],
                                      reps[:, :, :nb])
            out.bands += [_band(scenario, metric, r.policy, grid, point[j, nb:], reps[:, j, nb:])
                          for j, r in enumerate(runs)]
    return out


def _verdicts(scenario: str, metric: str, runs: Sequence[st.PolicyRuns], budgets: list[int],
              point: np.ndarray, reps: np.ndarray) -> list[BudgetVerdict]:
    names = [r.policy for r in runs]
    picks = [st.chosen(*st.front_means(r), np.asarray(budgets, dtype=float)) for r in runs]
    out: list[BudgetVerdict] = []
    for k, b in enumerate(budgets):
        values = {n: st.interval(point[j, k], reps[:, j, k]) for j, n in enumerate(names)}
        reached = [(v["value"], n) for n, v in values.items() if v["value"] is not None]

        def t_of(i: int, j: int, k: int = k) -> tuple[float, float] | None:
            ia, ib = picks[i][k], picks[j][k]
            if ia < 0 or ib < 0:
                return None
            return st.paired_t(runs[i].error[ia], runs[j].error[ib])

        comps = [st.compare(names[i], names[j], point[i, k], point[j, k], reps[:, i, k],
                            reps[:, j, k], t_of(i, j))
                 for i in range(len(names)) for j in range(len(names)) if i < j]
        out.append(BudgetVerdict(scenario=scenario, metric=metric, budget=b, values=values,
                                 lowest=min(reached)[1] if reached else None,
                                 comparisons=comps))
    return out


def _band(scenario: str, metric: str, policy: str, grid: np.ndarray, point: np.ndarray,
          reps: np.ndarray) -> Band:
    iv = [st.interval(point[k], reps[:, k]) for k in range(len(grid))]
    return Band(scenario=scenario, metric=metric, policy=policy,  # type: ignore[typeddict-item]
                frames=[float(x) for x in grid], value=[i["value"] for i in iv],
                ci_low=[i["ci_low"] for i in iv], ci_high=[i["ci_high"] for i in iv])


def spec_of(doc: dict[str, Any], **changes: Any) -> StudySpec:
    """The :class:`StudySpec` stored in a study.json (lists back to tuples), with ``changes``."""
    stored = {k: tuple(v) if isinstance(v, list) else v for k, v in doc["spec"].items()}
    return StudySpec(**{**stored, **changes})


def study_document(spec: StudySpec, records: Sequence[RunRecord],
                   analysis: Analysis) -> dict[str, Any]:
    """study.json: the spec, every run (sorted), the fronts, verdicts and bands."""
    order = {c.label: i for i, c in enumerate(configs(spec))}
    runs = sorted(records, key=lambda r: (spec.scenarios.index(r["scenario"]),
                                          order[r["config"]], r["seed"]))
    return {
        "study": "frames vs error: self-triggered eq. (24) against periodic and event-triggered",
        "spec": asdict(spec),
        "grid": {p: [c.label for c in configs(spec) if c.policy == p] for p in spec.policies},
        "budgets": analysis.budgets,
        "method": {
            "front": "non-dominated configs of (mean frames, mean error) over the seeds",
            "value_at_budget": "front error interpolated in log frames; constant beyond its "
                               "largest frame count; none below its smallest",
            "interval": f"95 % percentile bootstrap over seeds, {spec.n_boot} replicates, "
                        f"paired by seed across policies, seed {spec.boot_seed}",
            "outcome": "a lower / higher than b: the whole interval of a - b below / above 0",
        },
        "runs": runs,
        "fronts": analysis.fronts,
        "verdicts": analysis.verdicts,
        "bands": analysis.bands,
    }


def write_outputs(out: Path, doc: dict[str, Any]) -> list[Path]:
    """DIR/study.json, study.md and fronts.png."""
    from dphil.jsonio import write_json
    from dphil.run.study_md import markdown
    from dphil.run.study_plot import fronts_plot

    out.mkdir(parents=True, exist_ok=True)
    paths = [write_json(out / "study.json", doc)]  # first: the runs are safe whatever follows
    md = out / "study.md"
    write_text(md, markdown(doc))
    return [*paths, md, fronts_plot(out / "fronts.png", doc)]


def write_runs(out: Path, spec: StudySpec, records: Sequence[RunRecord]) -> Path:
    """DIR/runs.json: the spec and every run, written as soon as the runs are done, so that
    ``dphil study --from DIR/runs.json`` can analyse them again whatever happens next."""
    from dphil.jsonio import write_json

    out.mkdir(parents=True, exist_ok=True)
    return write_json(out / "runs.json", {"spec": asdict(spec), "runs": list(records)})
