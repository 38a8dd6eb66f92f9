"""Exact summaries written by ``lanegame compose``: per-region lane usage and collisions, and
the table of rates under nature's traffic processes, against the road model's own long-run
rates (known answers: the regions' shares average to the road's, and the thesis's traffic
process reproduces the road's rates)."""

from __future__ import annotations

import numpy as np
import pytest

from lanegame.grid import RoadModel, expert_policy, uniform_policy
from lanegame.grid.space import car_space
from lanegame.pipeline.compose import region_usage, worst_case_table, worst_cases
from lanegame.scenarios import load_road


@pytest.fixture(scope="module")
def road6():
    road = load_road("road6")
    model = RoadModel.from_road(road)
    expert = expert_policy(road.terrain, road.region_length)
    rand = uniform_policy(road.lanes, road.region_length,
                          car_space(road.lanes, road.region_length).size)
    return road, model, expert, rand


def test_region_usage_averages_to_the_road(road6):
    road, model, expert, rand = road6
    for pol in (expert, rand):
        lanes, coll = region_usage(model, model.table(pol))
        assert lanes.shape == (road.n_regions, road.lanes) and coll.shape == (road.n_regions,)
        np.testing.assert_allclose(lanes.sum(axis=1), 1.0, atol=1e-12)
        ref = model.long_run_rates(pol)
        # every region holds the same number of rows, so the road's shares are the mean
        np.testing.assert_allclose(lanes.mean(axis=0), ref["lane_share"], atol=1e-9)
        assert coll.mean() == pytest.approx(ref["collisions"], abs=1e-9)
    # the uniform random policy collides in every region; the expert in none
    assert (region_usage(model, model.table(rand))[1] > 0.05).all()
    assert region_usage(model, model.table(expert))[1].max() < 1e-9


def test_worst_case_table_includes_the_thesis_traffic(road6):
    road, model, expert, rand = road6
    table = worst_case_table(road, [expert, rand], ["expert", "random"])
    assert len(table) == 2 * 12
    # lane weights are written as text ("0.200 0.200 ...")
    uniform = table.lane_weights.map(
        lambda w: np.allclose(np.array(w.split(), dtype=float), 1.0 / road.lanes))
    base = table[(table.spawn_probability == road.spawn_probability) & uniform]
    assert sorted(base.policy) == ["expert", "random"]
    for name, pol in (("expert", expert), ("random", rand)):
        ref = model.long_run_rates(pol)
        row = base[base.policy == name].iloc[0]
        assert row.reward_per_step == pytest.approx(ref["reward"], abs=1e-7)
        assert row.off_paved_rate == pytest.approx(ref["off_paved"], abs=1e-7)
        assert row.collision_rate == pytest.approx(ref["collisions"], abs=1e-7)
    worst = worst_cases(table)
    assert list(worst.policy) == ["expert", "random"]
    for name in ("expert", "random"):
        assert worst[worst.policy == name].reward_per_step.iloc[0] == pytest.approx(
            table[table.policy == name].reward_per_step.min())
