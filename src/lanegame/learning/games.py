"""Zero-sum matrix games of the composition against nature (thesis 3.4; docs/model.md section
4.5): the exact value by linear programming (HiGHS) and multiplicative weights for both
players, whose average play converges to it.
"""

from __future__ import annotations

import numpy as np

from .hedge import hedge_regret_bound, hedge_update, thesis_beta

__all__ = ["solve_matrix_game_lp", "solve_matrix_game_mw"]


def solve_matrix_game_lp(M: np.ndarray) -> tuple[float, np.ndarray]:
    """Exact value of the zero-sum matrix game ``max_w min_j (w^T M)_j`` (row player
    maximises), by ``scipy.optimize.linprog(method="highs")``. ``M`` (n, m). Returns
    ``(value, w)`` with ``w`` (n,) an optimal mixed strategy of the row player."""
    from scipy.optimize import linprog

    M = np.asarray(M, dtype=np.float64)
    n, m = M.shape
    c = np.zeros(n + 1)
    c[-1] = -1.0  # maximise v
    A_ub = np.hstack([-M.T, np.ones((m, 1))])  # v - (w^T M)_j <= 0
    b_ub = np.zeros(m)
    A_eq = np.hstack([np.ones((1, n)), np.zeros((1, 1))])
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=[1.0],
                  bounds=[(0, None)] * n + [(None, None)], method="highs")
    if res.status != 0 or res.x is None:
        raise RuntimeError(f"matrix game LP failed: {res.message}")
    w = np.clip(res.x[:n], 0, None)
    return float(res.x[-1]), w / w.sum()


def solve_matrix_game_mw(M: np.ndarray, T: int = 1000) -> dict:
    """The same game by multiplicative weights for both players (Freund & Schapire 1999).

    Payoffs are rescaled to [0, 1]; each round the row player's loss for row i is
    ``1 - (M q)_i`` and the column player's for column j is ``(w^T M)_j``. Returns ``value``
    (the average payoff of the play), ``w`` and ``q`` (the average strategies), ``lower`` /
    ``upper`` (``min_j (w^T M)_j`` and ``max_i (M q)_i``, which bracket the true value) and
    ``bound`` (the sum of both players' regret bounds in payoff units)."""
    M = np.asarray(M, dtype=np.float64)
    n, m = M.shape
    lo, hi = float(M.min()), float(M.max())
    span = hi - lo if hi > lo else 1.0
    S = (M - lo) / span
    w = np.full(n, 1.0 / n)
    q = np.full(m, 1.0 / m)
    bw, bq = (thesis_beta(n, T) if n > 1 else 1.0), (thesis_beta(m, T) if m > 1 else 1.0)
    w_sum = np.zeros(n)
    q_sum = np.zeros(m)
    total = 0.0
    for _ in range(T):
        w_sum += w
        q_sum += q
        total += w @ S @ q
        loss_w = 1.0 - S @ q
        loss_q = w @ S
        w = hedge_update(w, loss_w, bw)
        q = hedge_update(q, loss_q, bq)
    w_bar, q_bar = w_sum / T, q_sum / T
    bound = span * (hedge_regret_bound(n, T) + hedge_regret_bound(m, T))
    return {"value": lo + span * total / T, "w": w_bar, "q": q_bar,
            "lower": float((w_bar @ M).min()), "upper": float((M @ q_bar).max()),
            "bound": float(bound)}
