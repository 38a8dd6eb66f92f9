"""Phase 2: strategy composition (thesis Algorithm 3, Appendix B; MODEL.md section 4).

A road of ``R`` regions (``D`` rows each) and a basis of ``n`` stationary primitive policies.
One weight vector ``w_r`` on the simplex over the basis per region, starting uniform; the
composite acts in region ``r`` with the per-state mixture ``sum_i w_r(i) pi_i(a|s)``. Each
iteration values every region under the composite and under each primitive and applies Hedge
(:func:`lanegame.learning.hedge.hedge_update`, the same update MWAL uses) with the thesis's
(Appendix B) gain ``G_r(i) = ((V_r(composite) - V_r(pi_i)) + 2) / 4`` and
``beta = 1 / (1 + sqrt(2 ln n / T))`` (erratum 4: the text's ``(dV + 1) / 2`` is not used).

Region values, in the thesis's normalised unit
    ``V_r = (v_r + D) / (2 D)``,
where ``v_r`` is the expected sum of all features over one pass through region ``r`` with the
discount restarted at the region's entry (``sum_{t<D} gamma^t sum_j phi_j``), averaged over the
policy's discounted distribution of entry states into the region. The thesis's code
(Appendix B ``simulate``) sums ``gamma^(t mod D)`` over an episode of ``T`` steps, i.e. over
``T / n_regions`` steps of region ``r`` and normalises with ``(sum mu_r + T/n) / (2T/n)``; per
pass that is exactly ``(v_r + D) / (2 D)``, so the two agree in scale. Since each step's
summed features lie in [-2, 1], ``V_r`` lies in [-1/2, 1].

Two ways to value "region r under policy i" (``values=``):

- ``"thesis"``: policy ``i`` driven alone over the whole road (erratum 5: its value in region
  ``r`` depends on where that policy itself left the agent). These never change, so they are
  computed once; ``V(composite)`` cancels in Hedge (erratum 6).
- ``"counterfactual"``: the composite with region ``r`` switched to policy ``i``. The exact
  solver computes the composite's values ``V`` (C, L, N) at each refresh (every
  ``refresh_every`` iterations, default 10; Hedge plays on the latest values in between):
  warm-started sweeps whose error bound is checked, with an exact GMRES solve as fallback and
  every ``resolve_every`` refreshes. Then one batched D-row backward pass per region
  with every ``pi_i`` from ``V`` at the region's exit gives ``Q_{r,i}`` = "drive region r with
  pi_i, then the composite" from each entry state. The advantage ``A_{r,i} = E_e[Q_{r,i} - V]``
  under the composite's discounted entry distribution ``e`` into region r (its occupancy on
  the region's first row, normalised) is the gain of the switch; ``V_r(pi_i) = V_r(composite)
  + A_{r,i} / (2D)``. This is exact for one pass and ignores the changed revisits on later laps
  (discounted by ``gamma^N`` per lap); :func:`counterfactual_values_full` is the exact
  alternative used in the tests.

The game against nature (thesis 3.4; made real here, erratum 6): nature chooses among traffic
processes (:func:`nature_processes`: spawn probability 0.3/0.5/0.7 x a lane distribution).
``nature="random"`` is the thesis's one fixed process (the road's own traffic). With
``nature="adversarial"`` each region is a matrix game ``M_r[i, j]`` (value of primitive ``i``
in region ``r`` under process ``j``); both players run Hedge (nature minimises), and the
result is checked against the exact game value of the final matrix from a linear program
(:func:`solve_matrix_game_lp`, HiGHS).

Values come from the exact road model (``solver="exact"``) or from Monte Carlo with the
thesis's settings (``solver="mc"``: 100 episodes of 50 steps per valuation, common random
numbers across the policies of one iteration).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..grid import operators as ops
from ..grid.model import RoadModel
from ..grid.operators import action_blocks
from ..grid.space import N_ACTIONS, Policy, mix_policies, step_reward
from .hedge import hedge_regret_bound, hedge_update, thesis_beta

__all__ = [
    "CompositionConfig", "CompositionResult", "TrafficProcess", "action_blocks", "compose",
    "counterfactual_values", "counterfactual_values_full", "grid_sampler", "long_run_blocks",
    "long_run_many", "nature_processes", "region_values_alone", "solve_matrix_game_lp",
    "solve_matrix_game_mw",
]

VALUES = ("thesis", "counterfactual")
NATURES = ("random", "adversarial")
SOLVERS = ("exact", "mc")


# ---------------------------------------------------------------------------------------------
# Nature's traffic processes


@dataclass(frozen=True)
class TrafficProcess:
    """One of nature's actions: a spawn probability and a lane distribution for new cars."""

    name: str
    spawn_probability: float
    lane_weights: tuple[float, ...]


def _lane_shapes(lanes: int) -> dict[str, np.ndarray]:
    k = np.arange(lanes, dtype=float)
    return {
        "uniform": np.ones(lanes),
        "left-heavy": lanes - k,            # L, L-1, ..., 1 (lane 1 leftmost)
        "right-heavy": k + 1.0,             # 1, 2, ..., L
        "centre-heavy": np.minimum(k + 1.0, lanes - k),  # 1, 2, 3, 2, 1 for L = 5
    }


def nature_processes(lanes: int, spawns=(0.3, 0.5, 0.7)) -> tuple[TrafficProcess, ...]:
    """Nature's 12 traffic processes: spawn probability in ``spawns`` x lane distribution
    uniform / left-heavy (weights L..1) / right-heavy (1..L) / centre-heavy (1,2,3,2,1),
    normalised to sum to one."""
    out = []
    for p in spawns:
        for shape, w in _lane_shapes(lanes).items():
            out.append(TrafficProcess(f"p{p:g}-{shape}", float(p), tuple((w / w.sum()).tolist())))
    return tuple(out)


# ---------------------------------------------------------------------------------------------
# Batched layer operators: several value arrays (or distributions) at once, one sparse product.
# The operators live in lanegame.grid.operators (the one home of the exact numerics); these
# names are the composition's views of them.


def _back_many(model: RoadModel, X: np.ndarray, p) -> np.ndarray:
    """``X`` (C, L, ...) values on the next layer, ``p`` the policy's action blocks ``p[a]``
    (C, L, ...) -> (C, L, ...): :func:`lanegame.grid.operators.back`."""
    return ops.back(model, X, p)


def _forward_many(model: RoadModel, x: np.ndarray, p) -> np.ndarray:
    """Distributions ``x`` (C, L, ...) pushed one step with the action blocks ``p[a]``:
    :func:`lanegame.grid.operators.forward`."""
    return ops.forward(model, x, p)


def _summed_reward(model: RoadModel, table: np.ndarray) -> np.ndarray:
    """Expected immediate reward with all features weighted one (the reward per step of
    :func:`lanegame.grid.space.step_reward`, in expectation over the policy), (C, L, N)."""
    return model.policy_features(table).sum(axis=-1)


def _stationary_layer0(model: RoadModel, pis: np.ndarray, tol: float, max_laps: int
                       ) -> np.ndarray:
    """Long-run distributions on row 0 (C, L, m) of ``m`` policies with action blocks ``pis``
    (N, 3, C, L, m): :func:`lanegame.grid.operators.stationary_layer0`."""
    return ops.stationary_layer0(model, pis, tol, max_laps)


def long_run_many(model: RoadModel, tables: np.ndarray, tol: float = 1e-9,
                  max_laps: int = 20_000) -> dict[str, np.ndarray]:
    """Exact long-run per-step rates of ``m`` policies at once on the cyclic road
    (docs/model.md section 5.3).

    ``tables`` (m, C, L, N, 3). Returns ``reward`` (summed features per step), ``off_paved``
    and ``collisions``, each shape (m,) (and the other keys of
    :func:`lanegame.grid.operators.rates`): the numbers of :meth:`RoadModel.long_run_rates`,
    with one sparse product per row for all policies."""
    tables = np.asarray(tables, dtype=np.float64)
    return long_run_blocks(model, action_blocks(np.moveaxis(tables, 0, -2), 2), tol, max_laps)


def long_run_blocks(model: RoadModel, pis: np.ndarray, tol: float = 1e-9,
                    max_laps: int = 20_000) -> dict[str, np.ndarray]:
    """:func:`long_run_many` for policies given as action blocks ``pis`` (N, 3, C, L, m)."""
    return ops.long_run_rates(model, pis, tol, max_laps)


# ---------------------------------------------------------------------------------------------
# Exact region values


def _normalise(v: np.ndarray, D: int) -> np.ndarray:
    """Thesis normalisation per pass (module docstring): ``(v + D) / (2 D)``."""
    return (np.asarray(v) + D) / (2.0 * D)


def _entries(model: RoadModel, occupancy: np.ndarray) -> np.ndarray:
    """Normalised discounted entry distributions into each region, (C, L, R)."""
    D = model.region_length
    e = occupancy[:, :, ::D]
    return e / e.sum(axis=(0, 1), keepdims=True)


def _local_pass(model: RoadModel, pi_rows: np.ndarray, r_rows: np.ndarray,
                exit_values: np.ndarray | None = None) -> np.ndarray:
    """Backward pass over one region's D rows for ``m`` columns at once.

    ``pi_rows`` (D, 3, C, L, m) the policy rows' action blocks (:func:`action_blocks`),
    ``r_rows`` (D, C, L, m) immediate rewards, ``exit_values`` (C, L, m) values after the
    region (zero: the region-local pass with the discount restarted at the entry). Returns
    values at the region's first row (C, L, m)."""
    X = np.zeros(r_rows.shape[1:]) if exit_values is None else exit_values
    return ops.back_pass(model, pi_rows, r_rows, X)


def region_values_alone(model: RoadModel, tables: np.ndarray) -> np.ndarray:
    """Thesis region values (docs/model.md section 6, item 5): each policy driven alone over
    the whole road.

    ``tables`` (m, C, L, N, 3). Returns ``V[i, r]`` (m, R) in the normalised unit."""
    D, R = model.region_length, model.n_regions
    out = np.empty((tables.shape[0], R))
    for i, t in enumerate(tables):
        e = _entries(model, model.occupancy(t))  # (C, L, R)
        rew = _summed_reward(model, t)
        for r in range(R):
            rows = slice(r * D, (r + 1) * D)
            w = _local_pass(model, action_blocks(t[:, :, rows, None], 2),
                            np.moveaxis(rew[:, :, rows, None], 2, 0))[..., 0]
            out[i, r] = (e[:, :, r] * w).sum()
    return _normalise(out, D)


def _composite_local_values(model, pi_rows, rew, entries) -> np.ndarray:
    """Region-local values of one road policy, normalised, (R,): ``pi_rows`` (N, 3, C, L) its
    action blocks per row, ``rew`` (C, L, N) its immediate rewards."""
    D, R = model.region_length, model.n_regions
    C, L, _N = model.shape
    # regions side by side as columns: (D, 3, C, L, R)
    pr = np.ascontiguousarray(pi_rows.reshape(R, D, 3, C, L).transpose(1, 2, 3, 4, 0))
    rr = rew.reshape(C, L, R, D).transpose(3, 0, 1, 2)
    w = _local_pass(model, pr, rr)  # (C, L, R)
    return _normalise((entries * w).sum(axis=(0, 1)), D)


def _basis_blocks(basis_rows: np.ndarray, basis_rew: np.ndarray, R: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The constant inputs of :func:`_counterfactual` from those of
    :func:`counterfactual_values`: action blocks (D, 3, C, L, 1, n) and rewards per region
    row (D, C, L, R, n), contiguous."""
    C, L, N, n = basis_rew.shape
    D = N // R
    rows = action_blocks(basis_rows, 2)[:, :, :, :, None]  # the same rows in every region
    rew = np.ascontiguousarray(basis_rew.reshape(C, L, R, D, n).transpose(3, 0, 1, 2, 4))
    return rows, rew


def counterfactual_values(model: RoadModel, basis_rows: np.ndarray, basis_rew: np.ndarray,
                          V: np.ndarray, entries: np.ndarray) -> np.ndarray:
    """One-pass counterfactual advantages ``A[r, i]`` (R, n), in raw value units.

    ``basis_rows`` (C, L, D, n, 3) the primitives' tables over one region's rows (a basis
    policy has period D), ``basis_rew`` (C, L, N, n) their immediate summed rewards on the
    road, ``V`` (C, L, N) the composite's values, ``entries`` (C, L, R) its normalised entry
    distributions. ``A[r, i] = E_e[Q_{r,i} - V]`` where ``Q_{r,i}`` drives region r with pi_i
    and then the composite (module docstring)."""
    rows, rew = _basis_blocks(basis_rows, basis_rew, model.n_regions)
    return _counterfactual(model, rows, rew, V, entries)


def _counterfactual(model: RoadModel, rows: np.ndarray, rew: np.ndarray,
                    V: np.ndarray | None, entries: np.ndarray) -> np.ndarray:
    """:func:`counterfactual_values` on the blocks of :func:`_basis_blocks` (computed once
    per composition: the primitives never change). ``V`` is Optional only because the
    composite's tracker returns no values when none were asked for."""
    if V is None:
        raise ValueError("counterfactual values need the composite's values V")
    D, R = model.region_length, model.n_regions
    N = model.rows
    n = rows.shape[-1]
    exit_rows = (np.arange(R) + 1) * D % N
    X = np.repeat(V[:, :, exit_rows][:, :, :, None], n, axis=3)  # (C, L, R, n)
    X = ops.back_pass(model, rows, rew, X)
    entry_V = V[:, :, ::D]  # (C, L, R)
    return np.einsum("clr,clri->ri", entries, X - entry_V[..., None])


def counterfactual_values_full(model: RoadModel, basis: list[Policy], weights: np.ndarray
                               ) -> np.ndarray:
    """Exact alternative (small roads, tests): for every (region r, policy i) evaluate the
    whole road policy "composite with region r switched to pi_i" and return the gain of the
    switch from the composite's entry distribution into region r, ``A[r, i]`` (R, n): the
    one-pass quantity of :func:`counterfactual_values` plus the effect of changed revisits."""
    D, R, N = model.region_length, model.n_regions, model.rows
    comp = model.table(mix_policies(basis, weights, N))
    V = model.evaluate(comp, _summed_reward(model, comp))
    e = _entries(model, model.occupancy(comp))
    out = np.empty((R, len(basis)))
    for r in range(R):
        for i in range(len(basis)):
            w = np.array(weights, dtype=float)
            w[r] = 0.0
            w[r, i] = 1.0
            t = model.table(mix_policies(basis, w, N))
            Vs = model.evaluate(t, _summed_reward(model, t))
            out[r, i] = (e[:, :, r] * (Vs[:, :, r * D] - V[:, :, r * D])).sum()
    return out


def _occupancy_warm(model: RoadModel, rows: np.ndarray, x0: np.ndarray | None, tol: float
                    ) -> np.ndarray:
    """Discounted occupancy (C, L, N) from the model's start (as
    :meth:`RoadModel.occupancy`) of the policy with action blocks ``rows`` (N, 3, C, L), with
    the row-0 layer's lap equation ``x = rho + gamma^N Lap(x)`` solved by GMRES warm-started
    from ``x0`` (C, L) (:func:`lanegame.grid.operators.occupancy`)."""
    return ops.occupancy(model, rows, model.start[:, :, 0], tol, x0)


def _rows_last(a: np.ndarray) -> np.ndarray:
    """(N, C, L) -> (C, L, N), contiguous (the layout of the model's value arrays)."""
    return np.ascontiguousarray(a.transpose(1, 2, 0))


class _ExactComposite:
    """The composite's values and occupancy on one model, tracked across refreshes.

    The first call (and every ``resolve_every``-th) solves exactly: GMRES on the lap operator
    to relative residual ``tol``. In between, Hedge moves the weights only slowly
    (``ln(1/beta)`` per unit gain, 0.06 at T = 1,000), so ``sweeps`` backward sweeps for the
    values and forward sweeps for the occupancy, started from the previous arrays, track the
    new fixed points; each sweep contracts the error by ``gamma^N``. The change made by the
    last sweep bounds the remaining error by ``change * gamma^N / (1 - gamma^N)``; if that
    bound (relative to the largest value, resp. L1 relative to the occupancy's mass) exceeds
    ``track_tol``, the call falls back to an exact solve. ``max_error`` records the largest
    bound accepted."""

    def __init__(self, model: RoadModel, tol: float, track_tol: float, resolve_every: int,
                 sweeps: int = 2):
        self.model = model
        self.tol = tol
        self.track_tol = track_tol
        self.resolve_every = max(1, int(resolve_every))
        self.sweeps = max(1, int(sweeps))
        self.V: np.ndarray | None = None
        self.occ: np.ndarray | None = None
        self.calls = 0
        self.solves = 0
        self.max_error = 0.0

    def _solve(self, rows: np.ndarray, rew: np.ndarray, values: bool
               ) -> tuple[np.ndarray | None, np.ndarray]:
        m = self.model
        self.solves += 1
        V = ops.evaluate(m, rows, rew, self.tol, self.V) if values else None
        x0 = None if self.occ is None else self.occ[:, :, 0]
        return V, _occupancy_warm(m, rows, x0, self.tol)

    def _sweep_values(self, V: np.ndarray, rows: np.ndarray, rew: np.ndarray
                      ) -> tuple[np.ndarray, float]:
        """``sweeps`` backward laps from ``V`` (C, L, N); returns the new values and the last
        lap's change relative to the largest value (at least 1)."""
        C, L, N = self.model.shape
        rew_rows = np.ascontiguousarray(rew.transpose(2, 0, 1))  # (N, C, L)
        change = 0.0
        for _ in range(self.sweeps):
            new = np.empty((N, C, L))
            ops.back_pass(self.model, rows, rew_rows, V[:, :, 0], out=new)
            new = _rows_last(new)
            change = float(np.abs(new - V).max()) / max(1.0, float(np.abs(new).max()))
            V = new
        return V, change

    def _sweep_occupancy(self, occ: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, float]:
        """``sweeps`` forward laps from ``occ`` (C, L, N); returns the new occupancy and the
        last lap's L1 change relative to its mass."""
        m = self.model
        C, L, N = m.shape
        change = 0.0
        for _ in range(self.sweeps):
            new = np.empty((N, C, L))
            x = ops.forward_pass(m, rows, occ[:, :, 0], out=new)
            new[0] = m.start[:, :, 0] + x
            new = _rows_last(new)
            change = float(np.abs(new - occ).sum()) / float(new.sum())
            occ = new
        return occ, change

    def update(self, pi: np.ndarray, rows: np.ndarray, rew: np.ndarray, values: bool = True
               ) -> tuple[np.ndarray | None, np.ndarray]:
        """Values (C, L, N) (None unless ``values``) and discounted occupancy (C, L, N) of
        the road policy ``pi`` (C, L, N, 3) (``rows``: its action blocks (N, 3, C, L)) with
        immediate rewards ``rew`` (C, L, N)."""
        gN = self.model.gamma ** self.model.rows
        factor = gN / (1.0 - gN)
        self.calls += 1
        if self.occ is None or self.calls % self.resolve_every == 0 or (
                values and self.V is None):
            self.V, self.occ = self._solve(rows, rew, values)
            return self.V, self.occ
        err = 0.0
        V = None
        if values and self.V is not None:
            V, change = self._sweep_values(self.V, rows, rew)
            err = change * factor
        occ, change = self._sweep_occupancy(self.occ, rows)
        err = max(err, change * factor)
        if err > self.track_tol:
            self.V, self.occ = self._solve(rows, rew, values)
            return self.V, self.occ
        self.max_error = max(self.max_error, err)
        self.V, self.occ = V, occ
        return V, occ


def _mix_rows(flat_basis: np.ndarray, shape: tuple, w: np.ndarray) -> np.ndarray:
    """Per-region mixture of period-D primitives as one road table (one BLAS product):
    ``flat_basis`` (n, C*L*D*3) the primitives' tables, flattened,
    ``shape`` = (C, L, D), ``w`` (R, n) -> (C, L, R * D, 3)."""
    C, L, D = shape
    R = w.shape[0]
    # einsum without optimize runs its own loop; a BLAS call here contends for threads
    mixed = np.einsum("rn,nx->rx", w, flat_basis).reshape(R, C, L, D, N_ACTIONS)
    return np.ascontiguousarray(mixed.transpose(1, 2, 0, 3, 4)).reshape(C, L, R * D, N_ACTIONS)


def _mix_rewards(basis_rew: np.ndarray, w: np.ndarray, D: int) -> np.ndarray:
    """Per-region mixture of immediate rewards (linear in the weights): ``basis_rew``
    (C, L, N, n), ``w`` (R, n) -> (C, L, N)."""
    C, L, N, n = basis_rew.shape
    R = w.shape[0]
    return np.einsum("clrdn,rn->clrd", basis_rew.reshape(C, L, R, D, n), w).reshape(C, L, N)


# ---------------------------------------------------------------------------------------------
# Monte Carlo region values (thesis Appendix B ``simulate``, without the departure of
# docs/model.md section 6, item 7)


def grid_sampler(road, policy: Policy, episodes: int, steps: int, seed: int):
    """The default Monte Carlo sampler: ``episodes`` grid episodes of ``steps`` steps from
    ``default_rng(seed)``; returns :class:`lanegame.grid.Records` (steps, episodes). The same
    seed gives the same traffic for every policy (the simulator draws traffic first)."""
    from ..grid.simulator import simulate_road

    rng = np.random.default_rng(seed)
    return simulate_road(road, policy, episodes, steps, rng, record=True).records


def _mc_region_values(road, policy: Policy, episodes: int, steps: int, seed: int,
                      gamma: float, sampler=None) -> np.ndarray:
    """Thesis-normalised region values from ``episodes`` sampled episodes of ``steps`` steps,
    discount ``gamma^(t mod D)``: ``(sum mu_r + T/n) / (2T/n)``, shape (R,)."""
    rec = (sampler or grid_sampler)(road, policy, episodes, steps, seed)
    D, R = road.region_length, road.n_regions
    x = step_reward(rec.terrain, rec.collision)
    g = gamma ** (np.arange(steps) % D)
    x = x * g[:, None]
    E = x.shape[1]
    sums = np.array([(x * (rec.region == r)).sum() / E for r in range(R)])
    per = steps / R
    return (sums + per) / (2.0 * per)


# ---------------------------------------------------------------------------------------------
# Matrix games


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


# ---------------------------------------------------------------------------------------------
# Algorithm 3


@dataclass(frozen=True)
class CompositionConfig:
    """Settings of one composition run (thesis Algorithm 3; defaults as the thesis text).

    iterations   T, Hedge rounds (thesis text 1,000; Appendix B 300)
    values       "counterfactual" | "thesis" (module docstring)
    nature       "random" (the road's own traffic) | "adversarial" (12 processes)
    solver       "exact" (road model) | "mc" (Monte Carlo, thesis settings below)
    mc_episodes  episodes per Monte Carlo valuation (thesis M = 100)
    mc_steps     steps per episode (thesis T = 50)   [steps]
    tol          relative GMRES residual of the exact solves (exact solver)
    refresh_every  recompute the region values every this many iterations and play Hedge
                 on the latest values in between (1 = every iteration, the thesis)
    sweeps       warm-started sweeps per refresh (exact solver)
    track_tol    largest relative error bound of the sweeps before an exact solve
    resolve_every  exact solve every this many refreshes regardless
    gain_scale   s in the gain ``G = (s dV + 2) / 4`` (clipped to [0, 1]); 1 is the thesis's
                 Appendix B. The region values differ by a few hundredths, so with s = 1 Hedge
                 uses a tenth of its range and moves slowly; larger s is Hedge with a larger
                 step on the same values
    gamma        discount (thesis 0.99)
    seed         Monte Carlo seed (iteration t uses seed + t)
    """

    iterations: int = 1000
    values: str = "counterfactual"
    nature: str = "random"
    solver: str = "exact"
    mc_episodes: int = 100
    mc_steps: int = 50
    tol: float = 1e-8
    refresh_every: int = 10
    sweeps: int = 2
    track_tol: float = 5e-2
    resolve_every: int = 10
    gain_scale: float = 1.0
    gamma: float = 0.99
    seed: int = 0

    def __post_init__(self):
        if self.values not in VALUES:
            raise ValueError(f"values must be one of {VALUES}")
        if self.nature not in NATURES:
            raise ValueError(f"nature must be one of {NATURES}")
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}")
        if self.iterations < 1:
            raise ValueError("iterations must be at least 1")
        if not self.gain_scale > 0:
            raise ValueError("gain_scale must be positive")


@dataclass
class CompositionResult:
    """Output of :func:`compose`.

    names            (n,) primitive names; processes: nature's processes (M of them)
    weights          (T + 1, R, n) the agent's weights before each iteration and at the end
    nature_weights   (T + 1, R, M) nature's weights (constant for a single process)
    game_values      (T, R) normalised value of each region under the composite vs nature's
                     current mixture (thesis Figures 4.12-4.22 (b))
    matrices         (R, n, M) the final game matrices ``M_r[i, j]``
    games            per region: ``mw_value`` (average payoff of the composition's play over
                     the last half of the iterations), ``lp_value`` (LP value of the final
                     matrix), ``mw_check`` (MW for both players on the final matrix),
                     ``lp_weights`` (n,)
    policy           the composite over the road's rows, (C, L, N, 3)
    seconds          wall time
    """

    names: list[str]
    processes: tuple[TrafficProcess, ...]
    weights: np.ndarray
    nature_weights: np.ndarray
    game_values: np.ndarray
    matrices: np.ndarray
    games: list[dict]
    policy: Policy
    seconds: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def final_weights(self) -> np.ndarray:
        return self.weights[-1]

    def purified(self, basis: list[Policy]) -> Policy:
        """The composite with each region's mixture replaced by its largest-weight primitive
        (beyond the thesis). A per-state mixture of near-deterministic primitives visits
        states none of them drives well (off their own basis road), which costs collisions;
        the purified composite switches primitives only at region boundaries."""
        w = self.final_weights
        pure = np.eye(w.shape[1])[w.argmax(axis=1)]
        rows = self.policy.table.shape[2]
        return mix_policies(basis, pure, rows, name=self.policy.name + ":purified")


def compose(road, basis: list[Policy], config: CompositionConfig = CompositionConfig(),
            names: list[str] | None = None, progress: bool = False,
            processes: tuple[TrafficProcess, ...] | None = None, sampler=None
            ) -> CompositionResult:
    """Thesis Algorithm 3 on ``road`` (a :class:`lanegame.scenarios.Road`) with the primitives
    ``basis`` (each a :class:`Policy` of period D or N). Returns a :class:`CompositionResult`.

    ``processes`` overrides nature's set (default: the road's own traffic for
    ``nature="random"``, :func:`nature_processes` for ``"adversarial"``). ``sampler``
    replaces the grid simulator for ``solver="mc"`` (``sampler(road, policy, episodes, steps,
    seed)`` -> Records (steps, episodes), e.g. a highway-env or SUMO backend)."""
    import time

    t0 = time.time()
    cfg = config
    n = len(basis)
    if n < 1:
        raise ValueError("the basis is empty")
    names = list(names) if names is not None else [p.name for p in basis]
    D, R, N, L = road.region_length, road.n_regions, road.rows, road.lanes
    T = cfg.iterations
    if processes is None:
        if cfg.nature == "random":
            processes = (TrafficProcess("road", float(road.spawn_probability),
                                        tuple(np.asarray(road.lane_weights).tolist())),)
        else:
            processes = nature_processes(L)
    Mn = len(processes)
    beta = thesis_beta(n, T) if n > 1 else 1.0
    beta_nat = thesis_beta(Mn, T) if Mn > 1 else 1.0

    w = np.full((R, n), 1.0 / n)
    q = np.full((R, Mn), 1.0 / Mn)
    W_hist = np.empty((T + 1, R, n))
    Q_hist = np.empty((T + 1, R, Mn))
    values = np.empty((T, R))
    payoff = np.empty((T, R))

    exact = cfg.solver == "exact"
    if exact:
        models = [RoadModel.from_road(road, gamma=cfg.gamma, spawn_probability=pr.spawn_probability,
                                      lane_weights=np.array(pr.lane_weights))
                  for pr in processes]
        m0 = models[0]
        tables = np.stack([m0.table(p) for p in basis])  # (n, C, L, N, 3)
        for p in basis:
            if p.period != D:
                raise ValueError(f"primitive {p.name!r} has period {p.period}, expected {D}")
        basis_rows = np.stack([p.table for p in basis], axis=3)  # (C, L, D, n, 3)
        flat_basis = np.stack([p.table.ravel() for p in basis])  # (n, C*L*D*3)
        basis_rew = [np.stack([_summed_reward(m, t) for t in tables], axis=-1) for m in models]
        # (C, L, N, n) each
        if cfg.values == "counterfactual":
            blocks = [_basis_blocks(basis_rows, b, R) for b in basis_rew]
        if cfg.values == "thesis":
            alone = np.stack([region_values_alone(m, tables) for m in models], axis=-1)
            # (n, R, M)
        engines = [_ExactComposite(m, cfg.tol, cfg.track_tol, cfg.resolve_every, cfg.sweeps)
                   for m in models]
    else:
        road_j = [road.with_traffic(pr.spawn_probability, np.array(pr.lane_weights))
                  for pr in processes]
        if cfg.values == "thesis":
            alone = np.stack([
                np.stack([_mc_region_values(rj, p, cfg.mc_episodes, cfg.mc_steps, cfg.seed + j,
                                            cfg.gamma, sampler) for p in basis]) for j, rj in
                enumerate(road_j)], axis=-1)

    iterator = range(T)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=f"compose {road.name}", unit="it", leave=False)
    mats = np.empty((R, n, Mn))
    comp_vals = np.empty((R, Mn))  # V_r(composite) under process j, at the last refresh
    refresh = max(1, int(cfg.refresh_every))
    for t in iterator:
        W_hist[t] = w
        Q_hist[t] = q
        if t % refresh:
            pass  # Hedge plays on the latest values (refresh_every > 1)
        elif exact:
            pi = _mix_rows(flat_basis, basis_rows.shape[:3], w)
            rows = action_blocks(pi, 2)  # (N, 3, C, L)
            for j, m in enumerate(models):
                rew = _mix_rewards(basis_rew[j], w, D)
                # thesis values: V(composite) only feeds the game-value curve and nature's
                # update; it cancels in the agent's update (erratum 6)
                V, occ = engines[j].update(pi, rows, rew,
                                           values=cfg.values == "counterfactual")
                e = _entries(m, occ)
                comp_vals[:, j] = _composite_local_values(m, rows, rew, e)
                if cfg.values == "thesis":
                    mats[:, :, j] = alone[:, :, j].T
                else:
                    adv = _counterfactual(m, *blocks[j], V, e)
                    mats[:, :, j] = comp_vals[:, j, None] + adv / (2.0 * D)
        else:
            comp = mix_policies(basis, w, N, name=f"composite:{road.name}")
            for j, rj in enumerate(road_j):
                seed = cfg.seed + 1000 * (t + 1) + j  # common random numbers within (t, j)
                base = _mc_region_values(rj, comp, cfg.mc_episodes, cfg.mc_steps, seed,
                                         cfg.gamma, sampler)
                comp_vals[:, j] = base
                if cfg.values == "thesis":
                    mats[:, :, j] = alone[:, :, j].T
                else:
                    for r in range(R):
                        for i in range(n):
                            ws = w.copy()
                            ws[r] = 0.0
                            ws[r, i] = 1.0
                            sw = mix_policies(basis, ws, N)
                            v = _mc_region_values(rj, sw, cfg.mc_episodes, cfg.mc_steps,
                                                  seed, cfg.gamma, sampler)
                            mats[r, i, j] = base[r] + (v.sum() - base.sum())
        # Hedge for the agent (thesis G) and, when nature has a choice, for nature
        for r in range(R):
            v_comp = float(comp_vals[r] @ q[r])
            v_i = mats[r] @ q[r]  # (n,)
            values[t, r] = v_comp
            payoff[t, r] = float(w[r] @ v_i)
            G = np.clip((cfg.gain_scale * (v_comp - v_i) + 2.0) / 4.0, 0.0, 1.0)
            new_w = hedge_update(w[r], G, beta)
            if Mn > 1:
                Gn = np.clip((cfg.gain_scale * (comp_vals[r] - v_comp) + 2.0) / 4.0, 0.0, 1.0)
                # nature minimises: a process under which the composite does well loses weight
                q[r] = hedge_update(q[r], Gn, beta_nat)
            w[r] = new_w
    W_hist[T] = w
    Q_hist[T] = q
    half = T // 2
    games = []
    for r in range(R):
        lp_value, lp_w = solve_matrix_game_lp(mats[r])
        check = solve_matrix_game_mw(mats[r], T=max(T, 200))
        games.append({"region": r + 1, "mw_value": float(payoff[half:, r].mean()),
                      "lp_value": lp_value, "mw_check": check["value"],
                      "mw_check_bound": check["bound"], "lp_weights": lp_w})
    policy = mix_policies(basis, w, N, name=f"composite:{road.name}")
    extra = {}
    if exact:
        extra = {"exact_solves": sum(e_.solves for e_ in engines),
                 "refreshes": sum(e_.calls for e_ in engines),
                 "max_tracking_error": max(e_.max_error for e_ in engines)}
    return CompositionResult(names, tuple(processes), W_hist, Q_hist, values, mats.copy(), games,
                             policy, time.time() - t0, extra)
