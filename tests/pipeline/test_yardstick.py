"""The demonstrator as the yardstick and the exact front (docs/model.md sections 5.6, 5.7):
the expert's exact rates, the composition's blindness to it, gaps.csv's new columns by their
formulas, the front against the constrained MDP's linear program, the exact verdicts on the
grid, and the paired verdicts against the demonstrator."""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd
import pytest

from lanegame.evaluation.basis_runs import load_basis
from lanegame.evaluation.yardstick import as_good_table, collisions_in_words, yardstick_lines
from lanegame.grid import RoadModel, expert_policy
from lanegame.learning.composition import CompositionConfig
from lanegame.learning.planning import optimal_policy
from lanegame.pipeline import evaluate as ev
from lanegame.pipeline.demo import make_policy
from lanegame.pipeline.front import (
    _lower_hull,
    constrained_lp,
    exact_front,
    excess_from_corners,
)
from lanegame.pipeline.verdicts import (
    comparisons,
    exact_verdict,
    expert_comparisons,
    model_check,
)
from lanegame.road import Road
from lanegame.scenarios import load_road

TINY = {"steps": 60, "replicates": 3,
                     "composition": CompositionConfig(iterations=4, refresh_every=2),
                     "nature_table": False}


@pytest.fixture(scope="module")
def road1_result(basis_dir):
    """road1 evaluated on the grid at a tiny budget, the front included."""
    return ev.evaluate_roads([load_road("road1")], load_basis(basis_dir),
                             ev.EvaluateConfig(**TINY), progress=False)


def _tiny_road(seed: int = 3) -> Road:
    rng = np.random.default_rng(seed)
    return Road("tiny", np.where(rng.random((6, 3)) < 0.5, 0.5, -1.0), 3, 0.5)


def test_expert_is_driven_and_its_exact_rates_are_lanegame_demos(road1_result):
    m = road1_result.metrics.set_index("policy")
    assert "expert" in m.index
    road = load_road("road1")
    exact = RoadModel.from_road(road).long_run_rates(make_policy(road, "expert"))
    assert m.at["expert", "exact_off_paved_rate"] == pytest.approx(exact["off_paved"],
                                                                    abs=1e-12)
    assert m.at["expert", "exact_collision_rate"] == pytest.approx(exact["collisions"],
                                                                    abs=1e-12)
    assert m.at["expert", "exact_reward_per_step"] == pytest.approx(exact["reward"], abs=1e-12)
    # the thesis's expert dodges every car it sees in row D: it never collides on road1
    assert exact["collisions"] == pytest.approx(0.0, abs=1e-12)
    assert ev.policy_count(ev.EvaluateConfig(), 8) == len(m)


def test_composition_never_sees_the_expert(monkeypatch, basis_dir):
    """While the road is composed, every name the expert's constructor is bound to raises:
    the composition reads the basis only. After it, evaluate builds the expert and drives it."""
    composing = {"now": False}
    real = expert_policy

    def guarded(*args, **kwargs):
        if composing["now"]:
            raise AssertionError("the composition asked for the expert")
        return real(*args, **kwargs)

    for mod in list(sys.modules.values()):
        if getattr(mod, "__name__", "").startswith("lanegame") and \
                getattr(mod, "expert_policy", None) is real:
            monkeypatch.setattr(mod, "expert_policy", guarded)
    original = ev.run_composition

    def composed(*args, **kwargs):
        composing["now"] = True
        try:
            return original(*args, **kwargs)
        finally:
            composing["now"] = False

    monkeypatch.setattr(ev, "run_composition", composed)
    res = ev.evaluate_road(load_road("road2"), load_basis(basis_dir),
                           ev.EvaluateConfig(**TINY, front=False), progress=False)
    assert "expert" in set(res.metrics.policy)
    # the composition's own inputs: the basis and the road, nothing of the demonstrator
    rc = res.compositions["road2"]
    assert rc.names == tuple(f"R{i}" for i in range(1, 9))
    assert all(p.meta.get("kind") != "expert" or n.startswith("R")
               for n, p in rc.composites.items())


def test_gap_columns_by_their_formulas(road1_result):
    g = road1_result.gaps.set_index("policy")
    m = road1_result.metrics.set_index("policy")
    assert list(road1_result.gaps.columns) == list(ev.GAP_COLUMNS)
    e_off, e_coll = m.at["expert", "exact_off_paved_rate"], m.at["expert", "exact_collision_rate"]
    assert (g.expert_off_paved == e_off).all() and (g.expert_collisions == e_coll).all()
    for p, r in g.iterrows():
        off, coll = m.at[p, "exact_off_paved_rate"], m.at[p, "exact_collision_rate"]
        assert r.off_paved_rate == off and r.collision_rate == coll
        assert bool(r.as_good_as_expert) == (off <= e_off + 0.005 and coll <= e_coll + 0.0005)
        assert r.expert_game_value == pytest.approx(min(e_off - off, e_coll - coll), abs=1e-15)
    assert bool(g.at["expert", "as_good_as_expert"]) and g.at["expert", "expert_game_value"] == 0
    # a tolerance of zero collisions: only who never collides more than the expert passes
    strict = ev.gap_table(road1_result.metrics, road1_result.exact, road1_result.front,
                          ev.EvaluateConfig(collision_tolerance=0.0, off_paved_tolerance=1.0))
    s = strict.set_index("policy")
    assert (s.as_good_as_expert == (s.collision_rate <= e_coll)).all()


def test_no_policy_below_the_front_and_the_oracle_on_it(road1_result):
    g = road1_result.gaps.set_index("policy")
    front = road1_result.front
    bound = float(front.bound.iloc[0])
    assert (g.front_excess >= -bound - 1e-9).all(), g.front_excess
    # the oracle (the optimum of R_w at its collision weight: a weighted sum of the two
    # criteria, so a point of the lower hull) is on the front
    assert g.at["optimal", "front_excess"] == pytest.approx(0.0, abs=bound + 1e-9)
    c = front.sort_values("corner")
    assert np.all(np.diff(c.collision_rate) > 0) and np.all(np.diff(c.off_paved_rate) < 0)
    # convex: the slopes' magnitudes fall as collisions rise
    slope = -np.diff(c.off_paved_rate) / np.diff(c.collision_rate)
    assert np.all(np.diff(slope) <= 1e-9)


def test_front_against_the_constrained_lp():
    """The corners' segments are the LP's optimum at every collision budget between them
    (the constrained MDP over occupancy measures, HiGHS): the front is exact, not only the
    front of the policies planned."""
    m = RoadModel.from_road(_tiny_road())
    f = exact_front(m, tol=1e-12)
    assert f.bound <= 1e-12 and len(f.corners) >= 3
    lo, hi = f.corners[0, 1], f.corners[-1, 1]
    for budget in np.linspace(lo, hi, 7):
        lp = constrained_lp(m, float(budget))
        assert lp["off_paved"] == pytest.approx(float(f.off_paved_at(budget)), abs=1e-7)
        assert lp["collisions"] <= budget + 1e-9
    # the LP's measure is a stationary distribution: it sums to one and is non-negative
    x = constrained_lp(m, float(hi))["x"]
    assert x.sum() == pytest.approx(1.0) and (x >= -1e-12).all()
    # every deterministic corner's exact rates agree with the model's long-run evaluation
    opt = optimal_policy(m)
    lr = m.long_run_rates(opt)
    assert excess_from_corners(f.table(), lr["off_paved"], lr["collisions"]) >= -1e-9


def test_lower_hull_known_answer():
    """Points (off-paved, collisions): (0.3, 0.7) lies above the chord of its neighbours
    (at 0.7 collisions the chord gives 0.12), (0.6, 0.6) and (0.5, 0.25) are dominated; the
    rest are the corners, collisions rising."""
    pts = np.array([[1.0, 0.0], [0.2, 0.5], [0.5, 0.25], [0.0, 1.0], [0.6, 0.6],
                    [0.4, 0.2], [0.3, 0.7]])
    assert _lower_hull(pts).tolist() == [[1.0, 0.0], [0.4, 0.2], [0.2, 0.5], [0.0, 1.0]]


def test_grid_comparisons_are_exact_differences(road1_result):
    comp = comparisons(road1_result.replicates, 0.01, metrics=road1_result.metrics)
    assert set(comp.method) == {"exact"}
    ex = road1_result.metrics.set_index("policy").exact_reward_per_step
    for r in comp.itertuples():
        d = ex[r.policy] - ex[r.baseline]
        assert r.diff == pytest.approx(d, abs=1e-15) and r.diff_low == r.diff_high == r.diff
        assert r.verdict == exact_verdict(d, 0.01)
    assert comp.groupby("policy").best.sum().eq(1).all()
    best = comp[comp.best].baseline.iloc[0]
    prims = [p for p in ex.index if p.startswith("R")]
    assert ex[best] == ex[prims].max()
    # without the exact values the same rows are paired t intervals
    paired = comparisons(road1_result.replicates, 0.01)
    assert set(paired.method) == {"paired t"}


def test_exact_verdict_words():
    assert exact_verdict(0.02, 0.01) == "better" and exact_verdict(-1e-6, 0.01) == "worse"
    assert exact_verdict(1e-12, 0.01) == "equivalent" and exact_verdict(0.0, 0.0) == "tied"


def test_model_check_holds_the_exact_values(road1_result):
    mc = model_check(road1_result.metrics)
    assert len(mc) == 3 * len(road1_result.metrics)
    m = road1_result.metrics.set_index("policy")
    r = mc[(mc.policy == "expert") & (mc.metric == "collision_rate")].iloc[0]
    assert r.exact == m.at["expert", "exact_collision_rate"]
    assert r.inside == (abs(r["mean"] - r.exact) <= r.ci95)


def test_expert_comparisons_paired_known_answer():
    """A simulator's drives: policy A drives 0.01 more off-paved steps than the expert in
    every replicate (worse), B collides 0.002 less (better), C the same (equivalent)."""
    rows = []
    base = {"road": "r", "backend": "highway", "traffic": "thesis", "steps": 100}
    rng = np.random.default_rng(0)
    for j in range(6):
        off, coll = 0.05 + 0.01 * rng.random(), 0.01 + 0.001 * rng.random()
        for p, (o, c) in {"expert": (off, coll), "R1": (off + 0.01, coll),
                          "composite-gpi": (off, coll - 0.002),
                          "composite": (off, coll)}.items():
            rows.append({**base, "policy": p, "replicate": j, "seed": j, "off_paved_rate": o,
                         "collision_rate": c, "reward_per_step": 1 - 1.5 * (o + c)})
    ex = expert_comparisons(pd.DataFrame(rows), None, 0.01)
    v = ex.set_index(["policy", "metric"])
    assert v.at[("R1", "off_paved_rate"), "verdict"] == "worse"
    assert v.at[("R1", "off_paved_rate"), "diff"] == pytest.approx(0.01)
    assert v.at[("composite-gpi", "collision_rate"), "verdict"] == "better"
    assert v.at[("composite-gpi", "collision_rate"), "diff"] == pytest.approx(-0.002)
    assert v.at[("composite", "collision_rate"), "verdict"] == "equivalent"
    assert set(ex.method) == {"paired t"}
    lo, hi = v.at[("composite-gpi", "collision_rate"), "diff_low"], \
        v.at[("composite-gpi", "collision_rate"), "diff_high"]
    assert lo <= -0.002 <= hi


def test_collisions_in_words():
    assert collisions_in_words(0.0) == "none"
    assert collisions_in_words(0.02) == "one every 50 steps"


def test_yardstick_lines_count_roads(road1_result):
    t = road1_result.metrics
    a = as_good_table(t)
    lines = yardstick_lines(t)
    assert lines[0].startswith("As good as the demonstrator in both criteria")
    k = int(a[a.policy == "composite-gpi"].as_good_as_expert.sum())
    assert f"composite-gpi on {k} of 1 roads" in lines[0]
    assert "the demonstrator none" in lines[1]
    # the better state-level composite: the one of larger exact equal-weights reward
    r = t.groupby("policy").exact_reward_per_step.mean()
    best = max(("composite-gpi", "composite-gated"), key=lambda c: r[c])
    k = int(a[a.policy == best].as_good_as_expert.sum())
    assert lines[0].endswith(f"the better state-level composite per road (by equal-weights "
                             f"reward) on {k} of 1 roads.")


def test_the_better_state_level_composite_is_chosen_per_road():
    # two roads: gpi the better on road a and as good; gated the better on road b, not as good
    rows = []
    for road, (gpi, gated) in {"a": ((0.02, 0.0, 0.9), (0.3, 0.0, 0.8)),
                               "b": ((0.02, 0.0, 0.8), (0.3, 0.0, 0.9))}.items():
        for policy, (off, coll, rew) in {"composite-gpi": gpi, "composite-gated": gated,
                                         "expert": (0.02, 0.0, 0.85)}.items():
            rows.append({"road": road, "policy": policy, "backend": "grid",
                         "exact_off_paved_rate": off, "exact_collision_rate": coll,
                         "exact_reward_per_step": rew})
    lines = yardstick_lines(pd.DataFrame(rows))
    assert "composite-gpi on 2 of 2 roads" in lines[0]
    assert "composite-gated on 0 of 2 roads" in lines[0]
    assert lines[0].endswith("(by equal-weights reward) on 1 of 2 roads.")


def test_tolerances_are_checked():
    with pytest.raises(ValueError, match="collision_tolerance"):
        ev.EvaluateConfig(collision_tolerance=-1.0)


def test_tolerances_from_a_config_or_a_suites_settings():
    from lanegame.evaluation.yardstick import tolerances_of
    from lanegame.pipeline.verdicts import TOLERANCES

    assert tolerances_of(None) == TOLERANCES
    t = tolerances_of({"collision_tolerance": 0.002, "off_paved_tolerance": [0.1, 0.2],
                       "margin": 0.02})
    # a swept setting (a list) has no one value: the default stands
    assert t == {"off_paved_rate": 0.005, "collision_rate": 0.002, "reward_per_step": 0.02}
