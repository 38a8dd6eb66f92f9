"""The exact region-assignment search beside Hedge: on a road where one primitive dominates it
returns that primitive everywhere; it is never worse than any primitive driven alone or than
its start; per-row segments refine per-region ones; the optimal oracle bounds them all."""

from __future__ import annotations

import numpy as np
import pytest

from lanegame.grid import RoadModel
from lanegame.grid.space import Policy, car_space
from lanegame.learning.composition import assign_primitives, assigned_policy, long_run_many
from lanegame.learning.planning import deterministic_table, optimal_policy
from lanegame.scenarios import road_from_toml_text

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


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_never_worse_than_a_primitive_or_its_start(seed):
    road = road_from_toml_text(MIXED, "<mixed>")
    model = RoadModel.from_road(road)
    basis = _random_basis(car_space(3, 3).size, 3, seed)
    start = np.array([2, 0, 1])
    res = assign_primitives(model, basis, start=start)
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
    rows = assign_primitives(model, basis, 1, start=res.row_assignment(road.rows))
    assert rows.segment_rows == 1 and rows.assignment.shape == (9,)
    assert rows.reward >= res.reward - 1e-9
    # and the optimum of the road's own reward is the ceiling of all of them
    opt = model.long_run_rates(optimal_policy(model))["reward"]
    assert opt >= rows.reward - 1e-6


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
