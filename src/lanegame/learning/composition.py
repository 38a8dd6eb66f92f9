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

import math
from dataclasses import dataclass, field

import numpy as np

from ..grid.model import RoadModel
from ..grid.space import COLLISION_VALUE, N_ACTIONS, NO_COLLISION_VALUE, Policy, mix_policies
from .hedge import hedge_regret_bound, hedge_update, thesis_beta

__all__ = [
    "AssignmentResult", "assign_primitives", "assigned_policy",
    "CompositionConfig", "CompositionResult", "TrafficProcess", "action_blocks", "compose",
    "counterfactual_values", "counterfactual_values_full", "grid_sampler", "long_run_blocks",
    "long_run_many", "nature_processes", "region_values_alone", "solve_matrix_game_lp",
    "solve_matrix_game_mw",
]

VALUES = ("thesis", "counterfactual")
NATURES = ("random", "adversarial")
SOLVERS = ("exact", "mc")
STEP_SIZES = ("tuned", "thesis")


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
# Batched layer operators: several value arrays (or distributions) at once, one sparse product


def action_blocks(pi: np.ndarray, row_axis: int) -> np.ndarray:
    """A policy array with its row axis ``row_axis`` and a trailing action axis, as one
    contiguous array (rows, 3, ...) (the remaining axes in order): the per-row, per-action
    blocks the layer operators read are then contiguous (strided reads of ``pi[:, :, n, a]``
    dominate the cost of a layer step otherwise)."""
    pi = np.moveaxis(pi, (row_axis, pi.ndim - 1), (0, 1))
    return np.ascontiguousarray(pi)


def _back_many(model: RoadModel, X: np.ndarray, p) -> np.ndarray:
    """``X`` (C, L, ...) values on the next layer, ``p`` the policy's action blocks ``p[a]``
    (C, L, ...) (broadcast against X's trailing axes) -> (C, L, ...): the policy-weighted
    expected next values, one sparse product for all columns. The lane shifts are the clamped
    ``next_lane`` map (one lane left / right, staying at the edges), as slice copies."""
    C, _L = X.shape[:2]
    EV = (model.traffic @ X.reshape(C, -1)).reshape(X.shape)
    # out = p1 EV + p0 EV[:, next_lane[:, 0]] + p2 EV[:, next_lane[:, 2]], summed in this order
    out = p[1] * EV
    shift = np.empty_like(EV)
    shift[:, 1:] = EV[:, :-1]
    shift[:, 0] = EV[:, 0]
    shift *= p[0]
    out += shift
    shift[:, :-1] = EV[:, 1:]
    shift[:, -1] = EV[:, -1]
    shift *= p[2]
    out += shift
    return out


def _forward_many(model: RoadModel, x: np.ndarray, p) -> np.ndarray:
    """Transpose of :func:`_back_many`: distributions ``x`` (C, L, ...) pushed one step, with
    the action blocks ``p[a]`` of the same shape."""
    C = x.shape[0]
    moved = x * p[1]
    moved[:, :-1] += x[:, 1:] * p[0][:, 1:]
    moved[:, 0] += x[:, 0] * p[0][:, 0]
    moved[:, 1:] += x[:, :-1] * p[2][:, :-1]
    moved[:, -1] += x[:, -1] * p[2][:, -1]
    return (model.traffic_T @ moved.reshape(C, -1)).reshape(x.shape)


def _summed_reward(model: RoadModel, table: np.ndarray) -> np.ndarray:
    """Expected immediate reward with all features weighted one, (C, L, N)."""
    return model.policy_features(table).sum(axis=-1)


def _stationary_layer0(model: RoadModel, pis, tol: float, max_laps: int) -> np.ndarray:
    """Long-run distributions on row 0 (C, L, m) of the lap chains of ``m`` policies, each
    normalised to sum to 1: the fixed point ``x = Lap(x)`` reached from the
    start. ``pis`` (N, 3, C, L, m): per row the action blocks (:func:`action_blocks`). Solved as
    ``(I - Lap) z = Lap(rho) - rho``, ``x = rho + z`` by GMRES (power
    iteration converges slowly when a policy rarely leaves a lane), then polished with the lazy
    chain ``x <- (x + Lap(x)) / 2``: the lap chain can be periodic, and plain laps would then
    stop at one phase (as :meth:`RoadModel.stationary_distribution`)."""
    from scipy.sparse.linalg import LinearOperator, gmres

    C, L, N = model.shape
    m = pis[0].shape[-1]
    rho = np.repeat(model.start[:, :, 0][:, :, None], m, axis=2)

    def lap(x):
        for n in range(N):
            x = _forward_many(model, x, pis[n])
        return x

    def matvec(v):
        v = v.reshape(C, L, m)
        return (v - lap(v)).ravel()

    op = LinearOperator((C * L * m,) * 2, matvec=matvec, dtype=np.float64)
    b = (lap(rho) - rho).ravel()
    z, _ = gmres(op, b, rtol=1e-12, atol=0.0, restart=80, maxiter=10)
    x = np.clip(rho + z.reshape(C, L, m), 0.0, None)
    x /= x.sum(axis=(0, 1), keepdims=True)
    for _ in range(max_laps):  # polish / fallback: lazy laps until the change is below tol
        y = 0.5 * (x + lap(x))
        done = np.abs(y - x).sum(axis=(0, 1)).max() < tol
        x = y
        if done:
            break
    return x


def long_run_many(model: RoadModel, tables: np.ndarray, tol: float = 1e-9,
                  max_laps: int = 20_000) -> dict[str, np.ndarray]:
    """Exact long-run per-step rates of ``m`` policies at once on the cyclic road.

    ``tables`` (m, C, L, N, 3). Returns ``reward`` (summed features per step), ``off_paved``
    and ``collisions``, each shape (m,): the same numbers as
    :meth:`RoadModel.long_run_rates`, but with one sparse product per row for all policies.
    """
    tables = np.asarray(tables, dtype=np.float64)
    return long_run_blocks(model, action_blocks(np.moveaxis(tables, 0, -2), 2), tol, max_laps)


def long_run_blocks(model: RoadModel, pis: np.ndarray, tol: float = 1e-9,
                   max_laps: int = 20_000) -> dict[str, np.ndarray]:
    """:func:`long_run_many` for policies given as action blocks ``pis`` (N, 3, C, L, m)."""
    m = pis.shape[-1]
    _C, L, N = model.shape
    x = _stationary_layer0(model, pis, tol, max_laps)
    coll_val = np.where(model.collide, COLLISION_VALUE, NO_COLLISION_VALUE)  # (C, L)
    reward = np.zeros(m)
    off = np.zeros(m)
    coll = np.zeros(m)
    for n in range(N):
        xs = x / N  # (C, L, m)
        for a in range(N_ACTIONS):
            xa = xs * pis[n, a]  # (C, L, m)
            for l in range(L):
                nl = model.next_lane[l, a]
                tv = model.terrain[n, nl]
                mass = xa[:, l].sum(axis=0)
                c = model.collide[:, nl] @ xa[:, l]
                reward += mass * tv + coll_val[:, nl] @ xa[:, l]
                off += mass * (tv <= 0)
                coll += c
        x = _forward_many(model, x, pis[n])
    return {"reward": reward, "off_paved": off, "collisions": coll}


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
    D = pi_rows.shape[0]
    X = np.zeros(r_rows.shape[1:]) if exit_values is None else exit_values
    for j in range(D - 1, -1, -1):
        X = r_rows[j] + model.gamma * _back_many(model, X, pi_rows[j])
    return X


def region_values_alone(model: RoadModel, tables: np.ndarray) -> np.ndarray:
    """Thesis region values (erratum 5): each policy driven alone over the whole road.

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


def _counterfactual(model: RoadModel, rows: np.ndarray, rew: np.ndarray, V: np.ndarray,
                    entries: np.ndarray) -> np.ndarray:
    """:func:`counterfactual_values` on the blocks of :func:`_basis_blocks` (computed once
    per composition: the primitives never change)."""
    D, R = model.region_length, model.n_regions
    N = model.rows
    n = rows.shape[-1]
    exit_rows = (np.arange(R) + 1) * D % N
    X = np.repeat(V[:, :, exit_rows][:, :, :, None], n, axis=3)  # (C, L, R, n)
    for j in range(D - 1, -1, -1):
        X = rew[j] + model.gamma * _back_many(model, X, rows[j])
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
    from ``x0`` (C, L)."""
    from scipy.sparse.linalg import LinearOperator, gmres

    C, L, N = model.shape
    g = model.gamma
    gN = g ** N
    rho = model.start[:, :, 0]

    def lap(x):
        for n in range(N):
            x = _forward_many(model, x, rows[n])
        return x

    def matvec(v):
        v = v.reshape(C, L)
        return (v - gN * lap(v)).ravel()

    op = LinearOperator((C * L, C * L), matvec=matvec, dtype=np.float64)
    x, info = gmres(op, rho.ravel(), x0=None if x0 is None else x0.ravel(), rtol=tol, atol=0.0,
                    restart=60, maxiter=50)
    x = x.reshape(C, L)
    if info != 0:  # not converged: finish by fixed-point iteration (contraction gamma^N)
        for _ in range(100_000):
            new = rho + gN * lap(x)
            done = np.abs(new - x).sum() <= tol * np.abs(new).sum()
            x = new
            if done:
                break
    out = np.empty((N, C, L))
    for n in range(N):
        out[n] = x
        x = g * _forward_many(model, x, rows[n])
    return _rows_last(out)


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
        self.V = None
        self.occ = None
        self.calls = 0
        self.solves = 0
        self.max_error = 0.0

    def _solve(self, pi, rows, rew, values):
        m = self.model
        self.solves += 1
        V = m.evaluate(pi, rew, V0=self.V, tol=self.tol) if values else None
        x0 = None if self.occ is None else self.occ[:, :, 0]
        return V, _occupancy_warm(m, rows, x0, self.tol)

    def update(self, pi: np.ndarray, rows: np.ndarray, rew: np.ndarray, values: bool = True
               ) -> tuple[np.ndarray | None, np.ndarray]:
        """Values (C, L, N) (None unless ``values``) and discounted occupancy (C, L, N) of
        the road policy ``pi`` (C, L, N, 3) (``rows``: its action blocks (N, 3, C, L)) with
        immediate rewards ``rew`` (C, L, N)."""
        m = self.model
        C, L, N = m.shape
        g = m.gamma
        gN = g ** N
        factor = gN / (1.0 - gN)
        self.calls += 1
        if self.occ is None or self.calls % self.resolve_every == 0 or (
                values and self.V is None):
            self.V, self.occ = self._solve(pi, rows, rew, values)
            return self.V, self.occ
        err = 0.0
        V = self.V if values else None
        rew_rows = np.ascontiguousarray(rew.transpose(2, 0, 1)) if values else None
        for _ in range(self.sweeps if values else 0):
            new = np.empty((N, C, L))
            v = V[:, :, 0]
            for n in range(N - 1, -1, -1):
                v = rew_rows[n] + g * _back_many(m, v, rows[n])
                new[n] = v
            new = _rows_last(new)
            change = float(np.abs(new - V).max()) / max(1.0, float(np.abs(new).max()))
            V = new
        if values:
            err = change * factor
        occ = self.occ
        rho = m.start[:, :, 0]
        for _ in range(self.sweeps):
            new = np.empty((N, C, L))
            x = occ[:, :, 0]
            for n in range(N):
                new[n] = x
                x = g * _forward_many(m, x, rows[n])
            new[0] = rho + x
            new = _rows_last(new)
            change = float(np.abs(new - occ).sum()) / float(new.sum())
            occ = new
        err = max(err, change * factor)
        if err > self.track_tol:
            self.V, self.occ = self._solve(pi, rows, rew, values)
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
# Monte Carlo region values (thesis Appendix B ``simulate``, without erratum 7)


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
    x = rec.terrain.astype(float) + np.where(rec.collision, COLLISION_VALUE, NO_COLLISION_VALUE)
    g = gamma ** (np.arange(steps) % D)
    x = x * g[:, None]
    E = x.shape[1]
    sums = np.array([(x * (rec.region == r)).sum() / E for r in range(R)])
    per = steps / R
    return (sums + per) / (2.0 * per)


# ---------------------------------------------------------------------------------------------
# Exact assignment search (beyond the thesis)


@dataclass
class AssignmentResult:
    """Output of :func:`assign_primitives`.

    assignment    (S,) the primitive driven in each segment (index into the basis)
    segment_rows  rows per segment: D (one primitive per region) or 1 (per row)
    reward        exact long-run reward per step of the assigned composite
    start         where the search started: "given" or a primitive's index as "all:<i>"
    start_reward  the exact long-run reward per step of that start
    evaluations   exact long-run evaluations (one per candidate composite)
    sweeps        passes over the segments (the last one changes nothing)
    seconds       wall time
    """

    assignment: np.ndarray
    segment_rows: int
    reward: float
    start: str
    start_reward: float
    evaluations: int
    sweeps: int
    seconds: float

    def row_assignment(self, rows: int) -> np.ndarray:
        """(rows,) the primitive driven in each road row."""
        return np.repeat(self.assignment, self.segment_rows)[:rows]

    def policy(self, basis: list[Policy], rows: int, name: str = "composite-assigned"
               ) -> Policy:
        """The composite (C, L, rows, 3): row n drives primitive ``row_assignment[n]``'s table
        at its row ``n mod D``."""
        return assigned_policy(basis, self.row_assignment(rows), name)


def assigned_policy(basis: list[Policy], row_assignment: np.ndarray,
                    name: str = "composite-assigned") -> Policy:
    """A road policy (C, L, N, 3) that drives primitive ``row_assignment[n]`` in row ``n``
    (its own row ``n mod D``); ``row_assignment`` (N,) indices into ``basis``."""
    ra = np.asarray(row_assignment, dtype=np.int64)
    N = ra.shape[0]
    tables = [p.on_rows(N) for p in basis]
    out = np.empty_like(tables[0])
    for n, i in enumerate(ra):
        out[:, :, n] = tables[i][:, :, n]
    return Policy(out, name, {"row_assignment": ra.tolist()})


def assign_primitives(model: RoadModel, basis: list[Policy], segment_rows: int | None = None,
                      start: np.ndarray | None = None, tol: float = 1e-9,
                      max_sweeps: int = 50) -> AssignmentResult:
    """Exact search for one primitive per segment that maximises the long-run reward per step
    (the features summed with equal weights, as the evaluation scores it; docs/model.md
    section 5), by coordinate ascent on the exact road model.

    ``basis``: primitives of period D; ``segment_rows`` rows per segment (default D: one
    primitive per region; 1: per row, finer than thesis Algorithm 3's regions, which cannot
    follow a band that moves every row); ``start`` (S,) a start assignment (e.g. the purified
    composition's). The search starts from the best of ``start`` and every primitive driven on
    the whole road, then changes one segment at a time to the primitive that helps most, each
    candidate evaluated exactly (:func:`long_run_blocks`, all candidates of a segment in one
    batch), until a whole sweep changes nothing. The result is at least as good as each
    primitive alone and as ``start``, by construction."""
    import time

    t0 = time.perf_counter()
    D, N = model.region_length, model.rows
    seg = D if segment_rows is None else int(segment_rows)
    if seg < 1 or N % seg:
        raise ValueError(f"segment_rows {seg} must divide the road's {N} rows")
    n = len(basis)
    if n < 1:
        raise ValueError("the basis is empty")
    for p in basis:
        if p.period != D:
            raise ValueError(f"primitive {p.name!r} has period {p.period}, expected {D}")
    S = N // seg
    # each primitive's action blocks (D, 3, C, L): candidate composites are assembled from them
    blocks = np.stack([action_blocks(p.table, 2) for p in basis])  # (n, D, 3, C, L)
    row_of = np.arange(N) % D
    evaluations = 0

    def rewards(assignments: list[np.ndarray]) -> np.ndarray:
        nonlocal evaluations
        ra = np.stack([np.repeat(a, seg) for a in assignments], axis=-1)  # (N, m)
        pis = blocks[ra, row_of[:, None]]  # (N, m, 3, C, L)
        pis = np.ascontiguousarray(np.moveaxis(pis, 1, -1))  # (N, 3, C, L, m)
        evaluations += ra.shape[1]
        return long_run_blocks(model, pis)["reward"]

    starts = [np.full(S, i, dtype=np.int64) for i in range(n)]
    labels = [f"all:{i}" for i in range(n)]
    if start is not None:
        st = np.asarray(start, dtype=np.int64)
        if st.shape != (S,) or st.min() < 0 or st.max() >= n:
            raise ValueError(f"start must be {S} indices into the basis, got {st.tolist()}")
        starts.append(st)
        labels.append("given")
    r0 = rewards(starts)
    best = int(np.argmax(r0))
    current, value = starts[best].copy(), float(r0[best])
    start_label, start_value = labels[best], value
    sweeps = 0
    changed = n > 1
    while changed and sweeps < max_sweeps:
        sweeps += 1
        changed = False
        for s_ in range(S):
            others = [i for i in range(n) if i != current[s_]]
            cands = []
            for i in others:
                c = current.copy()
                c[s_] = i
                cands.append(c)
            r = rewards(cands)
            j = int(np.argmax(r))
            if r[j] > value + tol:
                current, value, changed = cands[j], float(r[j]), True
    return AssignmentResult(current, seg, value, start_label, start_value, evaluations, sweeps,
                            time.perf_counter() - t0)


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
    if res.status != 0:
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
    step_size    "tuned" (default): per region Hedge's ``eta = sqrt(8 ln n / T)`` divided by
                 the largest spread ``max_i G - min_i G`` of that region's gains so far (the
                 step Hedge's bound asks for when the gains span that range, as MWAL's tuned
                 step); "thesis": ``beta = 1 / (1 + sqrt(2 ln n / T))`` (thesis Algorithm 3),
                 which barely moves the weights in 1,000 iterations
    assign_rows  beside Hedge, the exact assignment search also runs with one primitive per
                 row (``lanegame compose --assign-rows``; :func:`assign_primitives`)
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
    step_size: str = "tuned"
    assign_rows: bool = False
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
        if self.step_size not in STEP_SIZES:
            raise ValueError(f"step_size must be one of {STEP_SIZES}")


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
    tuned = cfg.step_size == "tuned"
    eta = math.sqrt(8.0 * math.log(n) / T) if n > 1 else 0.0
    eta_nat = math.sqrt(8.0 * math.log(Mn) / T) if Mn > 1 else 0.0
    spread = np.zeros(R)  # largest gain spread seen per region (tuned step)
    spread_nat = np.zeros(R)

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
            b = beta
            if tuned:
                spread[r] = max(spread[r], float(G.max() - G.min()), 1e-12)
                b = math.exp(-min(eta / spread[r], 700.0))  # beta > 0 even for equal gains
            new_w = hedge_update(w[r], G, b)
            if Mn > 1:
                Gn = np.clip((cfg.gain_scale * (comp_vals[r] - v_comp) + 2.0) / 4.0, 0.0, 1.0)
                bn = beta_nat
                if tuned:
                    spread_nat[r] = max(spread_nat[r], float(Gn.max() - Gn.min()), 1e-12)
                    bn = math.exp(-min(eta_nat / spread_nat[r], 700.0))
                # nature minimises: a process under which the composite does well loses weight
                q[r] = hedge_update(q[r], Gn, bn)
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
