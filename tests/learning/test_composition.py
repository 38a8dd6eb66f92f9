"""Phase 2 composition (thesis Algorithm 3; docs/model.md section 4) on tiny roads with hand-made
primitives, the matrix games (MW against the HiGHS LP), and the exact value machinery."""

from __future__ import annotations

import numpy as np
import pytest

from lanegame.grid import RoadModel, car_space
from lanegame.grid.space import Policy, mix_policies
from lanegame.learning.composition import (
    CompositionConfig,
    CompositionSolver,
    compose,
    counterfactual_values,
    counterfactual_values_full,
    long_run_many,
    nature_processes,
    region_values_alone,
    solve_matrix_game_lp,
    solve_matrix_game_mw,
)
from lanegame.learning.region_values import region_entries, summed_reward
from lanegame.scenarios import Road

L, D = 3, 2


def constant_policy(action: int, name: str, lanes: int = L, depth: int = D) -> Policy:
    C = car_space(lanes, depth).size
    t = np.zeros((C, lanes, depth, 3))
    t[..., action] = 1.0
    return Policy(t, name)


def random_policy(rng, name: str, lanes: int = L, depth: int = D) -> Policy:
    C = car_space(lanes, depth).size
    t = rng.random((C, lanes, depth, 3)) + 0.05
    return Policy(t / t.sum(-1, keepdims=True), name)


@pytest.fixture(scope="module")
def basis():
    # left, random, right: on a road paved only in lane 1, "left" dominates in every region
    # ("stay" would not: once the composite has brought the agent to lane 1 it is as good)
    C = car_space(L, D).size
    return [constant_policy(0, "left"), Policy(np.full((C, L, D, 3), 1 / 3), "random"),
            constant_policy(2, "right")]


def road_of(rows: list[str], p: float = 0.5, name: str = "tiny") -> Road:
    val = {".": 0.5, "#": -1.0}
    return Road(name, np.array([[val[c] for c in r] for r in rows]), D, p)


LEFT_ROAD = [".##", ".##", ".##", ".##"]


@pytest.mark.parametrize("values", ["counterfactual", "thesis"])
def test_weights_go_to_the_dominating_primitive_in_every_region(basis, values):
    road = road_of(LEFT_ROAD)
    res = compose(road, basis, CompositionConfig(iterations=300, values=values,
                                                 refresh_every=1))
    assert res.weights.shape == (301, 2, 3)
    np.testing.assert_allclose(res.weights[0], 1 / 3)
    # Hedge with the thesis's beta is slow by design: > 0.9 after 300 rounds
    assert np.all(res.final_weights[:, 0] > 0.9), res.final_weights
    assert np.all(np.diff(res.weights[:, :, 0], axis=0) > -1e-12)  # monotone towards "left"
    # the game value rises as the weight moves to "left"
    assert np.all(res.game_values[-1] > res.game_values[0] + 0.05)
    # the LP on the final matrix says "left" is the best pure strategy in each region
    for g in res.games:
        assert g["lp_weights"][0] == pytest.approx(1.0, abs=1e-6)


def test_regions_pick_different_primitives():
    # region 1 paved on the left, region 2 on the right: the composite learns left, then right
    road = road_of([".##", ".##", "##.", "##."], p=0.0)
    basis = [constant_policy(0, "left"), constant_policy(2, "right")]
    res = compose(road, basis, CompositionConfig(iterations=400, refresh_every=1))
    w = res.final_weights
    assert w[0, 0] > 0.5 and w[1, 1] > 0.5, w
    # the purified composite plays "left" in region 1 and "right" in region 2, row by row
    pure = res.purified(basis).table
    np.testing.assert_array_equal(pure[:, :, :2, 0], 1.0)
    np.testing.assert_array_equal(pure[:, :, 2:, 2], 1.0)


def test_tracked_values_match_exact_solves(basis):
    road = road_of([".#.", "..#", "#..", ".#."])
    rng = np.random.default_rng(3)
    b = [random_policy(rng, f"p{i}") for i in range(3)]
    # the thesis step: the weights then move in proportion to the values, so their difference
    # measures the tracking error (the tuned step divides by the gains' spread, tiny on this
    # random basis, and would amplify it)
    exact = compose(road, b, CompositionConfig(iterations=60, refresh_every=1,
                                               resolve_every=1, step_size="thesis"))
    tracked = compose(road, b, CompositionConfig(iterations=60, refresh_every=1,
                                                 resolve_every=1000, track_tol=1.0,
                                                 step_size="thesis"))
    assert tracked.extra["exact_solves"] == 1
    np.testing.assert_allclose(tracked.weights, exact.weights, atol=1e-6)


def test_matrix_game_known_values():
    # matching pennies: value 1/2 with uniform strategies
    v, w = solve_matrix_game_lp(np.array([[1.0, 0.0], [0.0, 1.0]]))
    assert v == pytest.approx(0.5)
    np.testing.assert_allclose(w, [0.5, 0.5], atol=1e-9)
    # rock-paper-scissors (payoffs 0, 1/2, 1): value 1/2
    rps = np.array([[0.5, 0.0, 1.0], [1.0, 0.5, 0.0], [0.0, 1.0, 0.5]])
    v, w = solve_matrix_game_lp(rps)
    assert v == pytest.approx(0.5)
    np.testing.assert_allclose(w, 1 / 3, atol=1e-9)
    # a dominant row: its pure strategy, value = its minimum
    v, w = solve_matrix_game_lp(np.array([[0.9, 0.7], [0.2, 0.6]]))
    assert v == pytest.approx(0.7) and w[0] == pytest.approx(1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_multiplicative_weights_value_matches_the_lp(seed):
    M = np.random.default_rng(seed).random((8, 12))
    v, _ = solve_matrix_game_lp(M)
    mw = solve_matrix_game_mw(M, T=2000)
    assert mw["lower"] <= v + 1e-9 and v <= mw["upper"] + 1e-9
    assert abs(mw["value"] - v) <= mw["bound"]
    assert mw["upper"] - mw["lower"] < 0.05


def test_counterfactual_values_against_full_evaluation():
    """One pass of the switch equals a full evaluation of the switched road policy when
    revisits are negligible (gamma^N ~ 1e-4 with gamma = 0.3, N = 8)."""
    road = road_of([".#.", "..#", "#..", ".#.", "#.#", "...", ".##", "##."])
    m = RoadModel.from_road(road, gamma=0.3)
    rng = np.random.default_rng(0)
    basis = [random_policy(rng, f"p{i}") for i in range(3)]
    w = rng.dirichlet(np.ones(3), size=road.n_regions)
    comp = m.table(mix_policies(basis, w, road.rows))
    V = m.evaluate(comp, summed_reward(m, comp))
    e = region_entries(m, m.occupancy(comp))
    rows = np.stack([p.table for p in basis], axis=3)
    rew = np.stack([summed_reward(m, m.table(p)) for p in basis], axis=-1)
    fast = counterfactual_values(m, rows, rew, V, e)
    full = counterfactual_values_full(m, basis, w)
    np.testing.assert_allclose(fast, full, atol=2e-3)
    # switching a region to the policy it already plays gains nothing
    one_hot = np.zeros_like(w)
    one_hot[:, 1] = 1.0
    comp1 = m.table(mix_policies(basis, one_hot, road.rows))
    V1 = m.evaluate(comp1, summed_reward(m, comp1))
    e1 = region_entries(m, m.occupancy(comp1))
    adv = counterfactual_values(m, rows, rew, V1, e1)
    np.testing.assert_allclose(adv[:, 1], 0.0, atol=1e-8)


def test_thesis_region_values_known_answer():
    # no traffic, all paved: every step's features sum to 0.5 + 0.5 = 1, so one pass is
    # sum_{t<D} gamma^t and the normalised value is (that + D) / (2D)
    road = road_of(["...", "...", "...", "..."], p=0.0)
    m = RoadModel.from_road(road)
    t = np.stack([m.table(constant_policy(1, "stay"))])  # any policy: every lane is paved
    v = region_values_alone(m, t)
    expect = (1 + 0.99 + D) / (2 * D)
    np.testing.assert_allclose(v, expect, rtol=1e-10)


def test_long_run_many_matches_the_model():
    road = road_of([".#.", "..#", "#..", ".#."])
    m = RoadModel.from_road(road)
    rng = np.random.default_rng(5)
    pols = [random_policy(rng, f"p{i}") for i in range(3)]
    lr = long_run_many(m, np.stack([m.table(p) for p in pols]))
    for i, p in enumerate(pols):
        ref = m.long_run_rates(p)
        assert lr["reward"][i] == pytest.approx(ref["reward"], abs=1e-7)
        assert lr["off_paved"][i] == pytest.approx(ref["off_paved"], abs=1e-7)
        assert lr["collisions"][i] == pytest.approx(ref["collisions"], abs=1e-7)


def test_nature_processes():
    procs = nature_processes(5)
    assert len(procs) == 12
    assert len({p.name for p in procs}) == 12
    for p in procs:
        assert sum(p.lane_weights) == pytest.approx(1.0)
    left = next(p for p in procs if p.name == "p0.5-left-heavy")
    assert left.lane_weights[0] > left.lane_weights[-1]
    centre = next(p for p in procs if p.name == "p0.7-centre-heavy")
    assert np.argmax(centre.lane_weights) == 2


def test_adversarial_nature_finds_the_heavy_traffic(basis):
    """Nature's hedge moves weight to the densest traffic (more collisions for the agent);
    the final matrix games agree with the LP within MW's bound."""
    road = road_of(["...", "...", "...", "..."])
    res = compose(road, basis, CompositionConfig(iterations=150, nature="adversarial",
                                                 values="thesis", refresh_every=1))
    assert res.nature_weights.shape == (151, 2, 12)
    q = res.nature_weights[-1]
    dense = [i for i, p in enumerate(res.processes) if p.spawn_probability == 0.7]
    sparse = [i for i, p in enumerate(res.processes) if p.spawn_probability == 0.3]
    assert np.all(q[:, dense].sum(axis=1) > 1 / 3 + 0.05)
    assert np.all(q[:, dense].min(axis=1) > q[:, sparse].max(axis=1))
    for g in res.games:
        assert abs(g["mw_check"] - g["lp_value"]) <= g["mw_check_bound"]


def test_monte_carlo_solver_is_deterministic_and_learns(basis):
    road = road_of(LEFT_ROAD)
    cfg = CompositionConfig(iterations=40, solver="mc", mc_episodes=20, mc_steps=20, seed=7,
                            refresh_every=1)
    a = compose(road, basis, cfg)
    b = compose(road, basis, cfg)
    np.testing.assert_array_equal(a.weights, b.weights)
    assert np.all(a.final_weights[:, 0] > a.final_weights[:, 2])


@pytest.mark.parametrize("cfg", [
    CompositionConfig(iterations=12, refresh_every=3),
    CompositionConfig(iterations=8, nature="adversarial", values="thesis", step_size="thesis"),
    CompositionConfig(iterations=5, solver="mc", mc_episodes=4, mc_steps=8, seed=2),
])
def test_stepped_composition_is_compose_round_by_round(basis, cfg):
    """One Hedge round per step: after t steps the solver holds the weights compose records
    for round t, and its final result is compose's, bit for bit."""
    road = road_of([".#.", "..#", "#..", ".#."])
    ref = compose(road, basis, cfg)
    solver = CompositionSolver(road, basis, cfg)
    with pytest.raises(RuntimeError):
        solver.result()  # no round played yet
    while not solver.done:
        np.testing.assert_array_equal(solver.w, ref.weights[solver.iteration])
        np.testing.assert_array_equal(solver.q, ref.nature_weights[solver.iteration])
        solver.step()
        if solver.iteration == 2:  # the result so far: the history of two rounds
            part = solver.result()
            assert part.weights.shape == (3,) + ref.weights.shape[1:]
            np.testing.assert_array_equal(part.game_values, ref.game_values[:2])
    res = solver.result()
    assert solver.iteration == cfg.iterations
    for name in ("weights", "nature_weights", "game_values", "matrices"):
        np.testing.assert_array_equal(getattr(res, name), getattr(ref, name))
    np.testing.assert_array_equal(res.policy.table, ref.policy.table)
    assert [g["mw_value"] for g in res.games] == [g["mw_value"] for g in ref.games]
    with pytest.raises(RuntimeError):
        solver.step()


def test_config_validation():
    with pytest.raises(ValueError, match="values"):
        CompositionConfig(values="nope")
    with pytest.raises(ValueError, match="iterations"):
        CompositionConfig(iterations=0)


@pytest.mark.parametrize("solver", ["gmres", "fallback only"])
def test_long_run_many_on_a_periodic_lap_chain(solver, monkeypatch):
    """A policy whose lane map per lap is 0 -> 1, 1 -> 0, 2 -> 1: from the uniform start the
    lane shares alternate (1/3, 2/3, 0) and (2/3, 1/3, 0) lap after lap, so plain lap-by-lap
    iteration never settles; the long-run (Cesaro) shares are 1/2, 1/2, 0. Lane 0 is paved and
    lane 1 unpaved, so the off-paved rate is the share of steps that end in lane 1. With
    "fallback only" GMRES returns nothing and the lap iteration alone must find it (plain laps
    stop at one phase: 2/3)."""
    if solver != "gmres":
        import scipy.sparse.linalg

        monkeypatch.setattr(scipy.sparse.linalg, "gmres", lambda op, b, **kw: (0.0 * b, 1))
    road = road_of([".#.", ".#."])  # one region of D = 2 rows
    m = RoadModel.from_road(road)
    C, L, N = m.shape
    actions = np.ones((C, L, N), dtype=np.int64)  # stay
    actions[:, 0, 0], actions[:, 1, 0], actions[:, 2, 0] = 2, 0, 0  # row 0: right, left, left
    table = np.zeros((C, L, N, 3))
    np.put_along_axis(table, actions[..., None], 1.0, axis=-1)
    # row 0 ends in the swapped lane, row 1 stays: each lap is one step in each of lanes 0 / 1
    # for the two lane classes, so half the steps end in lane 1
    ref = m.long_run_rates(table)
    assert ref["off_paved"] == pytest.approx(0.5, abs=1e-9)
    np.testing.assert_allclose(ref["lane_share"], [0.5, 0.5, 0.0], atol=1e-9)
    lr = long_run_many(m, table[None])
    assert lr["off_paved"][0] == pytest.approx(0.5, abs=1e-7)
    assert lr["reward"][0] == pytest.approx(ref["reward"], abs=1e-7)
    assert lr["collisions"][0] == pytest.approx(ref["collisions"], abs=1e-7)
