"""The exact Markov model of the thesis road (docs/model.md section 1.6, "the exact model").

Rows are spawned independently: empty with probability ``1 - p``, a car in lane ``l`` with
probability ``p w_l``. Given the current observation each unseen row is independently empty or
holds a car in one of the lanes whose nearest car is nearer the agent than that row, so the
observation process is an exact Markov chain. Traffic is exogenous, so

    P(s' | s, a) = P_traffic(c' | c) [lane' = clamp(lane + a - 1)] [row' = row + 1 mod N].

``P_traffic`` (C x C, sparse) is stored once; the agent's part is applied as index maps and a
shift along the rows. Value arrays are config-major, ``V[config, lane, row]``, shape
(C, L, N), so that the sparse product reads contiguous rows.

:class:`RoadModel` holds the model's arrays and the full-array Bellman backups the planners
use; exact evaluation, occupancies, long-run and finite-drive rates are the batched operators
of :mod:`lanegame.grid.operators` (the one home of those numerics, shared with the
composition), applied to one policy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

# the submodule by its full name: ``from . import operators`` would read as importing the
# package, which imports this module
import lanegame.grid.operators as ops

from .space import (
    N_ACTIONS,
    CarSpace,
    Policy,
    car_space,
    collision_value,
    next_lane_map,
)

GAMMA = 0.99


def traffic_matrix(space: CarSpace, spawn_probability: float,
                   lane_weights: np.ndarray | None = None) -> sp.csr_matrix:
    """``P_traffic[c, c']``, shape (C, C), CSR: one time step of traffic (steps 1-2 of
    docs/model.md section 1.2) for the observed nearest-car configurations.

    Cars in rows 1..D-1 move one row nearer. The car in row D (at most one) leaves, and the next
    car in its lane is revealed: hidden row ``r`` (not another lane's nearest row) holds a car in
    that lane with probability ``p w_k / ((1-p) + p sum_{j: c_j > r} w_j)``, independently per
    row. Then a car spawns in row 1 of lane ``j`` with probability ``p w_j``; it is seen only if
    lane ``j`` is otherwise empty.
    """
    return _traffic_matrix_cached(space.lanes, space.depth, float(spawn_probability),
                                  _weights_key(space.lanes, lane_weights))


def _weights_key(lanes: int, lane_weights: np.ndarray | None) -> tuple[float, ...]:
    w = np.ones(lanes) if lane_weights is None else np.asarray(lane_weights, dtype=np.float64)
    if w.shape != (lanes,) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError(f"lane_weights must be {lanes} non-negative numbers, not all zero")
    return tuple((w / w.sum()).tolist())


@lru_cache(maxsize=32)
def _traffic_matrix_cached(lanes: int, depth: int, p: float, weights: tuple[float, ...]
                           ) -> sp.csr_matrix:
    # the weights arrive as a tuple so that lru_cache can hash them
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"spawn probability must be in [0, 1], got {p}")
    space = car_space(lanes, depth)
    w = np.asarray(weights)
    D = depth
    configs = space.configs.astype(np.int64)
    powers = space.powers
    spawn = np.concatenate([[1.0 - p], p * w])  # outcome 0: no car; 1+j: car in lane j
    rows_i, cols_i, vals = [], [], []
    for ci, c in enumerate(configs):
        moved = np.where((c >= 1) & (c < D), c + 1, 0)
        leaving = np.flatnonzero(c == D)
        # Reveal distribution for the lane whose car leaves: list of (new row or 0, prob).
        if leaving.size:
            k = int(leaving[0])
            reveal: list[tuple[int | None, float]] = []
            none_left = 1.0
            occupied = set(c[c > 0].tolist())
            for r in range(D - 1, 0, -1):  # nearest hidden row first
                if r in occupied:
                    continue
                allowed = w[c > r].sum()
                denom = (1.0 - p) + p * allowed
                q = p * w[k] / denom if denom > 0 else 0.0
                if q > 0:
                    reveal.append((r + 1, none_left * q))
                    none_left *= 1.0 - q
            reveal.append((0, none_left))
        else:
            k = -1
            reveal = [(None, 1.0)]
        for new_row, pr in reveal:
            if pr <= 0:
                continue
            base = moved.copy()
            if k >= 0:
                base[k] = new_row
            for outcome, ps in enumerate(spawn):
                if ps <= 0:
                    continue
                nxt = base
                if outcome > 0 and base[outcome - 1] == 0:
                    nxt = base.copy()
                    nxt[outcome - 1] = 1
                rows_i.append(ci)
                cols_i.append(space.lookup[int(nxt @ powers)])
                vals.append(pr * ps)
    C = space.size
    P = sp.csr_matrix((vals, (rows_i, cols_i)), shape=(C, C))
    P.sum_duplicates()
    P.eliminate_zeros()
    P.sort_indices()
    return P


@dataclass(frozen=True, eq=False)
class RoadModel:
    """The exact MDP of a road (or of one region): the model contract the learners see.

    Arrays are config-major so that the sparse traffic product reads contiguous rows.
    Shapes with L lanes, N rows, C car configurations, k = L + 1 features:
      terrain      (N, L)     terrain value of each cell
      traffic      (C, C)     CSR ``P_traffic[c, c']``; ``traffic_T`` is its transpose (CSR)
      next_lane    (L, 3)     lane after each action
      collide      (C, L)     bool: a car in row D of lane l (a collision if the agent ends there)
      start        (C, L, N)  start distribution: lane uniform, row 0, after the first spawn
      gamma        discount (thesis 0.99)
    Value arrays are ``V[config, lane, row]`` (C, L, N); Q and policy tables add a trailing
    action axis (C, L, N, 3). A state's flat index is ``(config * L + lane) * N + row``.
    """

    terrain: np.ndarray
    region_length: int
    spawn_probability: float
    lane_weights: np.ndarray
    gamma: float = GAMMA
    name: str = "road"
    space: CarSpace = field(init=False, repr=False)
    traffic: sp.csr_matrix = field(init=False, repr=False)
    traffic_T: sp.csr_matrix = field(init=False, repr=False)
    next_lane: np.ndarray = field(init=False, repr=False)
    next_row: np.ndarray = field(init=False, repr=False)
    collide: np.ndarray = field(init=False, repr=False)
    start: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        terrain = np.asarray(self.terrain, dtype=np.float64)
        L, N = terrain.shape[1], terrain.shape[0]
        if N % self.region_length:
            raise ValueError(f"{N} rows is not a multiple of the region length")
        space = car_space(L, self.region_length)
        w = np.asarray(_weights_key(L, self.lane_weights))
        P = traffic_matrix(space, self.spawn_probability, w)
        collide = space.configs == self.region_length
        start = np.zeros((space.size, L, N))
        start[:, :, 0] = P[space.empty].toarray().ravel()[:, None] / L
        for name, value in (("terrain", terrain), ("lane_weights", w), ("space", space),
                            ("traffic", P), ("traffic_T", P.T.tocsr()),
                            ("next_lane", next_lane_map(L)),
                            ("next_row", (np.arange(N) + 1) % N), ("collide", collide),
                            ("start", start)):
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def from_road(cls, road, gamma: float = GAMMA, spawn_probability: float | None = None,
                  lane_weights=None) -> RoadModel:
        """Model of a :class:`lanegame.scenarios.Road`, optionally with other traffic."""
        return cls(road.terrain, road.region_length,
                   road.spawn_probability if spawn_probability is None else spawn_probability,
                   road.lane_weights if lane_weights is None else lane_weights,
                   gamma, road.name)

    # -- sizes ------------------------------------------------------------------------------
    @property
    def lanes(self) -> int:
        return self.terrain.shape[1]

    @property
    def rows(self) -> int:
        return self.terrain.shape[0]

    @property
    def n_regions(self) -> int:
        return self.rows // self.region_length

    @property
    def n_configs(self) -> int:
        return self.space.size

    @property
    def n_states(self) -> int:
        return self.lanes * self.rows * self.n_configs

    @property
    def n_features(self) -> int:
        return self.lanes + 1

    @property
    def shape(self) -> tuple[int, int, int]:
        """(C, L, N): the shape of a value array."""
        return (self.n_configs, self.lanes, self.rows)

    # -- features ---------------------------------------------------------------------------
    def _collision_values(self) -> np.ndarray:
        return collision_value(self.collide)  # (C, L)

    def step_features(self) -> np.ndarray:
        """``phi[c, l, n, a, j]``, shape (C, L, N, 3, k): the features of taking ``a`` in state
        ``(c, l, n)``. Dense and large; prefer :meth:`reward` and :meth:`features_of`."""
        C, L, N = self.shape
        phi = np.zeros((C, L, N, N_ACTIONS, L + 1))
        coll = self._collision_values()
        for a in range(N_ACTIONS):
            for l in range(L):
                nl = self.next_lane[l, a]
                phi[:, l, :, a, nl] = self.terrain[None, :, nl]
                phi[:, l, :, a, L] = coll[:, nl, None]
        return phi

    def reward(self, weights: np.ndarray) -> np.ndarray:
        """``R[c, l, n, a] = w . phi(s, a)``, shape (C, L, N, 3), for ``weights`` (k,)."""
        w = np.asarray(weights, dtype=np.float64)
        L = self.lanes
        coll = self._collision_values() * w[L]  # (C, L)
        lane_val = self.terrain * w[:L][None, :]  # (N, L)
        nl = self.next_lane  # (L, 3)
        # R[c, l, n, a] = lane_val[n, nl[l, a]] + coll[c, nl[l, a]]
        return np.ascontiguousarray(lane_val.T[nl].transpose(0, 2, 1)[None, :, :, :]
                                    + coll[:, nl][:, :, None, :])

    # -- one Bellman backup (the planner's greedy step; the layer operators are in ops) -----
    def q_values(self, V: np.ndarray, R: np.ndarray) -> np.ndarray:
        """One Bellman backup: ``Q[c, l, n, a] = R + gamma EV[c, next_lane[l, a], n]``."""
        C, L, N = self.shape
        flat = self.__dict__.get("_flat_successor")
        if flat is None:  # flat[l, n, a] = column of (next_lane[l, a], next_row[n])
            flat = (self.next_lane[:, None, :] * N + self.next_row[None, :, None])
            object.__setattr__(self, "_flat_successor", flat)
        Q = np.take(self.traffic @ V.reshape(C, L * N), flat, axis=1)
        Q *= self.gamma
        Q += R
        return Q

    # -- exact evaluation (lanegame.grid.operators; docs/model.md section 1.6) ---------------
    # The row advances deterministically, so the chain is a cycle of N layers (one per row);
    # exact evaluation solves the lap operator's fixed point on the row-0 layer and fills in
    # the other rows by one pass.
    def blocks(self, policy: Policy | np.ndarray) -> np.ndarray:
        """A policy's action blocks on this road, (N, 3, C, L) (the layout the operators read:
        :func:`lanegame.grid.operators.action_blocks`)."""
        return ops.action_blocks(self.table(policy), 2)

    def evaluate(self, policy: Policy | np.ndarray, rewards: np.ndarray,
                 V0: np.ndarray | None = None, tol: float = 1e-12) -> np.ndarray:
        """Exact discounted values ``V = sum_t gamma^t P_pi^t r`` on the cyclic road.

        ``rewards`` (C, L, N[, m]) expected immediate reward under the policy (e.g.
        ``(pi * R).sum(-1)``, or :meth:`policy_features` for m = k features at once).
        Returns V with the same shape as ``rewards``. ``V0`` warm-starts the solver
        (:func:`lanegame.grid.operators.evaluate`)."""
        return ops.evaluate(self, self.blocks(policy), rewards, tol, V0)

    def occupancy(self, policy: Policy | np.ndarray, start: np.ndarray | None = None,
                  tol: float = 1e-12, start_row: int = 0) -> np.ndarray:
        """Discounted state occupancy ``d(s) = sum_t gamma^t P(s_t = s)``, shape (C, L, N),
        for a start distribution ``start`` (C, L) on row ``start_row`` (default: the model's
        start: lane uniform, row 0, after the first spawn). Sums to ``1 / (1 - gamma)``
        (:func:`lanegame.grid.operators.occupancy`)."""
        rho = self.start[:, :, 0] if start is None else np.asarray(start, dtype=np.float64)
        return ops.occupancy(self, self.blocks(policy), rho, tol, start_row=start_row)

    def feature_expectations(self, policy: Policy | np.ndarray,
                             occupancy: np.ndarray | None = None) -> np.ndarray:
        """Exact ``mu(pi) = E[sum_t gamma^t phi_t]``, shape (k,)."""
        pi = self.table(policy)
        d = self.occupancy(pi) if occupancy is None else occupancy
        return self.features_of(d[..., None] * pi)

    def stationary_distribution(self, policy: Policy | np.ndarray, tol: float = 1e-13,
                                max_laps: int = 100_000) -> np.ndarray:
        """Long-run state distribution of a drive from the start, shape (C, L, N), sums to 1:
        the row-0 layer's long-run distribution of the lap chain
        (:func:`lanegame.grid.operators.stationary_layer0`: GMRES, polished by the lazy chain,
        which also handles periodic lap chains) spread over the rows with one more lap (mass
        1/N per row)."""
        blocks = self.blocks(policy)
        x = ops.stationary_layer0(self, blocks[..., None], tol, max_laps)[..., 0]
        out = np.empty(self.shape)
        for n in range(self.rows):
            out[:, :, n] = x / self.rows
            x = ops.forward(self, x, blocks[n])
        return out

    def finite_horizon(self, policy: Policy | np.ndarray, steps: int) -> dict:
        """Exact expectations of a drive of ``steps`` steps from the start (what one simulated
        episode estimates): ``features`` (k,) the truncated discounted sums
        ``E sum_{t<T} gamma^t phi_t``, and per-step averages over the drive: ``rates`` (k,),
        ``off_paved``, ``collisions``, ``lane_share`` (L,), ``lane_off_paved`` (L,) and
        ``lane_collisions`` (L,) (per step, split by the lane the step ends in)."""
        blocks = self.blocks(policy)
        N, L = self.rows, self.lanes
        mass = np.zeros((steps, L))
        coll = np.zeros((steps, L))
        x = self.start[:, :, 0].copy()
        for t in range(steps):
            moved = ops.move(x, blocks[t % N])
            mass[t], coll[t] = ops.tally(self, moved)
            x = ops.traffic_step(self, moved)
        tl = ops.Tally(np.arange(steps) % N, mass, coll)
        per = ops.rates(self, tl)
        T = float(steps)
        return {"features": ops.rates(self, tl, self.gamma ** np.arange(steps))["features"],
                "rates": per["features"] / T, "off_paved": float(per["off_paved"]) / T,
                "collisions": float(per["collisions"]) / T, "lane_share": per["lane_share"] / T,
                "lane_off_paved": per["lane_off_paved"] / T,
                "lane_collisions": per["lane_collisions"] / T}

    def long_run_rates(self, policy: Policy | np.ndarray) -> dict:
        """Exact per-step rates on the cyclic road (docs/model.md section 5.3): ``off_paved``
        (steps ending on an off-paved cell, :func:`lanegame.road.off_paved`), ``collisions``,
        ``reward`` (the features summed with equal weights, per step), ``lane_share`` (L,)
        and ``features`` (k,), each per step (:func:`lanegame.grid.operators.long_run_rates`
        with the tolerances of :meth:`stationary_distribution`)."""
        r = ops.long_run_rates(self, self.blocks(policy)[..., None], tol=1e-13,
                               max_laps=100_000)
        return {"off_paved": float(r["off_paved"][0]), "collisions": float(r["collisions"][0]),
                "reward": float(r["reward"][0]), "lane_share": r["lane_share"][:, 0],
                "features": r["features"][:, 0]}

    def features_of(self, x: np.ndarray) -> np.ndarray:
        """``sum_{s,a} x(s, a) phi(s, a)`` for a state-action measure ``x`` (C, L, N, 3).
        With ``x`` the discounted occupancy this is ``mu``; with the stationary measure it is
        the per-step feature rate."""
        L = self.lanes
        mu = np.zeros(L + 1)
        coll = self._collision_values()
        for a in range(N_ACTIONS):
            for l in range(L):
                nl = self.next_lane[l, a]
                xa = x[:, l, :, a]  # (C, N)
                mu[nl] += xa.sum(axis=0) @ self.terrain[:, nl]
                mu[L] += xa.sum(axis=1) @ coll[:, nl]
        return mu

    def policy_features(self, pi: np.ndarray) -> np.ndarray:
        """Expected immediate features under ``pi``: shape (C, L, N, k)."""
        C, L, N = self.shape
        out = np.zeros((C, L, N, L + 1))
        coll = self._collision_values()
        for a in range(N_ACTIONS):
            for l in range(L):
                nl = self.next_lane[l, a]
                p = pi[:, l, :, a]
                out[:, l, :, nl] += p * self.terrain[None, :, nl]
                out[:, l, :, L] += p * coll[:, nl, None]
        return out

    def table(self, policy) -> np.ndarray:
        """A policy's table on this road's rows, shape (C, L, N, 3)."""
        if isinstance(policy, Policy):
            return policy.on_rows(self.rows)
        t = np.asarray(policy)
        if t.shape != self.shape + (N_ACTIONS,):
            raise ValueError(f"policy table shape {t.shape} does not fit the model {self.shape}")
        return t

    def region(self, r: int) -> RoadModel:
        """The model of region ``r`` alone (a basis road), with the same traffic."""
        D = self.region_length
        return RoadModel(self.terrain[r * D:(r + 1) * D], D, self.spawn_probability,
                         self.lane_weights, self.gamma, f"{self.name}[{r + 1}]")
