"""Exact best responses on the road model (docs/model.md section 1.6; the
``exact`` solver of thesis Algorithm 2's line "compute the optimal policy for R = w . phi").

Policy iteration: exact evaluation with :meth:`RoadModel.evaluate` (warm-started from the
previous values), greedy improvement with one Bellman backup :meth:`RoadModel.q_values`.
Warm-started from the previous MWAL iterate's policy it usually stops after 1-3 evaluations,
because consecutive reward weights differ little.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..grid.model import RoadModel
from ..grid.space import N_ACTIONS

__all__ = ["COLLISION_BUDGET", "COLLISION_WEIGHT", "MAX_COLLISION_WEIGHT", "SOLVERS",
           "BestResponse", "best_response", "check_collision_budget", "check_collision_weight",
           "criterion_weights", "deterministic_table", "greedy_actions",
           "long_run_collisions", "optimal_policy", "safe_optimal_policy", "weight_ladder"]

#: The best-response solvers, the one vocabulary of ``--solver``: ``exact`` (policy iteration
#: on the exact model, :func:`best_response`) or ``mc`` (Monte Carlo control, thesis
#: Algorithm 1; :mod:`lanegame.learning.montecarlo`).
SOLVERS = ("exact", "mc")

#: The collision-aware criterion's defaults (docs/model.md section 4.9): the state-level
#: composites and the oracle optimise the reward with ``no_collision`` weighted
#: ``COLLISION_WEIGHT``, and where a policy so computed still collides more than
#: ``COLLISION_BUDGET`` per step in the long run, the weight is doubled (at most up to
#: ``MAX_COLLISION_WEIGHT``) until it does not: a Lagrangian on the collision constraint with
#: the multiplier searched upwards. Chosen by the sweep of ``benchmarks/bench_safety.py``.
COLLISION_WEIGHT = 4.0
COLLISION_BUDGET = 0.0005
MAX_COLLISION_WEIGHT = 64.0


def check_collision_weight(collision_weight: float) -> float:
    """``collision_weight`` as a float, refused (ValueError) unless finite and >= 1 (below 1 a
    collision would cost less than the reported reward prices it)."""
    w = float(collision_weight)
    if not (np.isfinite(w) and w >= 1.0):
        raise ValueError(f"collision_weight must be a finite number >= 1 (got {collision_weight})")
    return w


def check_collision_budget(budget: float | None) -> float | None:
    """``budget`` (collisions per step) as a float, or None (no search: the weight as given);
    refused (ValueError) unless None or a finite number >= 0."""
    if budget is None:
        return None
    b = float(budget)
    if not (np.isfinite(b) and b >= 0.0):
        raise ValueError(f"collision_budget must be a finite number >= 0 or None (got {budget})")
    return b


def weight_ladder(collision_weight: float, budget: float | None,
                  max_weight: float = MAX_COLLISION_WEIGHT) -> list[float]:
    """The collision weights the budgeted criterion tries, in order: ``collision_weight``,
    then doubled while at most ``max_weight`` (one weight without a budget)."""
    w = check_collision_weight(collision_weight)
    if budget is None:
        return [w]
    out = [w]
    while out[-1] * 2 <= max_weight:
        out.append(out[-1] * 2)
    return out


def long_run_collisions(model: RoadModel, tables: np.ndarray) -> np.ndarray:
    """Exact long-run collisions per step (m,) of policy tables (m, C, L, N, 3)
    (docs/model.md section 5.3)."""
    from ..grid import operators as ops

    blocks = ops.action_blocks(np.moveaxis(np.asarray(tables, dtype=np.float64), 0, -2), 2)
    return ops.long_run_rates(model, blocks)["collisions"]


def criterion_weights(n_features: int, collision_weight: float = 1.0) -> np.ndarray:
    """The reward weights (k,) of the composition criterion (docs/model.md section 4.9): every
    lane feature weighted one, the last feature (``no_collision``) ``collision_weight``. One
    gives the equal-weights reward the evaluation reports (docs/model.md section 5)."""
    w = np.ones(int(n_features))
    w[-1] = check_collision_weight(collision_weight)
    return w


@dataclass(frozen=True)
class BestResponse:
    """``actions`` (C, L, N) int8 the greedy action per state, ``values`` (C, L, N) its exact
    values for the reward, ``evaluations`` the number of policy evaluations used."""

    actions: np.ndarray
    values: np.ndarray
    evaluations: int


def deterministic_table(actions: np.ndarray, epsilon: float = 0.0) -> np.ndarray:
    """Policy table (..., 3) of an action array (...): the action with probability
    ``1 - epsilon + epsilon / 3``, each other action ``epsilon / 3`` (epsilon-soft)."""
    table = np.full(actions.shape + (N_ACTIONS,), epsilon / N_ACTIONS)
    np.put_along_axis(table, actions[..., None].astype(np.int64),
                      1.0 - epsilon + epsilon / N_ACTIONS, axis=-1)
    return table


def greedy_actions(Q: np.ndarray, current: np.ndarray | None = None,
                   tol: float = 1e-9) -> np.ndarray:
    """Greedy action per state from Q (..., 3), keeping ``current`` (...) where it is within
    ``tol`` of the best (so policy iteration cannot cycle between tied actions)."""
    best = Q.argmax(axis=-1)
    if current is None:
        return best.astype(np.int8)
    qmax = np.take_along_axis(Q, best[..., None], -1)[..., 0]
    qcur = np.take_along_axis(Q, current[..., None].astype(np.int64), -1)[..., 0]
    keep = qcur >= qmax - tol * np.maximum(1.0, np.abs(qmax))
    return np.where(keep, current, best).astype(np.int8)


def best_response(model: RoadModel, weights: np.ndarray, start: np.ndarray | None = None,
                  V0: np.ndarray | None = None, max_iterations: int = 200,
                  tol: float = 1e-9) -> BestResponse:
    """Optimal deterministic policy for the reward ``R = weights . phi`` (k,) by policy
    iteration on the exact model.

    ``start`` (C, L, N) int actions to start from (e.g. the previous MWAL iterate), ``V0``
    values to warm-start the evaluation. Stops when no state's action improves by more than
    ``tol`` (relative); the result is optimal up to that tolerance in every state.
    """
    R = model.reward(weights)  # (C, L, N, 3)
    if start is None:
        # one backup from zero values: the myopically best action
        actions = greedy_actions(R)
    else:
        actions = np.asarray(start, dtype=np.int8)
    V = V0
    for it in range(1, max_iterations + 1):
        r_pi = np.take_along_axis(R, actions[..., None].astype(np.int64), -1)[..., 0]
        V = model.evaluate(deterministic_table(actions), r_pi, V0=V)
        new = greedy_actions(model.q_values(V, R), actions, tol)
        if np.array_equal(new, actions):
            return BestResponse(actions, V, it)
        actions = new
    if V is None:  # max_iterations < 1 and no start values: nothing was evaluated
        raise ValueError("policy iteration needs max_iterations >= 1 or start values V0")
    return BestResponse(actions, V, max_iterations)


def optimal_policy(model: RoadModel, weights: np.ndarray | None = None,
                   name: str = "optimal", collision_weight: float = 1.0):
    """The oracle: the optimal deterministic policy (C, L, N, 3) for the road's own reward
    ``R = weights . phi`` (default :func:`criterion_weights` of ``collision_weight``: every
    lane feature weighted one and ``no_collision`` ``collision_weight``; with 1 the reward per
    step the evaluation reports, docs/model.md sections 4.9 and 5), by policy iteration on
    the exact model of the whole road (:func:`best_response`; the fixed point value
    iteration converges to).

    It knows the road's terrain and traffic, which no learner does: no composite of basis
    policies can do better on the discounted criterion, so it is the ceiling the composites
    are measured against, not a learner. ``meta["evaluations"]`` the policy evaluations."""
    from ..grid.space import Policy

    w = (criterion_weights(model.n_features, collision_weight) if weights is None
         else np.asarray(weights, dtype=float))
    br = best_response(model, w)
    return Policy(deterministic_table(br.actions), name,
                  {"oracle": True, "weights": w.tolist(), "gamma": model.gamma,
                   "collision_weight": float(w[-1]), "evaluations": br.evaluations})


def safe_optimal_policy(model: RoadModel, collision_weight: float = COLLISION_WEIGHT,
                        collision_budget: float | None = COLLISION_BUDGET,
                        max_weight: float = MAX_COLLISION_WEIGHT, name: str = "optimal"):
    """The oracle of the collision-aware criterion (docs/model.md section 4.9):
    :func:`optimal_policy` at the first weight of :func:`weight_ladder` whose exact long-run
    collision rate is at most ``collision_budget`` per step (the last weight when none is;
    ``collision_budget`` None: ``collision_weight`` alone). ``meta["collision_weight"]`` the
    weight used, ``meta["collision_rate"]`` its long-run collisions per step,
    ``meta["weights_tried"]`` the ladder's weights solved."""
    budget = check_collision_budget(collision_budget)
    ladder = weight_ladder(collision_weight, budget, max_weight)
    pol = None
    for k, w in enumerate(ladder, start=1):
        pol = optimal_policy(model, name=name, collision_weight=w)
        c = float(long_run_collisions(model, pol.table[None])[0])
        pol.meta.update(collision_rate=c, weights_tried=k, collision_budget=budget)
        if budget is None or c <= budget:
            break
    assert pol is not None
    return pol
