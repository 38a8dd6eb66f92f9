"""The verdicts are results (docs/model.md section 9): a library user who calls
:func:`lanegame.pipeline.evaluate.evaluate_roads` receives them in the result
(``EvaluationResult.verdicts``), each checked here against a direct ``scipy.stats``
computation on the result's own replicates; the evaluation layer writes exactly those tables.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import scipy.stats

from lanegame.evaluation import runs
from lanegame.learning.composition import CompositionConfig
from lanegame.pipeline.evaluate import EvaluateConfig, evaluate_roads
from lanegame.pipeline.roles import Role, role_of
from lanegame.pipeline.verdicts import (
    COMPARISON_COLUMNS,
    MODEL_CHECK_COLUMNS,
    Verdicts,
    verdicts,
)
from lanegame.scenarios import load_road

TINY = CompositionConfig(iterations=4, refresh_every=2)


def _drives(ev, road: str, policy: str, metric: str) -> np.ndarray:
    """The replicates of ``policy`` on ``road``, in replicate order."""
    r = ev.replicates
    g = r[(r.road == road) & (r.policy == policy)].sort_values("replicate")
    return g[metric].to_numpy(dtype=float)


@pytest.fixture(scope="module")
def grid_eval(basis_dir):
    cfg = EvaluateConfig(steps=40, replicates=3, composition=TINY, nature_table=False)
    return evaluate_roads([load_road("road1")], basis_dir, cfg, progress=False)


def test_evaluate_roads_returns_the_verdicts(grid_eval):
    v = grid_eval.verdicts
    assert isinstance(v, Verdicts)
    assert list(v.comparisons.columns) == COMPARISON_COLUMNS
    assert list(v.model_check.columns) == MODEL_CHECK_COLUMNS
    comps = {p for p in grid_eval.metrics.policy if role_of(p) is Role.COMPOSITE}
    prims = {p for p in grid_eval.metrics.policy if role_of(p) is Role.PRIMITIVE}
    # every composite against every primitive, once
    assert len(v.comparisons) == len(comps) * len(prims) > 0
    assert set(v.comparisons.policy) == comps and set(v.comparisons.baseline) == prims
    # on the grid every policy's exact long-run reward is known: the verdict is the exact
    # difference (docs/model.md section 9.3), from the result's own exact values
    ex = grid_eval.exact["road1"]
    assert (v.comparisons.method == "exact").all()
    for r in v.comparisons.itertuples():
        assert r.diff == pytest.approx(ex[r.policy] - ex[r.baseline], abs=1e-12)
    best = v.comparisons[v.comparisons.best]
    assert set(best.baseline) == {max(prims, key=ex.__getitem__)}


def test_the_model_check_is_scipy_on_the_replicates(grid_eval):
    # the grid's drives against its exact values: each row's mean and 95% half-width are the
    # Student-t interval of the replicates (scipy.stats), and ``inside`` says |mean - exact|
    # is within it
    mc = grid_eval.verdicts.model_check
    assert len(mc) == 3 * len(grid_eval.metrics)
    for r in mc.itertuples():
        x = _drives(grid_eval, r.road, r.policy, r.metric)
        half = scipy.stats.t.ppf(0.975, x.size - 1) * scipy.stats.sem(x)
        assert r.mean == pytest.approx(x.mean(), abs=1e-12)
        if np.isfinite(half):
            assert r.ci95 == pytest.approx(half, rel=1e-9, abs=1e-12)
        assert r.inside == bool(abs(r.mean - r.exact) <= (r.ci95 if math.isfinite(r.ci95)
                                                          else 0.0))


def test_the_aggregates_are_the_replicates_mean(grid_eval):
    # one road: the mean reward across roads is the composite's mean drive, inside its
    # stratified bootstrap interval
    agg = grid_eval.verdicts.aggregates
    mean = agg[agg.statistic == "mean_reward"].set_index("policy")
    for c in {p for p in grid_eval.metrics.policy if role_of(p) is Role.COMPOSITE}:
        x = _drives(grid_eval, "road1", c, "reward_per_step")
        assert mean.at[c, "value"] == pytest.approx(np.mean(x), abs=1e-12)
        assert mean.at[c, "low"] - 1e-12 <= mean.at[c, "value"] <= mean.at[c, "high"] + 1e-12


def test_the_writer_writes_the_verdicts_it_was_given(grid_eval, tmp_path):
    runs.write_evaluation(grid_eval, tmp_path / "e")
    for name, table in grid_eval.verdicts.tables().items():
        path = tmp_path / "e" / f"{name}.csv"
        if not len(table) and name not in ("comparisons", "aggregates"):
            assert not path.exists(), name
            continue
        assert path.read_text() == table.to_csv(index=False), name
    back = runs.load_evaluation(tmp_path / "e")
    pd.testing.assert_frame_equal(back.verdicts.comparisons, grid_eval.verdicts.comparisons,
                                  check_dtype=False)


def test_paired_verdicts_are_scipy_ttest_rel():
    # where no exact value is known (a simulator), each row is the paired t interval of the
    # per-replicate differences: scipy.stats.ttest_rel's interval, and p_worse its one-sided
    # p-value of "the composite is worse"
    rng = np.random.default_rng(3)
    base = rng.normal(0.5, 0.2, 8)  # common random numbers: the replicate's shared traffic
    rewards = {"composite": base + 0.02 + rng.normal(0, 0.01, 8),
               "R1": base + rng.normal(0, 0.01, 8), "R2": base - 0.1 + rng.normal(0, 0.01, 8)}
    reps = pd.DataFrame([{"road": "road1", "policy": p, "backend": "highway",
                          "traffic": "thesis", "replicate": j, "seed": j, "steps": 100,
                          "off_paved_rate": 0.0, "collision_rate": 0.0,
                          "reward_per_step": float(x[j])}
                         for p, x in rewards.items() for j in range(8)])
    v = verdicts(reps, pd.DataFrame())
    assert (v.comparisons.method == "paired t").all() and len(v.comparisons) == 2
    for r in v.comparisons.itertuples():
        t = scipy.stats.ttest_rel(rewards["composite"], rewards[r.baseline])
        ci = t.confidence_interval(0.95)
        assert (r.diff_low, r.diff_high) == pytest.approx((ci.low, ci.high), abs=1e-12)
        less = scipy.stats.ttest_rel(rewards["composite"], rewards[r.baseline],
                                     alternative="less")
        assert r.p_worse == pytest.approx(less.pvalue, rel=1e-9)
    assert v.comparisons.set_index("baseline").at["R2", "verdict"] == "better"


@pytest.mark.highway
def test_evaluate_roads_on_a_simulator_returns_scipy_paired_verdicts(basis_dir):
    # the library user's call on a simulator: the result's comparisons are scipy's paired t
    # test of its own replicates
    cfg = EvaluateConfig(steps=12, replicates=3, backend="highway", composition=TINY,
                         nature_table=False, front=False)
    ev = evaluate_roads([load_road("road1")], basis_dir, cfg, progress=False)
    comp = ev.verdicts.comparisons
    assert len(comp) and (comp.method == "paired t").all()
    for r in comp.itertuples():
        a = _drives(ev, r.road, r.policy, "reward_per_step")
        b = _drives(ev, r.road, r.baseline, "reward_per_step")
        assert r.diff == pytest.approx(np.mean(a - b), abs=1e-12)
        if np.std(a - b) > 0:
            ci = scipy.stats.ttest_rel(a, b).confidence_interval(0.95)
            assert (r.diff_low, r.diff_high) == pytest.approx((ci.low, ci.high), abs=1e-12)
