"""dphil study: the grids, Pareto fronts and their value at a budget, the seed-paired bootstrap on
synthetic data with a known answer, the verdicts, strict JSON, and a tiny end-to-end study."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dphil.config import FieldError
from dphil.jsonio import dumps
from dphil.run import study_stats as st
from dphil.run.study import (
    Config,
    RunRecord,
    StudySpec,
    analyse,
    configs,
    jobs,
    metrics_of,
    spec_of,
    study_document,
)


def test_grids_cover_each_policy_in_its_own_parameters():
    spec = StudySpec(scenarios=("paper",), seeds=(2, 1), periods_s=(2.0, 1.0, 2.0),
                     eps_over_d_s=(1.0, 0.5), delta_over_d_s=(10.0,), d_per_s=(0.1, 0.005),
                     event_delta=(0.3, 0.6), event_epsilon=(0.1,))
    cs = configs(spec)
    by = {p: [c for c in cs if c.policy == p] for p in ("self", "periodic", "event")}
    assert [len(by[p]) for p in ("self", "periodic", "event")] == [4, 2, 2]  # no duplicates
    assert [c.policy for c in cs] == ["self"] * 4 + ["periodic"] * 2 + ["event"] * 2
    assert [c.period_s for c in by["periodic"]] == [1.0, 2.0]
    small = [c for c in by["self"] if c.d == 0.005]
    assert {(c.epsilon, c.delta) for c in small} == {(0.0025, 0.05), (0.005, 0.05)}
    assert by["self"][-1].label == "self e/D=1 d/D=10 D=0.1"
    assert "trigger.d=[0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]" in by["self"][-1].overrides()
    assert by["event"][0].overrides()[0].startswith("trigger.event_delta=[0.3,")
    assert by["periodic"][0].overrides() == []
    assert len(jobs(spec)) == 8 * 2 and jobs(spec)[0][2] == 2  # seeds in the order given


@pytest.mark.parametrize("change,key", [({"seeds": ()}, "seeds"),
                                        ({"policies": ("sometimes",)}, "policies"),
                                        ({"periods_s": (0.0,)}, "periods_s"),
                                        ({"n_boot": 5}, "n_boot"),
                                        ({"policies": ("self",)}, "budgets")])
def test_spec_refuses_bad_values(change, key):
    with pytest.raises(FieldError) as exc:
        StudySpec(**change)
    assert exc.value.key == key


def test_front_and_its_value_at_a_budget():
    frames = np.array([100.0, 200.0, 400.0, 300.0, 800.0, 150.0])
    error = np.array([1.0, 0.8, 0.5, 0.9, np.nan, 1.2])  # 300 and 150 are dominated
    assert list(st.front_indices(frames, error)) == [0, 1, 2]  # NaN (ship lost) left off
    v = st.front_value(frames, error, np.array([50.0, 100.0, 141.42135623730951, 400.0, 1e4]))
    assert math.isnan(v[0])  # below the front: unreachable
    assert v[1] == pytest.approx(1.0)
    assert v[2] == pytest.approx(1.0)  # no interpolation: the best run within 141 frames
    assert v[3] == pytest.approx(0.5) and v[4] == pytest.approx(0.5)  # beyond: its best


def _runs(policy: str, frames: list[float], error: np.ndarray) -> st.PolicyRuns:
    n = len(frames)
    return st.PolicyRuns(policy, tuple(f"{policy}{i}" for i in range(n)),
                         np.repeat(np.array(frames)[:, None], error.shape[1], axis=1), error)


def test_paired_bootstrap_finds_a_known_difference():
    rng = np.random.default_rng(3)
    seed_effect = rng.normal(0.0, 0.3, 40)  # the sea of each seed: large, shared
    base = np.array([[1.0], [0.6]]) + seed_effect  # 2 configs x 40 seeds
    a = _runs("a", [100, 400], base - 0.05 + rng.normal(0, 0.01, base.shape))
    b = _runs("b", [100, 400], base)
    budgets = np.array([100.0, 400.0, 50.0])
    point, reps = st.bootstrap([a, b], budgets, 1000, (7,))
    t = st.paired_t(a.error[1], b.error[1])
    assert t is not None and t[0] < -0.05 < t[1] < 0.0
    c = st.compare("a", "b", point[0, 1], point[1, 1], reps[:, 0, 1], reps[:, 1, 1], t)
    assert c["diff"]["ci_low"] < -0.05 < c["diff"]["ci_high"]  # covers the truth
    assert c["diff"]["ci_high"] - c["diff"]["ci_low"] < 0.02  # paired: the seeds cancel
    assert c["outcome"] == "lower"
    unpaired = reps[:, 0, 1] - np.roll(reps[:, 1, 1], 1)
    assert np.percentile(unpaired, 97.5) > 0  # unpaired, the seed spread hides it
    again = st.bootstrap([a, b], budgets, 1000, (7,))[1]
    assert np.array_equal(reps, again, equal_nan=True)  # seeded: the same intervals
    assert np.isnan(point[:, 2]).all()
    assert st.compare("a", "b", point[0, 2], point[1, 2], reps[:, 0, 2],
                      reps[:, 1, 2])["outcome"] == "out of range"


def test_equal_policies_are_not_resolved():
    rng = np.random.default_rng(4)
    e = 0.5 + rng.normal(0, 0.1, (1, 12))
    same = [_runs("a", [200], e + rng.normal(0, 0.02, e.shape)), _runs("b", [200], e)]
    point, reps = st.bootstrap(same, np.array([200.0]), 500, (1,))
    c = st.compare("a", "b", point[0, 0], point[1, 0], reps[:, 0, 0], reps[:, 1, 0])
    assert c["outcome"] == "not resolved"


def test_difference_against_a_zero_has_no_percentage():
    """A recovery time of 0 (never left the band) gives a difference but no relative one."""
    from dphil.run.study_md import verdict_line

    c = st.compare("a", "b", 2.0, 0.0, np.array([1.5, 2.5, 2.0]), np.array([0.0, 0.0, 1.0]),
                   (1.0, 3.0))
    assert c["rel_pct"]["value"] is None and c["diff"]["value"] == 2.0
    assert c["outcome"] == "higher"
    # without a paired t interval that excludes 0 (one seed, say), nothing is resolved
    assert st.compare("a", "b", 2.0, 0.0, np.array([1.5, 2.5, 2.0]),
                      np.array([0.0, 0.0, 1.0]))["outcome"] == "not resolved"
    assert st.paired_t(np.array([1.0]), np.array([0.0])) is None
    assert verdict_line(c) == "a higher than b: +2.000, 95 % CI [+1.025, +2.450]"


@pytest.mark.parametrize("lo,hi,want", [(-0.3, -0.1, "lower"), (0.1, 0.2, "higher"),
                                        (-0.1, 0.1, "not resolved"), (None, None,
                                                                      "out of range")])
def test_outcome(lo, hi, want):
    v = None if lo is None else (lo + hi) / 2
    assert st.outcome(st.Interval(value=v, ci_low=lo, ci_high=hi)) == want


def _record(c: Config, seed: int, frames: int, rms: float | None) -> RunRecord:
    return RunRecord(scenario="paper", policy=c.policy, config=c.label, period_s=c.period_s,
                     delta=c.delta, epsilon=c.epsilon, d=c.d, seed=seed, frames=frames,
                     rms_position_m=rms, rms_heading_deg=None if rms is None else 0.5,
                     peak_excursion_m=None, recovery_s=None, tti_max_s=None,
                     finite=rms is not None, outside_paper_condition=c.delta == 1.0, events=[],
                     error=None)


def _synthetic() -> tuple[StudySpec, list[RunRecord]]:
    """Periodic at 2 budgets; self 10 % lower at equal frames; one self run lost the ship."""
    spec = StudySpec(scenarios=("paper",), seeds=(1, 2, 3, 4), policies=("self", "periodic"),
                     periods_s=(1.0, 3.0), eps_over_d_s=(1.0, 3.0), delta_over_d_s=(10.0,),
                     d_per_s=(0.1,), n_boot=300)
    recs = []
    for c in configs(spec):
        for s in spec.seeds:
            frames = 2100 if (c.period_s == 1.0 or c.epsilon == 0.1) else 700
            rms = (0.5 if frames == 2100 else 0.6) * (1 + 0.1 * s)
            if c.policy == "self":
                rms = None if (c.epsilon == 0.3 and s == 4) else 0.9 * rms
            recs.append(_record(c, s, frames, rms))
    return spec, recs


def test_verdicts_on_synthetic_runs_and_strict_json():
    spec, recs = _synthetic()
    assert metrics_of(recs) == ["rms_position_m"]
    doc = study_document(spec, list(reversed(recs)), analyse(spec, recs))
    assert doc["budgets"] == [700, 2100]
    v700, v2100 = doc["verdicts"]
    c = v2100["comparisons"][0]
    assert (c["a"], c["b"], c["outcome"], v2100["lowest"]) == ("self", "periodic", "lower",
                                                               "self")
    assert c["rel_pct"]["value"] == pytest.approx(-10.0)
    # at 700 frames self's only config lost the ship on seed 4: not on the front, and the
    # front's lowest point is 2100 frames, so self cannot reach 700
    assert v700["values"]["self"]["value"] is None
    assert v700["comparisons"][0]["outcome"] == "out of range" and v700["lowest"] == "periodic"
    text = dumps(doc)
    json.loads(text, parse_constant=lambda name: pytest.fail(f"{name} in study.json"))
    assert [r["seed"] for r in doc["runs"][:4]] == [1, 2, 3, 4]  # sorted whatever came in
    assert text == dumps(study_document(spec, recs, analyse(spec, recs)))
    assert spec_of(json.loads(text)) == spec


def test_a_failed_run_is_recorded_not_fatal(tmp_path):
    from dphil.run.study import record, write_outputs
    from dphil.run.study_runs import run_point_or_failure

    f = run_point_or_failure("self", "no-such-sea", [], 1, 1.0)
    assert "error" in f and "no-such-sea" in f["error"]
    spec, recs = _synthetic()
    recs[0] = record(configs(spec)[0], "paper", 1, f)
    assert recs[0]["frames"] is None and recs[0]["error"] == f["error"]
    doc = study_document(spec, recs, analyse(spec, recs))
    write_outputs(tmp_path, doc)
    md = (tmp_path / "study.md").read_text()
    assert "1 raised an error" in md and "| failed |" in md


def test_tiny_study_end_to_end(tmp_path):
    """2 policies x 2 budgets x 2 seeds x 10-s runs on the paper scenario, one process."""
    from dphil.report.study import write_study_html
    from dphil.run.study import run_study, write_outputs, write_runs

    spec = StudySpec(scenarios=("paper",), seeds=(1, 2), duration_s=10.0,
                     policies=("self", "periodic"), periods_s=(1.0, 4.0),
                     eps_over_d_s=(1.0, 4.0), delta_over_d_s=(10.0,), d_per_s=(0.1,),
                     n_boot=200)
    recs = run_study(spec, workers=1)
    assert len(recs) == 8 and all(r["finite"] for r in recs)
    per = {r["config"]: r["frames"] for r in recs if r["policy"] == "periodic"}
    assert per == {"periodic T=1": 70, "periodic T=4": 21}  # 7 channels at 0, 1 .. 9 / 0, 4, 8 s
    assert all(r["outside_paper_condition"] == (r["delta"] == 1.0) for r in recs)
    doc = study_document(spec, recs, analyse(spec, recs))
    write_outputs(tmp_path, doc)
    page = write_study_html(tmp_path).read_text()
    runs = json.loads(write_runs(tmp_path, spec, recs).read_text())
    assert spec_of(runs) == spec
    assert study_document(spec_of(runs), runs["runs"], analyse(spec, runs["runs"])) == doc
    assert (tmp_path / "fronts.png").stat().st_size > 5000
    assert "Verdict at equal budget" in page and "data:image/png;base64," in page
    assert "| 21 |" in (tmp_path / "study.md").read_text()


@pytest.mark.slow
def test_study_on_a_dask_local_cluster_equals_the_local_pool(tmp_path):
    """3 policies x 2 budgets x 2 seeds x paper and squall (from 70 s), 80-s runs: the same
    study.json from a Dask LocalCluster as from the process pool."""
    pytest.importorskip("dask.distributed")
    from dphil.cli.main import main

    grid = ["study", "--scenarios", "paper,squall", "--seeds", "1,2", "--duration", "80",
            "--periods", "1,4", "--eps-over-d", "1", "--delta-over-d", "10", "--d", "0.1,0.005",
            "--event-delta", "0.3", "--event-epsilon", "0.05,0.2", "--boot", "200", "--quiet"]
    local, dask = tmp_path / "local", tmp_path / "dask"
    assert main([*grid, "--workers", "2", "--out", str(local)]) == 0
    assert main([*grid, "--dask-local", "2", "--out", str(dask)]) == 0
    for name in ("study.json", "study.md", "study.html"):
        assert (local / name).read_text() == (dask / name).read_text(), name
    doc = json.loads((local / "study.json").read_text())
    assert len(doc["runs"]) == 2 * (2 + 2 + 2) * 2
    assert {v["scenario"] for v in doc["verdicts"]} == {"paper", "squall"}
    assert {f["metric"] for f in doc["fronts"]} >= {"rms_position_m", "peak_excursion_m"}
    assert "dask LocalCluster" in (dask / "timing.json").read_text()
    again = tmp_path / "again"
    assert main(["study", "--from", str(local / "study.json"), "--quiet", "--out",
                 str(again)]) == 0
    assert (again / "study.json").read_text() == (local / "study.json").read_text()


def _sleep(seconds: float) -> float:
    import time

    time.sleep(seconds)
    return seconds


def test_a_stopped_local_pool_kills_its_workers_at_once():
    """Ctrl-C during run_jobs: the workers (which ignore it: the parent acts) are killed; the
    running and queued jobs are not waited for (review: minutes to hours, every further Ctrl-C
    only counted)."""
    import os
    import signal
    import threading
    import time

    from dphil.run.study_runs import run_jobs

    threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT)).start()
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        run_jobs(_sleep, [(60.0,)] * 5, workers=2)
    assert time.monotonic() - t0 < 20.0
