"""Hedge / multiplicative weights (Freund & Schapire 1999), as used by MWAL (thesis
Algorithm 2) and by the composition stage (thesis Algorithm 3).

The update is ``W(i) <- W(i) * beta ** G(i)`` with gains ``G`` in [0, 1] (a *loss*-style
exponent: a large ``G(i)`` shrinks weight ``i``), followed by normalisation. It is computed
in log space so that thousands of iterations neither underflow nor overflow.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["COMPOSITION_STEP_SIZES", "STEP_SIZES", "hedge_beta_from_eta", "hedge_regret_bound",
           "hedge_update", "thesis_beta"]

#: Hedge's step-size rules, the one vocabulary of ``--step-size``: ``tuned`` (Hedge's
#: ``eta = sqrt(8 ln n / T)`` over the observed gain spread), ``thesis`` (:func:`thesis_beta`)
#: and ``optimistic`` (optimistic Hedge with the tuned step; MWAL only,
#: :class:`lanegame.learning.apprenticeship.MWALSolver`).
STEP_SIZES = ("tuned", "thesis", "optimistic")
#: the rules the composition's Hedge offers (thesis Algorithm 3; no optimistic variant)
COMPOSITION_STEP_SIZES = STEP_SIZES[:2]


def hedge_update(weights: np.ndarray, gains: np.ndarray, beta: float) -> np.ndarray:
    """One Hedge step: ``W(i) <- W(i) beta^G(i)``, normalised to sum to one.

    weights: (n,) non-negative (need not be normalised; zero weights stay zero).
    gains: (n,) in [0, 1] (thesis Algorithm 2 line ``G(i)``).
    beta: in (0, 1].
    Returns the new normalised weights, shape (n,).
    """
    w = np.asarray(weights, dtype=float)
    g = np.asarray(gains, dtype=float)
    if w.shape != g.shape or w.ndim != 1:
        raise ValueError(f"weights {w.shape} and gains {g.shape} must be equal 1-D shapes")
    if not 0.0 < beta <= 1.0:
        raise ValueError(f"beta must lie in (0, 1], got {beta}")
    with np.errstate(divide="ignore"):
        logw = np.log(w)
    logw = logw + g * math.log(beta)
    finite = np.isfinite(logw)
    if not finite.any():
        raise ValueError("all weights are zero")
    logw = logw - logw[finite].max()
    out = np.where(finite, np.exp(np.where(finite, logw, 0.0)), 0.0)
    return out / out.sum()


def thesis_beta(n_actions: int, T: int) -> float:
    """The thesis's (and Syed & Schapire's) step: ``beta = 1 / (1 + sqrt(2 ln n / T))``."""
    if n_actions < 1 or T < 1:
        raise ValueError("n_actions and T must be positive")
    return 1.0 / (1.0 + math.sqrt(2.0 * math.log(n_actions) / T))


def hedge_beta_from_eta(eta: float) -> float:
    """``beta = exp(-eta)`` for a learning rate ``eta`` in gain units."""
    return math.exp(-eta)


def hedge_regret_bound(n: int, T: int) -> float:
    """Average-regret bound of Hedge with :func:`thesis_beta` after ``T`` rounds and ``n``
    experts, gains in [0, 1]: ``sqrt(2 ln n / T) + ln n / T`` (Freund & Schapire 1999,
    Corollary 4; Syed & Schapire 2008, Theorem 2)."""
    if n < 1 or T < 1:
        raise ValueError("n and T must be positive")
    return math.sqrt(2.0 * math.log(n) / T) + math.log(n) / T
