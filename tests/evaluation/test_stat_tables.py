"""comparisons.csv, agreement.csv and aggregates.csv (docs/model.md section 9) on synthetic
per-replicate tables with known answers, and the report sections that state them."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lanegame.evaluation.compare import equivalence_lines
from lanegame.evaluation.run_report import build_report
from lanegame.pipeline.verdicts import (
    MARGINS,
    aggregates,
    agreement_counts,
    agreement_tests,
    comparisons,
    paired_headline,
    verdicts,
)

N = 6


def replicates(backends=("grid", "sumo"), calibrated=True, noise=0.15) -> pd.DataFrame:
    """Two roads, 6 replicates. Reward per step: R1 = base_j (the replicate's shared traffic),
    R2 = base_j - 0.2, composite = base_j + 0.05 on road1 and base_j + 0.001 on road2 (tied
    with R1 within the 0.01 margin), the oracle on top. Off-paved = (1 - reward) / 1.5."""
    rng = np.random.default_rng(0)
    rows = []
    for road in ("road1", "road2"):
        base = 0.6 + rng.normal(0, noise, N)  # common random numbers: large shared noise
        jitter = rng.normal(0, 0.001, (4, N))
        rewards = {"composite": base + (0.05 if road == "road1" else 0.001) + jitter[0],
                   "R1": base + jitter[1], "R2": base - 0.2 + jitter[2],
                   "optimal": base + 0.1 + jitter[3]}
        labels = [(b, "") for b in backends] + ([("grid-calibrated", "sumo")] if calibrated
                                                 else [])
        for backend, on in labels:
            for policy, r in rewards.items():
                for j in range(N):
                    rows.append({"road": road, "policy": policy, "backend": backend,
                                 "traffic": "thesis", "replicate": j, "seed": 100 + j,
                                 "steps": 1000, "off_paved_rate": (1 - r[j]) / 1.5,
                                 "collision_rate": 0.0, "reward_per_step": r[j],
                                 "calibrated_on": on})
    return pd.DataFrame(rows)


def test_paired_verdicts_against_every_primitive():
    comp = comparisons(replicates(calibrated=False))
    assert set(comp.policy) == {"composite"} and set(comp.baseline) == {"R1", "R2"}
    grid = comp[comp.backend == "grid"].set_index(["road", "baseline"])
    # the shared noise (sd 0.15) cancels in the paired difference: decided at 6 drives
    assert grid.loc[("road1", "R1"), "verdict"] == "better"
    assert grid.loc[("road1", "R1"), "diff"] == pytest.approx(0.05, abs=0.003)
    assert grid.loc[("road2", "R1"), "verdict"] == "equivalent"
    assert grid.loc[("road2", "R2"), "verdict"] == "better"
    assert bool(grid.loc[("road1", "R1"), "best"]) and not bool(grid.loc[("road1", "R2"), "best"])
    assert (comp.n == N).all() and not comp.worse_holm.any()
    assert (comp.p_worse_holm >= comp.p_worse - 1e-12).all()
    headline, score = paired_headline(comp)
    assert headline == "composite" and score.at_least.iloc[0] == 4  # 2 roads x 2 backends
    # unpaired, the same numbers would be tied on road1: the shared noise does not cancel
    g = replicates(calibrated=False)
    g = g[(g.backend == "grid") & (g.road == "road1")]
    c = g[g.policy == "composite"].reward_per_step.to_numpy()
    b = g[g.policy == "R1"].reward_per_step.to_numpy()
    from lanegame.stats import t_half

    unpaired = 2.228 * np.sqrt((c.var(ddof=1) + b.var(ddof=1)) / N)  # t_{0.975,10}
    assert unpaired > 0.05 > 10 * t_half(c - b)


def test_a_composite_worse_than_a_primitive_is_flagged_after_holm():
    reps = replicates(calibrated=False)
    worse = (reps.policy == "composite") & (reps.road == "road1")
    reps.loc[worse, "reward_per_step"] -= 0.2  # now 0.15 below R1
    comp = comparisons(reps)
    r = comp[(comp.road == "road1") & (comp.backend == "grid") & (comp.baseline == "R1")]
    assert r.verdict.iloc[0] == "worse" and bool(r.worse_holm.iloc[0])


def test_equivalence_against_the_exact_expectation():
    reps = replicates(noise=0.005)
    # the calibrated grid's exact expectation: the sumo drives' mean, except for R2 on road1
    # (0.1 more off-paved: different) and R1 on road2 (noisy sumo drives: inconclusive)
    sim = reps[reps.backend == "sumo"]
    exact = sim.groupby(["road", "policy"])[["off_paved_rate", "collision_rate",
                                             "reward_per_step"]].mean()
    metrics = []
    for (road, policy), e in exact.iterrows():
        off = e.off_paved_rate + (0.1 if (road, policy) == ("road1", "R2") else 0.0)
        metrics.append({"road": road, "policy": policy, "backend": "grid-calibrated",
                        "calibrated_on": "sumo", "traffic": "thesis",
                        "horizon_off_paved_rate": off, "horizon_collision_rate": 0.0,
                        "horizon_reward_per_step": 1 - 1.5 * off})
    noisy = (reps.backend == "sumo") & (reps.road == "road2") & (reps.policy == "R1")
    reps.loc[noisy, "off_paved_rate"] += np.array([-0.06, 0.06] * 3)
    agr = agreement_tests(reps, pd.DataFrame(metrics))
    assert len(agr) == 2 * 4 * 3 and set(agr.simulator) == {"sumo"}
    v = agr.set_index(["road", "policy", "metric"]).verdict
    assert v[("road1", "R2", "off_paved_rate")] == "different"
    assert v[("road1", "R2", "reward_per_step")] == "different"
    assert v[("road2", "R1", "off_paved_rate")] == "inconclusive"
    assert v[("road1", "composite", "off_paved_rate")] == "equivalent"
    # never a collision in 6 x 1,000 steps: the rule of three (3 / 6,000 = 0.0005 per step)
    # stays inside the 0.002 margin around an exact rate of 0
    assert v[("road1", "composite", "collision_rate")] == "equivalent"
    inc = agr[agr.verdict == "inconclusive"]
    assert (inc.drives > N).all()
    assert (agr.margin == agr.metric.map(MARGINS)).all()
    counts = agreement_counts(agr)
    row = counts.iloc[0]
    assert row.rows == 24 and row.different == 2 and row.inconclusive >= 1
    assert row.equivalent + row.different + row.inconclusive == 24
    lines = equivalence_lines(counts)
    assert "2 different" in lines[0]


def test_aggregates_stratified_over_roads():
    reps = replicates(calibrated=False)
    gaps = pd.DataFrame({"road": ["road1", "road2"], "random_reward_per_step": [0.0, 0.0],
                         "optimal_reward_per_step": [1.0, 1.0]})
    agg = aggregates(reps, gaps)
    grid = agg[agg.backend == "grid"].set_index("statistic")
    g = reps[(reps.backend == "grid") & (reps.policy == "composite")]
    per_road = g.groupby("road").reward_per_step.mean()
    assert grid.at["mean_reward", "value"] == pytest.approx(per_road.mean())
    assert grid.at["mean_gap_closed", "value"] == pytest.approx(per_road.mean())
    assert grid.at["mean_reward", "low"] < per_road.mean() < grid.at["mean_reward", "high"]
    # the composite beats R1 in every replicate of road1 and in about half of road2's
    p = grid.at["p_beats_best", "value"]
    assert 0.5 < p < 1.0 and grid.at["p_beats_best", "roads"] == 2
    assert "mean_gap_closed" not in set(agg[agg.backend == "sumo"].statistic)


def run_with_stats(tmp_path, noise: float):
    """A run directory with metrics.csv and the statistics tables of :func:`replicates`."""
    from lanegame.evaluation.runs import write_stat_tables
    from lanegame.pipeline.evaluate import metrics_from_replicates

    reps = replicates(noise=noise)
    metrics = metrics_from_replicates(reps.drop(columns="calibrated_on"))
    metrics["calibrated_on"] = ""
    cal = metrics.backend == "grid-calibrated"
    metrics.loc[cal, "calibrated_on"] = "sumo"
    for m in ("off_paved_rate", "collision_rate", "reward_per_step"):
        metrics[f"horizon_{m}"] = np.where(cal, metrics[m], np.nan)
    run = tmp_path / "run"
    run.mkdir()
    metrics.to_csv(run / "metrics.csv", index=False)
    write_stat_tables(run, reps, verdicts(reps, metrics))
    return run


def test_report_states_aggregates_verdicts_and_equivalence(tmp_path):
    run = run_with_stats(tmp_path, noise=0.005)
    for f in ("replicates.csv", "replicates.parquet", "comparisons.csv", "agreement.csv",
              "aggregates.csv"):
        assert (run / f).is_file(), f
    report = build_report(run)
    summary = " ".join(next(s for s in report.sections if s.title == "Summary").text)
    assert summary.startswith("composite on grid, across 2 roads (stratified bootstrap 95%)")
    assert "Headline: composite" in summary
    assert "variants" not in summary  # the horizon_* columns vary per row: not a variant
    assert "Calibrated grid against sumo (thesis traffic)" in summary
    section = next(s for s in report.sections if s.title == "Composites against the primitives")
    assert [n for n, _ in section.tables][0] == "aggregates across roads"
    grid = next(s for s in report.sections if s.title == "Grid against the simulators")
    counts = grid.tables[0][1]
    assert counts.rows.iloc[0] == 24 and counts.equivalent.iloc[0] == 24
    assert [name for name, _ in grid.figures] == ["grid-vs-simulators-equivalence"]
    from lanegame.evaluation.report import write_report

    md, _ = write_report(report, run)
    assert "grid-vs-simulators-equivalence" in md.read_text()


def test_equivalence_verdict_states_the_inconclusive_share_the_total_and_the_budget(tmp_path):
    """Noisy drives (sd 0.15 over 6 drives) leave most equivalence tests inconclusive: the
    verdict says so, with the total and the budget, instead of a bare count of the equivalent
    rows that reads as a failure of the grid."""
    from lanegame.evaluation.sections import verdict_problems

    run = run_with_stats(tmp_path, noise=0.15)
    r = agreement_counts(pd.read_csv(run / "agreement.csv")).iloc[0]
    assert r.rows == 24 and r.inconclusive > r.equivalent + r.different
    assert (r.steps, r.drives) == (1000, N)
    verdict = build_report(run).sections[0].verdict
    line = next(x for x in verdict if "TOST" in x)
    assert (f"sumo {r.equivalent} equivalent, {r.inconclusive} inconclusive, {r.different} "
            f"different of 24 rows at 1000 steps x 6 drives: too few drives to decide") in line
    assert all(verdict_problems(x) == [] for x in verdict)
    summary = " ".join(next(s for s in build_report(run).sections if s.title == "Summary").text)
    assert f"{r.inconclusive} inconclusive, {r.different} different of 24 rows" in summary
