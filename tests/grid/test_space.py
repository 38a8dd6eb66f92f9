"""State encoding (thesis 4.2.1, docs/model.md sections 1.3 and 1.5): reachable car
configurations, their index, the feature vocabulary and policy tables."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lanegame.evaluation.files import write_policy
from lanegame.grid.model import RoadModel
from lanegame.grid.space import (
    Policy,
    car_space,
    collision_value,
    feature_names,
    mix_policies,
    next_lane_map,
    step_reward,
    uniform_policy,
)
from lanegame.scenarios import load_road


def brute_force_configs(lanes: int, depth: int) -> set[tuple[int, ...]]:
    """All (D+1)^L vectors whose non-zero entries are distinct (one car per row at most)."""
    out = set()
    for c in itertools.product(range(depth + 1), repeat=lanes):
        nonzero = [x for x in c if x]
        if len(nonzero) == len(set(nonzero)):
            out.add(c)
    return out


def test_thesis_sizes():
    space = car_space(5, 5)
    assert space.size == 1546
    assert space.configs.shape == (1546, 5)
    # 5 lanes x 5 rows x 1,546 configurations per 5x5 region
    assert RoadModel.from_road(load_road("R1")).n_states == 38_650
    assert space.size * 5 * 5 == 38_650


@pytest.mark.parametrize("lanes,depth", [(2, 2), (2, 3), (3, 2), (3, 3), (4, 3), (3, 5), (5, 5)])
def test_configs_match_brute_force(lanes, depth):
    space = car_space(lanes, depth)
    got = {tuple(int(x) for x in row) for row in space.configs}
    assert len(got) == space.size  # no duplicates
    assert got == brute_force_configs(lanes, depth)


def test_index_round_trips_and_empty():
    space = car_space(5, 5)
    idx = space.index(space.configs)
    np.testing.assert_array_equal(idx, np.arange(space.size))
    assert space.configs[space.empty].tolist() == [0] * 5
    # batched shapes: (..., L) -> (...)
    rng = np.random.default_rng(0)
    pick = rng.integers(0, space.size, size=(4, 7))
    np.testing.assert_array_equal(space.index(space.configs[pick]), pick)


@pytest.mark.parametrize("cars", [[1, 1, 0, 0, 0], [0, 3, 0, 3, 0], [5, 0, 5, 5, 0]])
def test_unreachable_config_raises(cars):
    space = car_space(5, 5)
    with pytest.raises(ValueError, match="unreachable"):
        space.index(np.array(cars))
    with pytest.raises(ValueError, match="unreachable"):
        space.index(np.array([[0, 0, 0, 0, 0], cars]))


def test_feature_names_and_lane_map():
    assert feature_names(3) == ("lane_1", "lane_2", "lane_3", "no_collision")
    nl = next_lane_map(3)
    # left, stay, right with clamping at the edge lanes
    np.testing.assert_array_equal(nl, [[0, 0, 1], [0, 1, 2], [1, 2, 2]])


def test_policy_validation_and_rows(tmp_path):
    C = car_space(3, 2).size
    pol = uniform_policy(3, 2, C)
    assert pol.table.shape == (C, 3, 2, 3) and pol.period == 2
    assert np.allclose(pol.table, 1 / 3)
    assert pol.on_rows(6).shape == (C, 3, 6, 3)
    with pytest.raises(ValueError, match="divide"):
        pol.on_rows(5)
    bad = np.full((C, 3, 2, 3), 0.5)
    with pytest.raises(ValueError, match="probability"):
        Policy(bad)
    with pytest.raises(ValueError, match="shape"):
        Policy(np.ones((C, 3, 2)))
    path = tmp_path / "p.npz"
    write_policy(pol, path, note="x")
    back = Policy.load(path)
    np.testing.assert_array_equal(back.table, pol.table)
    assert back.name == "random" and back.meta["note"] == "x"


def test_mix_policies_per_region():
    C = car_space(3, 2).size
    left = np.zeros((C, 3, 2, 3))
    left[..., 0] = 1
    right = np.zeros((C, 3, 2, 3))
    right[..., 2] = 1
    a, b = Policy(left, "left"), Policy(right, "right")
    mixed = mix_policies([a, b], np.array([[1.0, 0.0], [0.25, 0.75]]), rows=4)
    t = mixed.table
    assert t.shape == (C, 3, 4, 3)
    np.testing.assert_allclose(t[:, :, :2], left)           # region 1: all "left"
    np.testing.assert_allclose(t[:, :, 2:, 0], 0.25)        # region 2: the mixture
    np.testing.assert_allclose(t[:, :, 2:, 2], 0.75)
    whole = mix_policies([a, b], np.array([0.5, 0.5]), rows=2)
    np.testing.assert_allclose(whole.table[..., 1], 0.0)
    np.testing.assert_allclose(whole.table[..., 0], 0.5)


def test_collision_value_and_step_reward():
    """The no_collision feature is -1 on a collision and +0.5 otherwise; the reward of a step
    is the terrain value plus it (docs/model.md section 5.1), elementwise and broadcast."""
    coll = np.array([[True, False], [False, False]])
    np.testing.assert_array_equal(collision_value(coll), [[-1.0, 0.5], [0.5, 0.5]])
    terrain = np.array([0.5, -1.0])
    np.testing.assert_array_equal(step_reward(terrain, coll), [[-0.5, -0.5], [1.0, -0.5]])
    assert step_reward(np.float32(0.5), True) == -0.5
