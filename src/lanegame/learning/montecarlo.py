"""Monte Carlo best responses: thesis Algorithm 1 (epsilon-soft on-policy first-visit Monte
Carlo control, Sutton & Barto 1998, 5.4) done as the text says, not as Appendix A's ``MC_RL``
does it (docs/model.md section 6, items 1-3):

1. ``Q(s, a)`` averages the *return* following the first occurrence of ``(s, a)`` in an
   episode, ``G_t = sum_{u >= t} gamma^(u-t) r_u``, not the next immediate reward;
2. states are recorded as the agent saw them when it acted (the sampler's ``config``,
   ``lane`` and ``row`` are the decision's observation), so Q is learned on the right states;
3. ``Q`` and the return counts start afresh for each MWAL iteration's reward.

The learner never sees a simulator: it calls a :class:`Sampler`, which the evaluation layer
adapts from :func:`lanegame.grid.simulator.simulate` (or a highway-env/SUMO backend).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..grid.space import N_ACTIONS
from .apprenticeship import Iterate
from .planning import deterministic_table

__all__ = ["MCConfig", "MCResponder", "Sampler", "Samples", "mc_control"]


@dataclass(frozen=True)
class Samples:
    """Episodes driven by a sampler; every array has shape (steps, episodes) except
    ``features`` (steps, episodes, k). ``config`` the car-configuration index, ``lane`` the
    lane the decision was taken in (0-based), ``row`` the terrain row (taken modulo the
    policy's period), ``action`` 0/1/2; ``features`` phi of each step's outcome."""

    config: np.ndarray
    lane: np.ndarray
    row: np.ndarray
    action: np.ndarray
    features: np.ndarray


class Sampler(Protocol):
    """``sample(table (C, L, R, 3), episodes, steps, rng) -> Samples``: drive ``episodes``
    episodes of ``steps`` steps with the policy table from the road's start distribution."""

    def __call__(self, table: np.ndarray, episodes: int, steps: int,
                 rng: np.random.Generator) -> Samples: ...


@dataclass(frozen=True)
class MCConfig:
    """Monte Carlo best-response settings (thesis: 100 episodes, epsilon 0.01).

    episodes: episodes of Monte Carlo control per MWAL iteration [episodes]
    steps: length of each control episode [steps] (thesis 100)
    epsilon: exploration of the epsilon-soft policy (thesis 0.01)
    batch: episodes driven with one policy before each improvement (1 = Algorithm 1)
    mu_episodes: episodes to estimate the best response's mu [episodes]
    mu_steps: their length [steps] (2,500: the truncated discounted tail is below 1e-9)
    """

    episodes: int = 100
    steps: int = 100
    epsilon: float = 0.01
    batch: int = 1
    mu_episodes: int = 100
    mu_steps: int = 2500

    def __post_init__(self):
        for name in ("episodes", "steps", "batch", "mu_episodes", "mu_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be positive")
        if not 0.0 <= self.epsilon <= 1.0:
            raise ValueError("epsilon must lie in [0, 1]")


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """``G[t] = sum_{u >= t} gamma^(u - t) r[u]`` along axis 0; shape of ``rewards``."""
    G = np.empty_like(rewards, dtype=np.float64)
    acc = np.zeros(rewards.shape[1:])
    for t in range(rewards.shape[0] - 1, -1, -1):
        acc = rewards[t] + gamma * acc
        G[t] = acc
    return G


def mc_control(sampler: Sampler, weights: np.ndarray, shape: tuple[int, int, int],
               gamma: float, config: MCConfig, rng: np.random.Generator
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Epsilon-soft on-policy first-visit Monte Carlo control (thesis Algorithm 1) for the
    reward ``r = weights . phi``, from scratch (fresh Q and counts: docs/model.md section 6,
    item 3).

    ``shape`` (C, L, R): the policy's states (R rows, the period). Starts from a uniformly
    random deterministic policy (made epsilon-soft); after every ``config.batch`` episodes,
    Q(s, a) is the mean first-visit return and each visited state turns greedy (ties broken at
    random). Algorithm 1's "Q arbitrary" is taken optimistic for untried pairs,
    ``sum_i |w_i| / (1 - gamma)`` (an upper bound on any return, features in [-1, 1]), so each
    action of a visited state is tried once before the greedy choice settles: with Q = 0 and
    epsilon = 0.01 an untried action is almost never tried. Returns ``actions`` (C, L, R)
    int8, ``Q`` (C, L, R, 3), ``counts`` (C, L, R, 3).
    """
    C, L, R = shape
    n_sa = C * L * R * N_ACTIONS
    w = np.asarray(weights, dtype=np.float64)
    actions = rng.integers(0, N_ACTIONS, size=shape).astype(np.int8)
    q_sum = np.zeros(n_sa)
    counts = np.zeros(n_sa)
    q0 = float(np.abs(w).sum()) / (1.0 - gamma)
    done = 0
    while done < config.episodes:
        E = min(config.batch, config.episodes - done)
        s = sampler(deterministic_table(actions, config.epsilon), E, config.steps, rng)
        G = discounted_returns(s.features @ w, gamma)  # (steps, E)
        key = (((s.config.astype(np.int64) * L + s.lane) * R + s.row % R) * N_ACTIONS
               + s.action)
        # first visit of each (s, a) within each episode: episode-major flattening keeps time
        # order inside an episode, so np.unique's first index is the first occurrence
        ep_key = (np.arange(E)[None, :] * n_sa + key).T.ravel()
        _, first = np.unique(ep_key, return_index=True)
        sa = key.T.ravel()[first]
        q_sum += np.bincount(sa, weights=G.T.ravel()[first], minlength=n_sa)
        counts += np.bincount(sa, minlength=n_sa)
        # policy improvement in the states of these episodes (Algorithm 1's last loop)
        states = np.unique(sa // N_ACTIONS)
        q = np.where(counts > 0, q_sum / np.maximum(counts, 1), q0).reshape(-1, N_ACTIONS)
        qs = q[states] + 1e-12 * rng.random((states.size, N_ACTIONS))  # random tie-break
        actions.reshape(-1)[states] = qs.argmax(axis=1)
        done += E
    Q = np.where(counts > 0, q_sum / np.maximum(counts, 1), q0).reshape(shape + (N_ACTIONS,))
    return actions, Q, counts.reshape(shape + (N_ACTIONS,))


class MCResponder:
    """Best responses by :func:`mc_control`; ``mu`` of the epsilon-soft result estimated from
    ``config.mu_episodes`` sampled episodes of ``config.mu_steps`` steps (model-free, as the
    thesis), or computed exactly by ``exact_mu(table)`` if given."""

    name = "mc"

    def __init__(self, sampler: Sampler, shape: tuple[int, int, int], gamma: float,
                 config: MCConfig, rng: np.random.Generator, exact_mu=None):
        self.sampler, self.gamma = sampler, float(gamma)
        self.shape: tuple[int, int, int] = (int(shape[0]), int(shape[1]), int(shape[2]))
        self.config, self.rng, self.exact_mu = config, rng, exact_mu
        # Q and counts of the last call (C, L, R, 3)
        self.last_q: np.ndarray | None = None
        self.last_counts: np.ndarray | None = None

    def __call__(self, weights: np.ndarray) -> Iterate:
        actions, self.last_q, self.last_counts = mc_control(
            self.sampler, weights, self.shape, self.gamma, self.config, self.rng)
        table = deterministic_table(actions, self.config.epsilon)
        if self.exact_mu is not None:
            mu = np.asarray(self.exact_mu(table), dtype=np.float64)
        else:
            s = self.sampler(table, self.config.mu_episodes, self.config.mu_steps, self.rng)
            disc = self.gamma ** np.arange(s.features.shape[0])
            mu = np.einsum("t,tek->k", disc, s.features) / s.features.shape[1]
        return Iterate(actions, self.config.epsilon, mu, 0)
