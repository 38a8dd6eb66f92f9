"""State-level composites (docs/model.md section 4.9): generalised policy improvement over the
primitives and the region composites, and the gate over the primitives' own actions.

The guarantees, checked state by state on tiny roads and on random generated roads with
random stochastic primitives: V^gpi >= every library member's value, V^gated >= every
primitive's and the region composites' value, the gate acts only as some primitive acts, no
primitive improves the gate at convergence; with the optimum in the basis both reach it; ties
go to the member the region composition prefers, deterministically. Every guarantee is
checked in the reward actually optimised: the default collision weight, and weight 1 (the
equal-weights reward, whose results are today's to the bit)."""

from __future__ import annotations

import numpy as np
import pytest

from lanegame.grid import RoadModel
from lanegame.grid.space import Policy, car_space
from lanegame.learning.assignment import assign_primitives, assigned_policy
from lanegame.learning.planning import (
    COLLISION_BUDGET,
    COLLISION_WEIGHT,
    criterion_weights,
    long_run_collisions,
    optimal_policy,
    safe_optimal_policy,
    weight_ladder,
)
from lanegame.learning.state_composition import (
    StateCompositionConfig,
    evaluate_many,
    gate_occupancy,
    gate_shares,
    region_preference,
    state_compositions,
)
from lanegame.scenarios import road_from_toml_text
from lanegame.scenarios.generate import GeneratorConfig, random_road

MIXED = ('name = "mixed"\nlanes = 3\nregion_length = 3\nspawn_probability = 0.5\n'
         'terrain = """\n.##\n.##\n#.#\n##.\n##.\n#.#\n...\n.#.\n#..\n"""\n')
TOL = 1e-9
#: The GPI actions, the gate and the oracle's actions on MIXED (seed 0) under the
#: equal-weights reward, recorded from the code before the collision weight existed.
PINNED_WEIGHT_ONE = "225421001347f7e9ee40a69f20cb47617d0750a8aa32b3818b72189e6c2dcee5"


def _random_basis(C: int, L: int, D: int, n: int, rng: np.random.Generator) -> list[Policy]:
    return [Policy(rng.dirichlet(np.full(3, 0.3), size=(C, L, D)), f"p{i}") for i in range(n)]


def _values(model: RoadModel, policy, w: float = 1.0) -> np.ndarray:
    """Exact discounted values (C, L, N) under the reward with collision weight ``w``."""
    R = model.reward(criterion_weights(model.n_features, w))
    t = model.table(policy)
    return model.evaluate(t, (t * R).sum(-1))


#: (collision weight, budget): the equal-weights reward, and the default criterion (the
#: weight doubled while a composite collides more than the budget)
WEIGHTS = [(1.0, None), (COLLISION_WEIGHT, COLLISION_BUDGET)]


def _compose(road, basis, rng, w: float = COLLISION_WEIGHT, budget=None):
    """The region composites as the pipeline builds them: the exact assignment and a
    purified composite (here: each region's primitive of random Hedge weights)."""
    model = RoadModel.from_road(road)
    N, R = road.rows, road.n_regions
    hw = rng.dirichlet(np.ones(len(basis)), size=R)
    purified = hw.argmax(axis=1)
    a = assign_primitives(model, basis, start=purified)
    comps = {"composite-assigned": a.row_assignment(N),
             "composite-purified": np.repeat(purified, road.region_length)}
    res = state_compositions(model, basis, comps, region_preference(hw, a.assignment),
                             StateCompositionConfig(collision_weight=w, collision_budget=budget))
    return model, comps, res


def _check_guarantees(model, basis, comps, res, budget=None):
    """The guarantees of docs/model.md section 4.9, state by state, each composite in the
    reward it optimised (its collision weight); with a budget, each composite's weight is the
    first of the ladder whose composite meets it (or the ladder's last)."""
    coll = long_run_collisions(model, np.stack([res.gpi.table, res.gated.table]))
    for key, c in zip(("composite-gpi", "composite-gated"), coll, strict=True):
        assert res.collision_rates[key] == pytest.approx(c, abs=1e-12)
        w = res.collision_weights[key]
        if budget is not None:
            ladder = weight_ladder(COLLISION_WEIGHT, budget)
            assert w in ladder and (c <= budget or w == ladder[-1])
        _check_one(model, basis, comps, res, key, w)


def _check_one(model, basis, comps, res, key, w):
    """One composite's guarantees in the reward with collision weight ``w``."""
    prim_V = np.stack([_values(model, p, w) for p in basis], axis=-1)
    comp_V = np.stack([_values(model, assigned_policy(basis, a), w) for a in comps.values()],
                      axis=-1)
    pol = res.gpi if key == "composite-gpi" else res.gated
    V = _values(model, pol, w)
    # every state: never worse than any primitive, nor than the assigned (or purified)
    # composite, in the discounted criterion of the reward it optimised
    assert (V - prim_V.max(axis=-1)).min() >= -TOL
    assert (V[..., None] - comp_V).min() >= -TOL
    # the reported guarantee is the measured one
    assert res.guarantee[key] >= -TOL
    R = model.reward(criterion_weights(model.n_features, w))
    prim = np.stack([model.table(p) for p in basis])
    if key == "composite-gated":
        # the gate acts exactly as the primitive it names, so never outside their supports
        named = np.take_along_axis(prim, res.gate[None, ..., None], axis=0)[0]
        np.testing.assert_allclose(res.gated.table, named, rtol=0, atol=1e-15)  # renormalised
        support = (prim > 0).any(axis=0)
        assert not np.any((res.gated.table > 0) & ~support)
        # at convergence no primitive, followed for one step, improves on the gate anywhere
        G = np.einsum("iclna,clna->clni", prim, model.q_values(V, R))
        assert (G.max(axis=-1) - V).max() <= 1e-8
        return
    # GPI is deterministic and greedy with respect to the best library member's Q
    assert set(np.unique(res.gpi.table)) <= {0.0, 1.0}
    lib_V = np.concatenate([comp_V, prim_V], axis=-1)
    Qmax = np.max([model.q_values(np.ascontiguousarray(lib_V[..., j]), R)
                   for j in range(lib_V.shape[-1])], axis=0)
    chosen = (res.gpi.table * Qmax).sum(-1)
    np.testing.assert_allclose(chosen, Qmax.max(-1), atol=1e-9)


@pytest.mark.parametrize("w,budget", WEIGHTS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_guarantees_on_a_tiny_road(seed, w, budget):
    road = road_from_toml_text(MIXED, "<mixed>")
    rng = np.random.default_rng(seed)
    basis = _random_basis(car_space(3, 3).size, 3, 3, 3, rng)
    model, comps, res = _compose(road, basis, rng, w, budget)
    _check_guarantees(model, basis, comps, res, budget)
    assert res.members == ["composite-assigned", "composite-purified", "p0", "p1", "p2"]
    assert res.iterations >= 1 and res.evaluations >= 5 + 2 + res.iterations - 1
    if res.weights_tried == 1:  # one composition: the library, GPI, switching, the gate
        assert res.evaluations == 5 + 2 + res.iterations - 1


@pytest.mark.parametrize("w,budget", WEIGHTS)
@pytest.mark.parametrize("seed", [3, 4])
def test_guarantees_on_random_generated_roads(seed, w, budget):
    rng = np.random.default_rng(seed)
    cfg = GeneratorConfig(lanes=3, region_length=3, min_regions=3, max_regions=5,
                          min_width=1.0, max_width=2.0)
    road = random_road(rng, cfg, f"gen{seed}")
    basis = _random_basis(car_space(3, 3).size, 3, 3, 4, rng)
    model, comps, res = _compose(road, basis, rng, w, budget)
    _check_guarantees(model, basis, comps, res, budget)


@pytest.mark.parametrize("w", [1.0, COLLISION_WEIGHT])
def test_the_optimum_in_the_basis_is_reached(w):
    """A known answer: with the road's optimal policy (for the same criterion) among the
    primitives, GPI and the gate both have the optimal values in every state."""
    road = road_from_toml_text(MIXED, "<mixed>")
    model = RoadModel.from_road(road)
    rng = np.random.default_rng(5)
    opt = optimal_policy(model, collision_weight=w)
    basis = [*_random_basis(car_space(3, 3).size, 3, 3, 2, rng),
             Policy(opt.table, "opt")]  # period N: a road policy is a valid primitive here
    comps = {"composite-assigned": np.zeros(road.rows, dtype=np.int64)}
    res = state_compositions(model, basis, comps, np.tile(np.arange(3), (3, 1)),
                             StateCompositionConfig(collision_weight=w, collision_budget=None))
    V_opt = _values(model, opt, w)
    np.testing.assert_allclose(_values(model, res.gpi, w), V_opt, atol=1e-8)
    np.testing.assert_allclose(_values(model, res.gated, w), V_opt, atol=1e-8)


#: A road with a known tie: lane 2 is off-paved in rows 1-2, and a car ahead in lane 1 can be
#: met (-1 + 0.5 paved) or dodged onto gravel (+0.5 - 1): the equal-weights reward prices both
#: at -0.5, and its optimum (policy iteration's tie-break) keeps the collision.
TIE = ('name = "tie"\nlanes = 2\nregion_length = 3\nspawn_probability = 0.5\n'
       'terrain = """\n.#\n.#\n..\n"""\n')


def test_the_default_oracle_drops_the_collisions_a_tie_allowed():
    """On the tie road the equal-weights oracle collides once every six steps; the default
    criterion's oracle never collides, and it is as good in the equal-weights reward in
    every state (discounted) and in the long run: the collisions bought nothing."""
    model = RoadModel.from_road(road_from_toml_text(TIE, "<tie>"))
    old = optimal_policy(model, collision_weight=1.0)
    new = safe_optimal_policy(model)  # the default criterion
    assert new.meta["collision_weight"] == COLLISION_WEIGHT  # met the budget at once
    r_old, r_new = model.long_run_rates(old), model.long_run_rates(new)
    assert r_old["collisions"] == pytest.approx(1 / 6, abs=1e-9)
    assert r_new["collisions"] <= 1e-12
    assert r_new["reward"] == pytest.approx(r_old["reward"], abs=1e-9)
    np.testing.assert_allclose(_values(model, new), _values(model, old), atol=1e-9)
    # and the default oracle is optimal for its own criterion: no action improves anywhere
    R = model.reward(criterion_weights(model.n_features, COLLISION_WEIGHT))
    V = _values(model, new, COLLISION_WEIGHT)
    assert (model.q_values(V, R).max(-1) - V).max() <= 1e-8


def test_weight_one_is_the_equal_weights_reward_to_the_bit():
    """Collision weight 1 reproduces the composites and the oracle of the equal-weights
    reward: the weights are exactly ones, and on the tiny road the GPI actions, the gate and
    the oracle are the ones the equal-weights criterion gave before the weight existed
    (SHA-256 of the int8 arrays, recorded from that code)."""
    import hashlib

    assert np.array_equal(criterion_weights(4, 1.0), np.ones(4))
    road = road_from_toml_text(MIXED, "<mixed>")
    rng = np.random.default_rng(0)
    basis = _random_basis(car_space(3, 3).size, 3, 3, 3, rng)
    model, _, res = _compose(road, basis, rng, 1.0, None)
    opt = optimal_policy(model, collision_weight=1.0)
    h = hashlib.sha256()
    for arr in (res.gpi.table.argmax(-1), res.gate, opt.table.argmax(-1)):
        h.update(np.ascontiguousarray(arr, dtype=np.int8).tobytes())
    assert h.hexdigest() == PINNED_WEIGHT_ONE
    np.testing.assert_array_equal(opt.table, optimal_policy(model, np.ones(4)).table)


def test_ties_go_to_the_preferred_member_deterministically():
    """Two primitives that act identically: the gate names the one the region composition
    prefers (region by region), GPI follows the preferred region composite; two runs agree
    bit for bit."""
    road = road_from_toml_text(MIXED, "<mixed>")
    model = RoadModel.from_road(road)
    rng = np.random.default_rng(6)
    (a,) = _random_basis(car_space(3, 3).size, 3, 3, 1, rng)
    basis = [a, Policy(a.table, "copy")]
    # region 1 and 3 prefer the copy (index 1), region 2 the original
    pref = np.array([[1, 0], [0, 1], [1, 0]])
    comps = {"composite-assigned": np.zeros(road.rows, dtype=np.int64),
             "composite-purified": np.ones(road.rows, dtype=np.int64)}
    res = state_compositions(model, basis, comps, pref)
    want = np.repeat(np.array([1, 0, 1]), 3)
    assert np.array_equal(res.gate, np.broadcast_to(want, res.gate.shape))
    assert np.all(res.gpi_member == 0)  # every member ties: the assigned composite leads
    # identical to each other's and to the primitive's values
    np.testing.assert_allclose(_values(model, res.gated), _values(model, a), atol=1e-9)
    again = state_compositions(model, basis, comps, pref)
    np.testing.assert_array_equal(again.gpi.table, res.gpi.table)
    np.testing.assert_array_equal(again.gated.table, res.gated.table)
    np.testing.assert_array_equal(again.gate, res.gate)


def test_region_preference_order():
    w = np.array([[0.2, 0.5, 0.3], [0.6, 0.1, 0.3]])
    assert region_preference(w).tolist() == [[2, 0, 1], [0, 2, 1]]
    # the assignment's primitive comes first, then the weights
    assert region_preference(w, np.array([2, 1])).tolist() == [[2, 1, 0], [1, 0, 2]]


def test_evaluate_many_matches_one_at_a_time():
    road = road_from_toml_text(MIXED, "<mixed>")
    model = RoadModel.from_road(road)
    basis = _random_basis(car_space(3, 3).size, 3, 3, 3, np.random.default_rng(7))
    R = model.reward(np.ones(model.n_features))
    V = evaluate_many(model, np.stack([model.table(p) for p in basis]), R, 1e-12)
    for i, p in enumerate(basis):
        np.testing.assert_allclose(V[..., i], _values(model, p), atol=1e-9)


def test_gate_shares_sum_to_one_per_region():
    road = road_from_toml_text(MIXED, "<mixed>")
    rng = np.random.default_rng(8)
    basis = _random_basis(car_space(3, 3).size, 3, 3, 3, rng)
    model, _, res = _compose(road, basis, rng)
    occ = gate_occupancy(model, res.gate, res.gated.table, len(basis))
    assert occ.shape == (road.rows, 3, 3)
    # the split occupancy is the composite's long-run distribution over the cells
    np.testing.assert_allclose(occ.sum(axis=-1),
                               model.stationary_distribution(res.gated).sum(axis=0).T,
                               atol=1e-12)
    rows = gate_shares(model, res.gate, occ, [p.name for p in basis])
    for r in (1, 2, 3):
        mine = [x for x in rows if x["region"] == r]
        assert sum(x["state_share"] for x in mine) == pytest.approx(1.0)
        assert sum(x["occupancy_share"] for x in mine) == pytest.approx(1.0)


def test_bad_arguments():
    road = road_from_toml_text(MIXED, "<mixed>")
    model = RoadModel.from_road(road)
    basis = _random_basis(car_space(3, 3).size, 3, 3, 2, np.random.default_rng(9))
    with pytest.raises(ValueError, match="preference must have shape"):
        state_compositions(model, basis, {}, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="indices into the basis"):
        state_compositions(model, basis, {"x": np.full(9, 5)}, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="empty"):
        state_compositions(model, [], {}, np.zeros((3, 0)))
    with pytest.raises(ValueError, match="max_iterations"):
        StateCompositionConfig(max_iterations=0)
    for bad in (0.5, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="collision_weight"):
            StateCompositionConfig(collision_weight=bad)
    with pytest.raises(ValueError, match="collision_budget"):
        StateCompositionConfig(collision_budget=-1e-4)


def test_the_budget_doubles_the_weight_until_it_is_met():
    """The ladder, and the oracle's search: it stops at the first weight that meets the
    budget, and without a budget it solves the weight alone."""
    assert weight_ladder(4.0, 0.0002) == [4.0, 8.0, 16.0, 32.0, 64.0]
    assert weight_ladder(4.0, None) == [4.0]
    assert weight_ladder(3.0, 0.0, max_weight=20.0) == [3.0, 6.0, 12.0]
    # from weight 1 on MIXED: the first weight whose oracle never collides, found by brute
    # force over the ladder
    model = RoadModel.from_road(road_from_toml_text(MIXED, "<mixed>"))
    ladder = weight_ladder(1.0, 0.0)
    rates = [float(long_run_collisions(model, optimal_policy(model, collision_weight=w)
                                       .table[None])[0]) for w in ladder]
    k = next(i for i, c in enumerate(rates) if c <= 0.0)
    assert k >= 1 and rates[0] > 0.01  # weight 1 collides: the search must move
    pol = safe_optimal_policy(model, 1.0, 0.0)
    assert pol.meta["collision_weight"] == ladder[k] and pol.meta["weights_tried"] == k + 1
    assert pol.meta["collision_rate"] == pytest.approx(rates[k], abs=1e-12)
    np.testing.assert_array_equal(pol.table,
                                  optimal_policy(model, collision_weight=ladder[k]).table)
    once = safe_optimal_policy(model, 4.0, None)
    assert once.meta["weights_tried"] == 1 and once.meta["collision_weight"] == 4.0
