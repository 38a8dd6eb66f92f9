"""Hedge's refresh schedules (docs/model.md section 4.2): which rounds refresh the region
values under ``fixed``, ``drift`` and ``geometric``, that ``drift`` with no tolerance is the
fixed schedule exactly, that every schedule keeps the fixed schedule's last refresh (so the
final game matrices are current), and the bound on one Hedge step's movement the regret
statement rests on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lanegame.grid import car_space
from lanegame.grid.space import Policy
from lanegame.learning.composition import CompositionConfig, CompositionSolver, compose
from lanegame.learning.hedge import hedge_update
from lanegame.scenarios import Road

L, D = 3, 2


def _basis(seed: int) -> list[Policy]:
    rng = np.random.default_rng(seed)
    C = car_space(L, D).size
    out = []
    for i in range(3):
        t = rng.random((C, L, D, 3)) + 0.05
        out.append(Policy(t / t.sum(-1, keepdims=True), f"p{i}"))
    return out


ROAD = Road("tiny", np.array([[0.5, -1.0, 0.5], [0.5, 0.5, -1.0], [-1.0, 0.5, 0.5],
                              [0.5, -1.0, -1.0], [0.5, 0.5, 0.5], [-1.0, -1.0, 0.5]]), D, 0.5)


def _run(cfg: CompositionConfig) -> CompositionSolver:
    s = CompositionSolver(ROAD, _basis(0), cfg)
    while not s.done:
        s.step()
    return s


def test_fixed_refreshes_every_k_rounds():
    s = _run(CompositionConfig(iterations=95, refresh_every=10))
    assert s.refreshes == list(range(0, 95, 10))


def test_drift_without_tolerance_is_the_fixed_schedule_exactly():
    fixed = _run(CompositionConfig(iterations=60, refresh_every=5))
    drift = _run(CompositionConfig(iterations=60, refresh_every=5, refresh_schedule="drift",
                                   refresh_drift=0.0))
    assert drift.refreshes == fixed.refreshes
    a, b = fixed.result(), drift.result()
    np.testing.assert_array_equal(a.weights, b.weights)
    np.testing.assert_array_equal(a.game_values, b.game_values)


def test_drift_skips_only_where_the_weights_settled():
    cfg = CompositionConfig(iterations=200, refresh_every=5, refresh_schedule="drift",
                            refresh_drift=1e-3, refresh_max_gap=40)
    s = _run(cfg)
    ref = s.refreshes
    W = s.result().weights
    assert ref[0] == 0 and ref[-1] == 195  # the fixed schedule's first and last refresh
    assert all(t % 5 == 0 for t in ref)  # only at the fixed schedule's rounds
    assert max(np.diff(ref)) <= 40
    assert len(ref) < 40  # it skipped some
    # every skipped round of the fixed schedule had the weights within epsilon of the
    # weights last refreshed (the premise of the bound in docs/model.md section 4.2)
    last = 0
    for t in range(5, 195, 5):
        if t in ref:
            last = t
        elif t - last < 40:
            assert np.abs(W[t] - W[last]).sum(axis=1).max() <= 1e-3


def test_geometric_gaps_grow():
    s = _run(CompositionConfig(iterations=300, refresh_every=10,
                               refresh_schedule="geometric", refresh_growth=1.5))
    gaps = np.diff(s.refreshes[:-1])
    assert s.refreshes[:4] == [0, 10, 25, 48]  # gaps 10, 15, 22.5 -> 23 (rounded up)
    assert np.all(np.diff(gaps) >= 0)
    assert s.refreshes[-1] == 290


def test_one_hedge_step_moves_the_weights_by_at_most_e_eta_minus_one():
    rng = np.random.default_rng(3)
    for eta in (0.01, 0.3, 2.0):
        beta = math.exp(-eta)
        for _ in range(200):
            w = rng.dirichlet(np.ones(5))
            g = rng.random(5)
            assert np.abs(hedge_update(w, g, beta) - w).sum() <= math.expm1(eta) + 1e-12


def test_bad_schedules():
    with pytest.raises(ValueError, match="refresh_schedule"):
        CompositionConfig(refresh_schedule="sometimes")
    with pytest.raises(ValueError, match="refresh_drift"):
        CompositionConfig(refresh_drift=-1.0)
    with pytest.raises(ValueError, match="refresh_drift"):
        CompositionConfig(refresh_growth=0.5)


def test_compose_default_is_the_fixed_schedule():
    a = compose(ROAD, _basis(1), CompositionConfig(iterations=30, refresh_every=3))
    b = compose(ROAD, _basis(1), CompositionConfig(iterations=30, refresh_every=3,
                                                   refresh_schedule="fixed"))
    np.testing.assert_array_equal(a.weights, b.weights)
    assert a.extra["refreshes"] == 10
