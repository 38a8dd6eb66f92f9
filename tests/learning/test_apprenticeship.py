"""Phase 1 learners on a tiny road (3 lanes, D = 3: 34 car configurations, 306 states), where
the full LP is cheap: LPAL by column generation equals the full LP, MWAL's game value
approaches v*, the occupancy conversion keeps the mixture's feature expectations, policy
iteration is optimal, behaviour cloning copies the demonstrations."""

from __future__ import annotations

import numpy as np
import pytest

from lanegame.grid import RoadModel, expert_policy, simulate_road
from lanegame.learning import (
    behaviour_cloning,
    best_response,
    game_value,
    lpal,
    mwal,
    mwal_regret_bound,
    projection,
    random_policy,
    stationary_policy,
)
from lanegame.learning.planning import deterministic_table
from lanegame.scenarios import road_from_toml_text

TINY = ('name = "tiny"\nlanes = 3\nregion_length = 3\nspawn_probability = 0.5\n'
        'terrain = """\n#..\n.#.\n..#\n"""\n')


@pytest.fixture(scope="module")
def tiny():
    road = road_from_toml_text(TINY, "<tiny>")
    model = RoadModel.from_road(road)
    expert = expert_policy(road.terrain, road.region_length)
    return road, model, expert


@pytest.fixture(scope="module")
def mu_E(tiny):
    # a noisy estimate, as the learners see it: v* is then not simply 0
    _, model, expert = tiny
    return model.feature_expectations(expert) + np.array([0.3, -0.4, 0.2, -0.1])


def test_best_response_is_optimal(tiny):
    _, model, _ = tiny
    w = np.array([0.1, 0.4, 0.2, 0.3])
    br = best_response(model, w)
    R = model.reward(w)
    Q = model.q_values(br.values, R)
    # Bellman optimality: no action improves on the policy's own value anywhere
    np.testing.assert_allclose(Q.max(axis=-1), br.values, atol=1e-9)
    # and value iteration from scratch reaches the same optimal values
    V = np.zeros(model.shape)
    for _ in range(3000):
        V = model.q_values(V, R).max(axis=-1)
    np.testing.assert_allclose(V, br.values, atol=1e-8)


def test_lpal_columns_equal_full_lp(tiny, mu_E):
    _, model, _ = tiny
    full = lpal(model, mu_E, method="full")
    cols = lpal(model, mu_E)
    assert cols.value == pytest.approx(full.value, abs=1e-7)
    assert cols.upper - cols.value <= 1e-7
    # the returned stationary policy attains v*
    assert game_value(model.feature_expectations(cols.policy), mu_E) == pytest.approx(
        cols.value, abs=2e-6)
    assert game_value(model.feature_expectations(full.policy), mu_E) == pytest.approx(
        full.value, abs=1e-6)


def test_expert_and_random_never_beat_v_star(tiny, mu_E):
    _, model, expert = tiny
    v = lpal(model, mu_E).value
    assert game_value(model.feature_expectations(expert), mu_E) <= v + 1e-9
    assert game_value(model.feature_expectations(random_policy(model)), mu_E) <= v + 1e-9


def test_mwal_approaches_lpal(tiny, mu_E):
    _, model, _ = tiny
    v = lpal(model, mu_E).value
    gaps = {}
    for step, T in (("thesis", 100), ("thesis", 300), ("tuned", 300)):
        res = mwal(model, mu_E, T, step_size=step)
        gv = game_value(res.mu, mu_E)
        assert gv <= v + 1e-6  # nobody beats the max-min value
        assert v - gv <= mwal_regret_bound(model.n_features, T, model.gamma)
        gaps[step, T] = v - gv
    assert gaps["thesis", 300] < gaps["thesis", 100]
    assert gaps["tuned", 300] < 0.05  # the tuned step gets close (thesis step: ~0.18)
    assert gaps["tuned", 300] < gaps["thesis", 300] / 3


def test_stationary_policy_keeps_mixture_feature_expectations(tiny, mu_E):
    _, model, _ = tiny
    res = mwal(model, mu_E, 40, step_size="tuned")
    assert len({a.tobytes() for a in res.mixture.actions}) > 1  # a genuine mixture
    np.testing.assert_allclose(res.mu, res.mixture.feature_expectations(model), atol=1e-8)
    np.testing.assert_allclose(res.mu, res.iterate_mu.mean(axis=0), atol=1e-8)
    # per-state mixing instead would not preserve them in general
    tables = [res.mixture.table(i) for i in range(len(res.mixture))]
    pol = stationary_policy(model, tables, res.mixture.weights)
    np.testing.assert_allclose(model.feature_expectations(pol), res.mu, atol=1e-8)


def test_projection_mixture_and_distance(tiny, mu_E):
    _, model, _ = tiny
    res = projection(model, mu_E, 30)
    np.testing.assert_allclose(res.mu, res.mixture.feature_expectations(model), atol=1e-8)
    assert res.mixture.weights.sum() == pytest.approx(1.0)
    first = np.linalg.norm(res.iterate_mu[0] - mu_E)
    assert res.info["distance"] < first  # projection moved towards mu_E
    assert game_value(res.mu, mu_E) <= lpal(model, mu_E).value + 1e-6


def test_behaviour_cloning_copies_visited_states(tiny):
    road, model, expert = tiny
    drive = simulate_road(road, expert, 50, 200, np.random.default_rng(1), record=True)
    rec = drive.records
    bc = behaviour_cloning(rec.config, rec.prev_lane, rec.row, rec.action, model.n_configs,
                           model.lanes, model.rows)
    visited = np.zeros(model.shape, bool)
    visited[rec.config, rec.prev_lane, rec.row] = True
    det = (expert.table.max(axis=-1) == 1.0) & visited
    np.testing.assert_array_equal(bc.table[det], expert.table[det])
    assert (~visited).any()
    # states no demonstration reached act as the demonstrations did in that lane and row
    counts = np.zeros((model.lanes, model.rows, 3))
    np.add.at(counts, (rec.prev_lane.ravel(), rec.row.ravel(), rec.action.ravel()), 1.0)
    freq = counts / counts.sum(axis=-1, keepdims=True)
    c, l, n = np.nonzero(~visited)
    np.testing.assert_allclose(bc.table[c, l, n], freq[l, n])
    assert bc.meta["filled_share"] == pytest.approx((~visited).mean())


def test_random_policy_is_uniform(tiny):
    _, model, _ = tiny
    t = model.table(random_policy(model))
    np.testing.assert_allclose(t, 1.0 / 3.0)


def test_deterministic_table_epsilon_soft():
    t = deterministic_table(np.array([0, 2], dtype=np.int8), 0.3)
    np.testing.assert_allclose(t, [[0.8, 0.1, 0.1], [0.1, 0.1, 0.8]])


def test_lpal_value_is_zero_against_the_exact_expert():
    """Known answer: against its exact mu_E the expert scores 0, so v* >= 0; on R6 the expert
    never collides, so nobody beats it on the no-collision feature and v* = 0 exactly."""
    from lanegame.scenarios import resolve_roads

    road = resolve_roads(["R6"])[0]
    model = RoadModel.from_road(road)
    expert = expert_policy(road.terrain, road.region_length)
    assert model.long_run_rates(expert)["collisions"] == pytest.approx(0.0, abs=1e-12)
    mu_E = model.feature_expectations(expert)
    res = lpal(model, mu_E)
    assert res.value == pytest.approx(0.0, abs=1e-7)
    assert res.upper == pytest.approx(0.0, abs=1e-7)
    assert game_value(model.feature_expectations(res.policy), mu_E) == pytest.approx(0.0,
                                                                                    abs=2e-6)


def test_default_demonstrations_leave_no_truncation_margin():
    """700-step demonstrations undercount every feature's tail; the game reads that as a margin
    learners have over the expert. Known answer on R1 (all paved, the expert never collides):
    the lane features sum to 0.5/(1-gamma) for every policy, so v* = (that sum minus mu_E's
    lane sum) / 5 = 0.5 gamma^700/(1-gamma)/5 = 0.0088 for 700 steps, and 0 for the default."""
    from lanegame.pipeline.basis import BasisConfig, demonstrations
    from lanegame.scenarios import resolve_roads

    road = resolve_roads(["R1"])[0]
    model = RoadModel.from_road(road)
    expert = expert_policy(road.terrain, road.region_length)
    rng = np.random.default_rng(3)
    short, _ = demonstrations(road, expert, BasisConfig(demos=5, demo_steps=700), rng)
    full, _ = demonstrations(road, expert, BasisConfig(demos=5), rng)
    perfect = 0.5 / (1.0 - model.gamma)
    tail = 0.5 * model.gamma**700 / (1.0 - model.gamma)  # 0.044
    assert perfect - short[:, -1].mean() == pytest.approx(tail, rel=1e-9)
    assert perfect - short[:, :-1].sum(axis=1).mean() == pytest.approx(tail, rel=1e-9)
    assert perfect - full[:, -1].mean() < 1e-9
    assert lpal(model, short.mean(axis=0)).value == pytest.approx(tail / 5, abs=1e-7)
    assert lpal(model, full.mean(axis=0)).value == pytest.approx(0.0, abs=1e-7)


def test_mwal_default_step_reaches_lp_value(tiny, mu_E):
    """At the defaults (T = 100, the tuned step) MWAL's mixture is within 0.05 of the LP's v*
    on the tiny road (0.04 measured), where the thesis's step at the same T stays 0.19 away:
    the thesis's gains span a small part of [0, 1], so its step barely moves the weights."""
    _, model, _ = tiny
    v = lpal(model, mu_E).value
    default = mwal(model, mu_E)
    assert default.info["step_size"] == "tuned" and len(default.mixture) == 100
    gap = v - game_value(default.mu, mu_E)
    assert -1e-6 <= gap <= 0.05
    thesis = v - game_value(mwal(model, mu_E, 100, step_size="thesis").mu, mu_E)
    assert gap < thesis / 4
