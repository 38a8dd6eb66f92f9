"""Monte Carlo control (thesis Algorithm 1 with the errata fixed): true discounted returns from
the first visit, fresh Q per reward, and it finds the obvious optimum of a trivial road."""

from __future__ import annotations

import numpy as np
import pytest

from lanegame.grid import RoadModel
from lanegame.learning import MCConfig, MCResponder, Samples, best_response, mc_control, mwal
from lanegame.learning.montecarlo import discounted_returns
from lanegame.learning.planning import deterministic_table
from lanegame.pipeline.basis import GridSampler
from lanegame.scenarios import road_from_toml_text

# lane 1 paved, lane 2 unpaved, no traffic: the optimum is "be in lane 1"
OBVIOUS = ('name = "obvious"\nlanes = 2\nregion_length = 2\nspawn_probability = 0.0\n'
           'terrain = """\n.#\n.#\n"""\n')


def test_discounted_returns_known_values():
    r = np.array([[1.0], [2.0], [4.0]])
    np.testing.assert_allclose(discounted_returns(r, 0.5)[:, 0], [1 + 1 + 1, 2 + 2, 4])


def test_q_is_first_visit_return_not_next_reward():
    # one fixed episode of 4 steps in which state-action (config 0, lane 0, row 0, stay) occurs
    # at t = 0 and t = 2; rewards are feature 0 = 1, 0, 3, 5
    feats = np.zeros((4, 1, 2))
    feats[:, 0, 0] = [1.0, 0.0, 3.0, 5.0]
    fixed = Samples(config=np.zeros((4, 1), int), lane=np.array([[0], [1], [0], [1]]),
                    row=np.zeros((4, 1), int), action=np.ones((4, 1), int), features=feats)

    def sampler(table, episodes, steps, rng):
        return fixed

    gamma = 0.9
    cfg = MCConfig(episodes=1, steps=4, epsilon=0.0)
    actions, Q, counts = mc_control(sampler, np.array([1.0, 0.0]), (1, 2, 1), gamma, cfg,
                                    np.random.default_rng(0))
    G0 = 1 + gamma * 0 + gamma**2 * 3 + gamma**3 * 5
    G1 = 0 + gamma * 3 + gamma**2 * 5
    assert Q[0, 0, 0, 1] == pytest.approx(G0)  # first visit only, full return
    assert Q[0, 1, 0, 1] == pytest.approx(G1)
    assert counts[0, 0, 0, 1] == 1 and counts.sum() == 2
    # untried actions keep the optimistic initial value, so the greedy choice tries them
    assert Q[0, 0, 0, 0] == pytest.approx(1.0 / (1.0 - gamma))
    assert actions[0, 0, 0] != 1 and actions[0, 1, 0] != 1


@pytest.fixture(scope="module")
def obvious():
    road = road_from_toml_text(OBVIOUS, "<obvious>")
    return road, RoadModel.from_road(road)


def _start_value(model, actions, w):
    t = deterministic_table(np.asarray(actions, dtype=np.int8))
    V = model.evaluate(t, (t * model.reward(w)).sum(-1))
    return float((model.start * V).sum())


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_mc_control_finds_obvious_optimum(obvious, seed):
    road, model = obvious
    w = np.full(3, 1.0 / 3.0)
    optimum = float((model.start * best_response(model, w).values).sum())
    random_value = _start_value(model, np.full(model.shape, 1), w)  # "always stay"
    cfg = MCConfig(episodes=100, steps=40, epsilon=0.05)
    actions, _, _ = mc_control(GridSampler(road, model.gamma), w, model.shape, model.gamma,
                               cfg, np.random.default_rng(seed))
    # on-policy MC learns the states it reaches: lane 1 (paved) is never left to the right
    assert np.all(actions[0, 0, :] != 2)
    # and the greedy policy is optimal from the start, up to at most one wrong first move
    # from the start row in lane 2 (worth 0.5 x 1/2 of the starts = 0.25)
    gap = optimum - _start_value(model, actions, w)
    assert gap <= 0.25 + 1e-9
    assert optimum - random_value > 10.0  # the optimum is far from a bad policy


def test_mc_responder_resets_q_per_reward():
    # docs/model.md section 6, item 3: Q and the return counts start afresh for each MWAL
    # iteration's reward
    feats = np.zeros((4, 1, 2))
    feats[:, 0, 0] = [1.0, 0.0, 3.0, 5.0]
    feats[:, 0, 1] = [0.0, 5.0, 0.0, 0.0]
    fixed = Samples(config=np.zeros((4, 1), int), lane=np.array([[0], [1], [0], [1]]),
                    row=np.zeros((4, 1), int), action=np.ones((4, 1), int), features=feats)
    gamma = 0.9
    cfg = MCConfig(episodes=3, steps=4, epsilon=0.0, mu_episodes=1, mu_steps=4)
    resp = MCResponder(lambda *a: fixed, (1, 2, 1), gamma, cfg, np.random.default_rng(0))
    resp(np.array([0.0, 1.0]))
    it = resp(np.array([1.0, 0.0]))
    assert resp.last_counts.sum() == 6  # 3 episodes x 2 first visits, not 12
    assert resp.last_q[0, 0, 0, 1] == pytest.approx(1 + gamma**2 * 3 + gamma**3 * 5)
    assert resp.last_q[0, 1, 0, 1] == pytest.approx(gamma * 3 + gamma**2 * 5)
    # Monte Carlo mu: the discounted feature sums of the sampled episode
    np.testing.assert_allclose(it.mu, (gamma ** np.arange(4)) @ feats[:, 0, :])


def test_mc_mu_estimate_matches_exact(obvious):
    road, model = obvious
    cfg = MCConfig(episodes=20, steps=40, epsilon=0.05, mu_episodes=200, mu_steps=700)
    resp = MCResponder(GridSampler(road, model.gamma), model.shape, model.gamma, cfg,
                       np.random.default_rng(5))
    it = resp(np.full(3, 1.0 / 3.0))
    exact = model.feature_expectations(it.table())
    np.testing.assert_allclose(it.mu, exact, atol=3.0)


def test_mc_mwal_runs_and_approaches_exact(obvious):
    road, model = obvious
    mu_E = model.feature_expectations(deterministic_table(np.zeros(model.shape, np.int8)))
    cfg = MCConfig(episodes=30, steps=40, epsilon=0.05, mu_episodes=20, mu_steps=400)
    resp = MCResponder(GridSampler(road, model.gamma), model.shape, model.gamma, cfg,
                       np.random.default_rng(7))
    res = mwal(model, mu_E, 5, resp)
    exact = mwal(model, mu_E, 5)
    assert res.info["solver"] == "mc"
    # the always-left expert is optimal here; MC's epsilon-soft policies lose a little
    assert np.min(exact.mu - mu_E) == pytest.approx(0.0, abs=1e-8)
    assert np.min(res.mu - mu_E) > -10.0
    assert np.min(res.mu - mu_E) < np.min(exact.mu - mu_E)  # and MC is not exact
