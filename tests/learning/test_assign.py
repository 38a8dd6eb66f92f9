"""The exact region-assignment search beside Hedge (docs/model.md section 4.8): on a road where
one primitive dominates it returns that primitive everywhere; with both methods (the screened
search and the reference sweep) it is never worse than any primitive driven alone or than its
start, and no single change improves it; per-row segments refine per-region ones; the optimal
oracle bounds them all; the screen's scores are the exact changes up to the effect it leaves
out."""

from __future__ import annotations

import numpy as np
import pytest

from lanegame.grid import RoadModel
from lanegame.grid.space import Policy, car_space
from lanegame.learning.assignment import screen_changes
from lanegame.learning.composition import (
    action_blocks,
    assign_primitives,
    assigned_policy,
    long_run_many,
)
from lanegame.learning.planning import deterministic_table, optimal_policy
from lanegame.scenarios import load_road, road_from_toml_text
from lanegame.scenarios.generate import GeneratorConfig, random_road

ROAD = ('name = "lane1"\nlanes = 3\nregion_length = 3\nspawn_probability = 0.5\n'
        'terrain = """\n.##\n.##\n.##\n.##\n.##\n.##\n.##\n.##\n.##\n"""\n')
MIXED = ('name = "mixed"\nlanes = 3\nregion_length = 3\nspawn_probability = 0.5\n'
         'terrain = """\n.##\n.##\n#.#\n##.\n##.\n#.#\n...\n.#.\n#..\n"""\n')


def _constant(action: int, name: str, C: int) -> Policy:
    return Policy(deterministic_table(np.full((C, 3, 3), action, dtype=np.int8)), name)


def _random_basis(C: int, n: int, seed: int) -> list[Policy]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t = rng.dirichlet(np.full(3, 0.3), size=(C, 3, 3))
        out.append(Policy(t, f"p{i}"))
    return out


def test_dominant_primitive_is_returned():
    road = road_from_toml_text(ROAD, "<lane1>")
    model = RoadModel.from_road(road)
    C = car_space(3, 3).size
    # lane 1 is the only paved lane: keeping left beats staying and keeping right everywhere
    basis = [_constant(1, "stay", C), _constant(2, "right", C), _constant(0, "left", C)]
    res = assign_primitives(model, basis, start=np.array([1, 1, 0]))
    assert res.assignment.tolist() == [2, 2, 2]
    assert res.start == "all:2"
    alone = long_run_many(model, np.stack([model.table(p) for p in basis]))["reward"]
    assert res.reward == pytest.approx(alone.max(), abs=1e-9)
    assert res.evaluations >= 4


def _exact(model, basis, assignment, seg):
    return long_run_many(model, assigned_policy(basis, np.repeat(assignment, seg)).table[None]
                         )["reward"][0]


def _check_search(model, basis, res, start, seg):
    """The guarantee (at least every primitive alone and the start, exactly), the reported
    reward is the returned composite's exact one, and no single change improves it."""
    alone = long_run_many(model, np.stack([model.table(p) for p in basis]))["reward"]
    assert res.reward >= alone.max() - 1e-9
    assert res.reward >= _exact(model, basis, start, seg) - 1e-9
    assert _exact(model, basis, res.assignment, seg) == pytest.approx(res.reward, abs=1e-9)
    changes = []
    for s_ in range(len(res.assignment)):
        for i in range(len(basis)):
            a = res.assignment.copy()
            a[s_] = i
            changes.append(model.table(assigned_policy(basis, np.repeat(a, seg))))
    assert long_run_many(model, np.stack(changes))["reward"].max() <= res.reward + 1e-7


@pytest.mark.parametrize("method", ["screened", "sweep"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_never_worse_than_a_primitive_or_its_start(seed, method):
    road = road_from_toml_text(MIXED, "<mixed>")
    model = RoadModel.from_road(road)
    basis = _random_basis(car_space(3, 3).size, 3, seed)
    start = np.array([2, 0, 1])
    res = assign_primitives(model, basis, start=start, method=method)
    alone = long_run_many(model, np.stack([model.table(p) for p in basis]))["reward"]
    started = long_run_many(model, assigned_policy(basis, np.repeat(start, 3)).table[None])
    assert res.reward >= alone.max() - 1e-9
    assert res.reward >= started["reward"][0] - 1e-9
    # the reported reward is the exact long-run reward of the returned composite
    pol = res.policy(basis, road.rows)
    assert model.long_run_rates(pol)["reward"] == pytest.approx(res.reward, abs=1e-7)
    # no single region change improves it (a local optimum of the coordinate search)
    for r in range(3):
        for i in range(3):
            a = res.assignment.copy()
            a[r] = i
            alt = long_run_many(model, assigned_policy(basis, np.repeat(a, 3)).table[None])
            assert alt["reward"][0] <= res.reward + 1e-7
    # per-row segments, started from the region result, can only improve on it
    rows = assign_primitives(model, basis, 1, start=res.row_assignment(road.rows),
                             method=method)
    assert rows.segment_rows == 1 and rows.assignment.shape == (9,)
    assert rows.reward >= res.reward - 1e-9
    # and the optimum of the road's own reward is the ceiling of all of them
    opt = model.long_run_rates(optimal_policy(model))["reward"]
    assert opt >= rows.reward - 1e-6


@pytest.mark.parametrize("seed", [3, 4, 5, 6])
def test_screened_on_random_generated_roads(seed):
    """Generated roads, random stochastic primitives, a random start: the screened search keeps
    the guarantee and ends at a local optimum of every single change (S (n - 1) <= 16, so it
    verified them all), as the sweep does; the two end at the same reward here."""
    rng = np.random.default_rng(seed)
    cfg = GeneratorConfig(lanes=3, region_length=3, min_regions=3, max_regions=5,
                          spawn_probability=0.5)
    road = random_road(rng, cfg, f"gen{seed}")
    model = RoadModel.from_road(road)
    basis = _random_basis(car_space(3, 3).size, 4, seed)
    start = rng.integers(0, 4, road.n_regions)
    res = assign_primitives(model, basis, start=start)
    _check_search(model, basis, res, start, 3)
    ref = assign_primitives(model, basis, start=start, method="sweep")
    assert res.reward == pytest.approx(ref.reward, abs=1e-9)


def test_screened_on_a_thesis_road():
    """road2 of the thesis with the basis roads' experts as primitives: the guarantee, the
    local optimum, and the sweep's assignment."""
    from lanegame.grid import expert_policy
    from lanegame.scenarios import load_suite

    road = load_road("road2")
    model = RoadModel.from_road(road)
    basis = [expert_policy(load_road(b).terrain, road.region_length, name=b)
             for b in load_suite("thesis").basis[:4]]
    start = np.zeros(road.n_regions, dtype=np.int64)
    res = assign_primitives(model, basis, start=start)
    _check_search(model, basis, res, start, road.region_length)
    ref = assign_primitives(model, basis, start=start, method="sweep")
    assert res.assignment.tolist() == ref.assignment.tolist()


def test_screen_scores_are_the_exact_changes_up_to_the_wrap():
    """The screen's score of a change is the exact change of the long-run reward except for
    the change of the segment's entry distribution (the switch carried once round the road):
    zero for the current primitive, and on a long road (the wrap-around damped over many
    regions) close to the exact change of every single switch, with the same best switch."""
    rng = np.random.default_rng(11)
    cfg = GeneratorConfig(lanes=3, region_length=3, min_regions=8, max_regions=8,
                          spawn_probability=0.5)
    road = random_road(rng, cfg, "long")
    model = RoadModel.from_road(road)
    basis = _random_basis(car_space(3, 3).size, 3, 7)
    blocks = np.stack([action_blocks(p.table, 2) for p in basis])
    a = rng.integers(0, 3, road.n_regions)
    score = screen_changes(model, blocks, 3, a)
    base = _exact(model, basis, a, 3)
    exact = np.empty_like(score)
    for s_ in range(road.n_regions):
        for i in range(3):
            b = a.copy()
            b[s_] = i
            exact[s_, i] = _exact(model, basis, b, 3) - base
    assert np.abs(score[np.arange(road.n_regions), a]).max() < 1e-9
    scale = np.abs(exact).max()
    assert scale > 1e-3  # the switches matter
    assert np.abs(score - exact).max() <= 0.02 * scale
    assert np.unravel_index(score.argmax(), score.shape) == np.unravel_index(
        exact.argmax(), exact.shape)


def test_bad_arguments():
    road = road_from_toml_text(MIXED, "<mixed>")
    model = RoadModel.from_road(road)
    basis = _random_basis(car_space(3, 3).size, 2, 0)
    with pytest.raises(ValueError, match="divide"):
        assign_primitives(model, basis, 2)
    with pytest.raises(ValueError, match="start"):
        assign_primitives(model, basis, start=np.array([0, 5, 0]))
    with pytest.raises(ValueError, match="empty"):
        assign_primitives(model, [])
    with pytest.raises(ValueError, match="method"):
        assign_primitives(model, basis, method="anneal")
