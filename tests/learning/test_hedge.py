"""Hedge (learning.hedge): normalisation, log-space stability and the average-regret bound
``sqrt(2 ln n / T) + ln n / T`` of Freund & Schapire (1999) with the thesis's beta."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lanegame.learning import hedge_regret_bound, hedge_update, thesis_beta


def test_update_matches_formula_and_normalises():
    w = np.array([0.2, 0.3, 0.5])
    g = np.array([0.0, 0.5, 1.0])
    beta = 0.7
    expected = w * beta ** g
    np.testing.assert_allclose(hedge_update(w, g, beta), expected / expected.sum(), rtol=1e-14)


def test_log_space_survives_thousands_of_extreme_rounds():
    w = np.full(4, 0.25)
    for _ in range(5000):
        w = hedge_update(w, np.array([1.0, 1.0, 0.0, 1.0]), 1e-3)
    assert np.all(np.isfinite(w)) and w.sum() == pytest.approx(1.0)
    assert w[2] == pytest.approx(1.0)


def test_zero_weight_stays_zero_and_bad_beta_refused():
    w = hedge_update(np.array([0.0, 1.0]), np.array([0.0, 1.0]), 0.5)
    np.testing.assert_array_equal(w, [0.0, 1.0])
    with pytest.raises(ValueError, match="beta"):
        hedge_update(np.ones(2), np.zeros(2), 0.0)


def test_thesis_beta_and_bound_values():
    assert thesis_beta(6, 100) == pytest.approx(1 / (1 + math.sqrt(2 * math.log(6) / 100)))
    assert hedge_regret_bound(6, 100) == pytest.approx(
        math.sqrt(2 * math.log(6) / 100) + math.log(6) / 100)


def _average_regret(gain_fn, n, T):
    beta = thesis_beta(n, T)
    w = np.full(n, 1.0 / n)
    alg, total = 0.0, np.zeros(n)
    for t in range(T):
        g = gain_fn(t, w)
        alg += w @ g
        total += g
        w = hedge_update(w, g, beta)
    return (alg - total.min()) / T  # Hedge minimises the weighted G (losses)


@pytest.mark.parametrize("n,T", [(2, 200), (6, 100), (6, 1000), (20, 500)])
def test_average_regret_within_bound_random_gains(n, T):
    rng = np.random.default_rng(n * T)
    bias = rng.random(n)  # experts differ, so the best one must be found
    regret = _average_regret(lambda t, w: np.clip(bias + rng.normal(0, 0.3, n), 0, 1), n, T)
    assert regret <= hedge_regret_bound(n, T)


@pytest.mark.parametrize("n,T", [(2, 300), (6, 1000)])
def test_average_regret_within_bound_adversarial_gains(n, T):
    # the adversary gives loss 1 to the currently heaviest expert, 0 elsewhere
    def adversary(t, w):
        g = np.zeros(n)
        g[int(np.argmax(w))] = 1.0
        return g

    regret = _average_regret(adversary, n, T)
    assert regret <= hedge_regret_bound(n, T)
    assert regret > 0  # the adversary does hurt: the test can fail
