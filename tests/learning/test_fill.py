"""The fill of the states a learned mixture never reaches on its basis road: those states act
as the learner's own iterates mixed with their weights (MWAL's best responses, LPAL's columns,
projection's iterates), the basis road's feature expectations stay exactly the mixture's,
and a filled state is uniform only where the iterates themselves split evenly."""

from __future__ import annotations

import numpy as np
import pytest

from lanegame.grid import RoadModel, expert_policy
from lanegame.learning import filled_share, lpal, mwal, projection, stationary_table
from lanegame.scenarios import load_road


@pytest.fixture(scope="module")
def r3():
    # R3 (two paved lanes split by an island): its learned mixtures leave about a fifth of
    # the states unreached, so there is something to fill
    road = load_road("R3")
    model = RoadModel.from_road(road)
    expert = expert_policy(road.terrain, road.region_length)
    return model, model.feature_expectations(expert)


def _occupancy_measure(model, tables, weights):
    x = np.zeros(model.shape + (3,))
    for w, t in zip(weights, tables, strict=True):
        x += w * model.occupancy(t)[..., None] * t
    return x


def _check_fill(model, policy, tables, weights):
    x = _occupancy_measure(model, tables, weights)
    unreached = x.sum(axis=-1) <= 0
    assert unreached.mean() == pytest.approx(policy.meta["filled_share"])
    assert unreached.any(), "nothing to fill: the test needs a road with unreached states"
    mean = sum(w * t for w, t in zip(weights, tables, strict=True)) / np.sum(weights)
    filled = policy.table[unreached]
    np.testing.assert_allclose(filled, mean[unreached], atol=1e-12)
    # uniform only where the iterates split evenly over the three actions
    uniform = np.all(np.abs(filled - 1.0 / 3.0) < 1e-12, axis=-1)
    assert np.all(np.abs(mean[unreached][uniform] - 1.0 / 3.0) < 1e-12)
    assert not uniform.all()
    return unreached


def test_mwal_fill_keeps_feature_expectations(r3):
    model, mu_E = r3
    res = mwal(model, mu_E, 30, step_size="tuned")
    tables = [res.mixture.table(i) for i in range(len(res.mixture))]
    _check_fill(model, res.policy, tables, res.mixture.weights)
    # the exact guarantee: the stationary policy has the mixture's feature expectations
    np.testing.assert_allclose(model.feature_expectations(res.policy),
                               res.mixture.feature_expectations(model), atol=1e-8)


def test_projection_fill_keeps_feature_expectations():
    # projection's iterates answer weights of either sign and reach almost every state; on
    # R2 a few remain
    road = load_road("R2")
    model = RoadModel.from_road(road)
    mu_E = model.feature_expectations(expert_policy(road.terrain, road.region_length))
    res = projection(model, mu_E, 15)
    tables = [res.mixture.table(i) for i in range(len(res.mixture))]
    _check_fill(model, res.policy, tables, res.mixture.weights)
    np.testing.assert_allclose(model.feature_expectations(res.policy),
                               res.mixture.feature_expectations(model), atol=1e-8)


def test_lpal_fill_keeps_feature_expectations(r3):
    model, mu_E = r3
    res = lpal(model, mu_E)
    x = res.x
    unreached = x.sum(axis=-1) <= 0
    assert unreached.any()
    assert res.policy.meta["filled_share"] == pytest.approx(unreached.mean())
    # filled states are a mixture of deterministic columns: not the uniform table everywhere
    filled = res.policy.table[unreached]
    assert not np.allclose(filled, 1.0 / 3.0)
    np.testing.assert_allclose(model.feature_expectations(res.policy), res.mu, atol=1e-8)


def test_stationary_table_fallback_and_share():
    x = np.zeros((1, 1, 3, 3))
    x[0, 0, 0] = [2.0, 1.0, 1.0]
    fb = np.zeros_like(x)
    fb[..., 2] = 1.0
    t = stationary_table(x, fb)
    np.testing.assert_allclose(t[0, 0, 0], [0.5, 0.25, 0.25])
    np.testing.assert_allclose(t[0, 0, 1:], [[0, 0, 1], [0, 0, 1]])
    np.testing.assert_allclose(stationary_table(x)[0, 0, 1], 1.0 / 3.0)
    assert filled_share(x) == pytest.approx(2.0 / 3.0)
    with pytest.raises(ValueError, match="shape"):
        stationary_table(x, fb[..., :2])
