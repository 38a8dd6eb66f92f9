"""Phase 2: strategy composition (thesis Algorithm 3, Appendix B; docs/model.md section 4).

A road of ``R`` regions (``D`` rows each) and a basis of ``n`` stationary primitive policies.
One weight vector ``w_r`` on the simplex over the basis per region, starting uniform; the
composite acts in region ``r`` with the per-state mixture ``sum_i w_r(i) pi_i(a|s)``. Each
iteration values every region under the composite and under each primitive and applies Hedge
(:func:`lanegame.learning.hedge.hedge_update`, the same update MWAL uses) with the thesis's
(Appendix B) gain ``G_r(i) = ((V_r(composite) - V_r(pi_i)) + 2) / 4`` and
``beta = 1 / (1 + sqrt(2 ln n / T))`` (docs/model.md section 6, item 4: the text's
``(dV + 1) / 2`` is not used).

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

- ``"thesis"``: policy ``i`` driven alone over the whole road (docs/model.md section 6, item 5:
  its value in region ``r`` depends on where that policy itself left the agent). These never
  change, so they are computed once; ``V(composite)`` cancels in Hedge (docs/model.md
  section 6, item 6).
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

The game against nature (thesis 3.4; made real here, docs/model.md section 6, item 6): nature
chooses among traffic processes (:func:`nature_processes`: spawn probability 0.3/0.5/0.7 x a
lane distribution).
``nature="random"`` is the thesis's one fixed process (the road's own traffic). With
``nature="adversarial"`` each region is a matrix game ``M_r[i, j]`` (value of primitive ``i``
in region ``r`` under process ``j``); both players run Hedge (nature minimises), and the
result is checked against the exact game value of the final matrix from a linear program
(:func:`solve_matrix_game_lp`, HiGHS).

Values come from the exact road model (``solver="exact"``) or from Monte Carlo with the
thesis's settings (``solver="mc"``: 100 episodes of 50 steps per valuation, common random
numbers across the policies of one iteration).

:class:`CompositionSolver` plays Algorithm 3 one Hedge round at a time (``step()``,
``iteration``, ``result()``); :func:`compose` is its loop. The module is a little over 600
lines on purpose: the solver, its config and result types and the two refreshes of the region
values it steps (exact and Monte Carlo, with the mixture of the primitives under the weights
that they share) read one another's fields; the region values themselves are in
:mod:`lanegame.learning.region_values`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from ..grid import operators as ops
from ..grid.model import RoadModel
from ..grid.operators import action_blocks
from ..grid.space import N_ACTIONS, Policy, mix_policies
from .assignment import AssignmentResult, assign_primitives, assigned_policy
from .games import solve_matrix_game_lp, solve_matrix_game_mw
from .hedge import COMPOSITION_STEP_SIZES as STEP_SIZES
from .hedge import hedge_update, thesis_beta
from .planning import (
    COLLISION_BUDGET,
    COLLISION_WEIGHT,
    SOLVERS,
    check_collision_budget,
    check_collision_weight,
)
from .region_values import (
    ExactComposite,
    basis_blocks,
    composite_local_values,
    counterfactual_from_blocks,
    counterfactual_values,
    counterfactual_values_full,
    grid_sampler,
    mc_region_values,
    region_entries,
    region_values_alone,
    summed_reward,
)

__all__ = [
    "AssignmentResult", "assign_primitives", "assigned_policy",
    "CompositionConfig", "CompositionResult", "CompositionSolver", "TrafficProcess",
    "action_blocks", "compose",
    "counterfactual_values", "counterfactual_values_full", "grid_sampler", "long_run_blocks",
    "long_run_many", "nature_processes", "region_values_alone", "solve_matrix_game_lp",
    "solve_matrix_game_mw",
]

VALUES = ("thesis", "counterfactual")
NATURES = ("random", "adversarial")
SCHEDULES = ("fixed", "drift", "geometric")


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
    refresh_schedule  "fixed" (default): a refresh every ``refresh_every`` iterations;
                 "drift": at those iterations only while some region's weights have moved
                 by more than ``refresh_drift`` (L1) since the last refresh, and at least
                 every ``refresh_max_gap`` iterations; "geometric": gaps ``refresh_every``
                 growing by the factor ``refresh_growth`` (docs/model.md section 4.2, the
                 regret of stale values)
    refresh_drift  L1 movement of a region's weights that makes a "drift" refresh due
    refresh_max_gap  longest gap between "drift" refreshes, in iterations
    refresh_growth  growth of the "geometric" gaps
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
    collision_weight  the factor on ``no_collision`` in the reward of the state-level
                 composites and the oracle (docs/model.md section 4.9; 1: the equal-weights
                 reward); Hedge and the region assignment keep the thesis's reward
    collision_budget  collisions per step: each of those policies whose exact long-run
                 collision rate exceeds it is computed again with the weight doubled (up to
                 :data:`lanegame.learning.planning.MAX_COLLISION_WEIGHT`); None: the weight
                 alone
    """

    iterations: int = 1000
    values: str = "counterfactual"
    nature: str = "random"
    solver: str = "exact"
    mc_episodes: int = 100
    mc_steps: int = 50
    tol: float = 1e-8
    refresh_every: int = 10
    refresh_schedule: str = "fixed"
    refresh_drift: float = 1e-3
    refresh_max_gap: int = 100
    refresh_growth: float = 1.2
    sweeps: int = 2
    track_tol: float = 5e-2
    resolve_every: int = 10
    gain_scale: float = 1.0
    step_size: str = "tuned"
    assign_rows: bool = False
    gamma: float = 0.99
    seed: int = 0
    collision_weight: float = COLLISION_WEIGHT
    collision_budget: float | None = COLLISION_BUDGET

    def __post_init__(self):
        check_collision_weight(self.collision_weight)
        check_collision_budget(self.collision_budget)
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
        if self.refresh_schedule not in SCHEDULES:
            raise ValueError(f"refresh_schedule must be one of {SCHEDULES}")
        if not (self.refresh_drift >= 0 and self.refresh_max_gap >= 1
                and self.refresh_growth >= 1):
            raise ValueError("refresh_drift must be >= 0, refresh_max_gap >= 1 and "
                             "refresh_growth >= 1")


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


@dataclass
class _ExactSetup:
    """The exact solver's arrays, built once per composition: per traffic process ``j`` its
    road model, the primitives' summed step rewards (C, L, N, n), the counterfactual blocks or
    the thesis's values "alone" (n, R, M), and the warm-started composite evaluator."""

    models: list[RoadModel]
    basis_rows: np.ndarray  # (C, L, D, n, 3)
    flat_basis: np.ndarray  # (n, C*L*D*3)
    basis_rew: list[np.ndarray]
    blocks: list[tuple[np.ndarray, np.ndarray]] | None
    alone: np.ndarray | None
    engines: list[ExactComposite]


def _nature_set(road, cfg: CompositionConfig, processes) -> tuple[TrafficProcess, ...]:
    """Nature's processes: given, the road's own traffic (random nature), or the standard set
    (adversarial; :func:`nature_processes`)."""
    if processes is not None:
        return tuple(processes)
    if cfg.nature == "random":
        return (TrafficProcess("road", float(road.spawn_probability),
                               tuple(np.asarray(road.lane_weights).tolist())),)
    return nature_processes(road.lanes)


def _exact_setup(road, basis: list[Policy], cfg: CompositionConfig, processes) -> _ExactSetup:
    D, R = road.region_length, road.n_regions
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
    basis_rew = [np.stack([summed_reward(m, t) for t in tables], axis=-1) for m in models]
    blocks = ([basis_blocks(basis_rows, b, R) for b in basis_rew]
              if cfg.values == "counterfactual" else None)
    alone = (np.stack([region_values_alone(m, tables) for m in models], axis=-1)
             if cfg.values == "thesis" else None)
    engines = [ExactComposite(m, cfg.tol, cfg.track_tol, cfg.resolve_every, cfg.sweeps)
               for m in models]
    return _ExactSetup(models, basis_rows, flat_basis, basis_rew, blocks, alone, engines)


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


def _value_exact(ex: _ExactSetup, w: np.ndarray, cfg: CompositionConfig, D: int,
                 comp_vals: np.ndarray, mats: np.ndarray) -> None:
    """One refresh of the exact region values under the composite of weights ``w`` (R, n):
    fills ``comp_vals`` (R, M) and ``mats`` (R, n, M) in place (docs/model.md section 4.4)."""
    pi = _mix_rows(ex.flat_basis, ex.basis_rows.shape[:3], w)
    rows = action_blocks(pi, 2)  # (N, 3, C, L)
    for j, m in enumerate(ex.models):
        rew = _mix_rewards(ex.basis_rew[j], w, D)
        # thesis values: V(composite) only feeds the game-value curve and nature's
        # update; it cancels in the agent's update (docs/model.md section 6, item 6)
        V, occ = ex.engines[j].update(pi, rows, rew, values=cfg.values == "counterfactual")
        e = region_entries(m, occ)
        comp_vals[:, j] = composite_local_values(m, rows, rew, e)
        if ex.alone is not None:
            mats[:, :, j] = ex.alone[:, :, j].T
        else:
            assert ex.blocks is not None
            rows_j, rew_j = ex.blocks[j]
            adv = counterfactual_from_blocks(m, rows_j, rew_j, V, e)
            mats[:, :, j] = comp_vals[:, j, None] + adv / (2.0 * D)


def _value_mc(road, basis: list[Policy], road_j: list, alone, w: np.ndarray, t: int,
              cfg: CompositionConfig, sampler, comp_vals: np.ndarray, mats: np.ndarray) -> None:
    """One refresh of the Monte Carlo region values (the thesis's settings), in place like
    :func:`_value_exact`; common random numbers within one (iteration, process)."""
    N, R, n = road.rows, road.n_regions, len(basis)
    comp = mix_policies(basis, w, N, name=f"composite:{road.name}")
    for j, rj in enumerate(road_j):
        seed = cfg.seed + 1000 * (t + 1) + j  # common random numbers within (t, j)
        base = mc_region_values(rj, comp, cfg.mc_episodes, cfg.mc_steps, seed,
                                 cfg.gamma, sampler)
        comp_vals[:, j] = base
        if alone is not None:
            mats[:, :, j] = alone[:, :, j].T
            continue
        for r in range(R):
            for i in range(n):
                ws = w.copy()
                ws[r] = 0.0
                ws[r, i] = 1.0
                sw = mix_policies(basis, ws, N)
                v = mc_region_values(rj, sw, cfg.mc_episodes, cfg.mc_steps,
                                      seed, cfg.gamma, sampler)
                mats[r, i, j] = base[r] + (v.sum() - base.sum())


class _Step:
    """Hedge's step for one player on every region: the thesis's fixed ``beta``, or the tuned
    step ``exp(-eta / spread)`` with ``eta = sqrt(8 ln n / T)`` fitted to the largest gain
    spread seen so far in the region (docs/model.md section 4.2)."""

    def __init__(self, n: int, T: int, R: int, tuned: bool):
        self.beta = thesis_beta(n, T) if n > 1 else 1.0
        self.eta = math.sqrt(8.0 * math.log(n) / T) if n > 1 else 0.0
        self.spread = np.zeros(R)
        self.tuned = tuned

    def __call__(self, r: int, G: np.ndarray) -> float:
        if not self.tuned:
            return self.beta
        self.spread[r] = max(self.spread[r], float(G.max() - G.min()), 1e-12)
        return math.exp(-min(self.eta / self.spread[r], 700.0))  # beta > 0 even for equal gains


def _region_games(mats: np.ndarray, payoff: np.ndarray, T: int) -> list[dict]:
    """Per region, the composition's average payoff over the last half of the iterations
    beside the LP value of the final matrix and an MW check (thesis 3.4)."""
    half = T // 2
    games = []
    for r in range(mats.shape[0]):
        lp_value, lp_w = solve_matrix_game_lp(mats[r])
        check = solve_matrix_game_mw(mats[r], T=max(T, 200))
        games.append({"region": r + 1, "mw_value": float(payoff[half:, r].mean()),
                      "lp_value": lp_value, "mw_check": check["value"],
                      "mw_check_bound": check["bound"], "lp_weights": lp_w})
    return games


class CompositionSolver:
    """Thesis Algorithm 3 one Hedge round at a time (as OpenSpiel's solvers are stepped):
    :meth:`step` plays round t (the region values at a refresh, then Hedge for the agent in
    every region and, when nature has a choice, for nature), :attr:`iteration` counts the
    rounds played, :meth:`result` is the composite so far. :func:`compose` (which documents
    the arguments) is ``config.iterations`` steps and :meth:`result`."""

    def __init__(self, road, basis: list[Policy],
                 config: CompositionConfig = CompositionConfig(),
                 names: list[str] | None = None,
                 processes: tuple[TrafficProcess, ...] | None = None, sampler=None):
        self._t0 = time.time()
        cfg = self.config = config
        n = len(basis)
        if n < 1:
            raise ValueError("the basis is empty")
        self.road, self.basis, self.sampler = road, basis, sampler
        self.names = list(names) if names is not None else [p.name for p in basis]
        R, T = road.n_regions, cfg.iterations
        self.processes = _nature_set(road, cfg, processes)
        Mn = len(self.processes)
        self._step_agent = _Step(n, T, R, cfg.step_size == "tuned")
        self._step_nature = _Step(Mn, T, R, cfg.step_size == "tuned")
        self.w = np.full((R, n), 1.0 / n)  # the agent's weights per region
        self.q = np.full((R, Mn), 1.0 / Mn)  # nature's weights per region
        self._W_hist = np.empty((T + 1, R, n))
        self._Q_hist = np.empty((T + 1, R, Mn))
        self._values = np.empty((T, R))
        self._payoff = np.empty((T, R))
        self._exact = (_exact_setup(road, basis, cfg, self.processes)
                       if cfg.solver == "exact" else None)
        self._road_j: list = []
        self._alone = None
        if self._exact is None:
            self._road_j = [road.with_traffic(pr.spawn_probability, np.array(pr.lane_weights))
                            for pr in self.processes]
            if cfg.values == "thesis":
                self._alone = np.stack([
                    np.stack([mc_region_values(rj, p, cfg.mc_episodes, cfg.mc_steps,
                                                cfg.seed + j, cfg.gamma, sampler)
                              for p in basis]) for j, rj in enumerate(self._road_j)], axis=-1)
        self._mats = np.empty((R, n, Mn))
        self._comp_vals = np.empty((R, Mn))  # V_r(composite) under process j, last refresh
        self._refresh = max(1, int(cfg.refresh_every))
        self._last_refresh = 0  # iteration of the last refresh
        self._next_gap = float(self._refresh)  # the geometric schedule's next gap
        self._w_refresh = self.w.copy()  # the weights the values were last refreshed at
        self.refreshes: list[int] = []  # the iterations at which the values were refreshed
        self.iteration = 0

    @property
    def done(self) -> bool:
        """All ``config.iterations`` rounds played."""
        return self.iteration >= self.config.iterations

    def _due(self, t: int) -> bool:
        """Whether the region values are refreshed before round ``t``
        (``config.refresh_schedule``; the first round always)."""
        cfg = self.config
        if t == 0:
            return True
        gap = t - self._last_refresh
        if t == (cfg.iterations - 1) // self._refresh * self._refresh:
            return True  # the fixed schedule's last refresh: the final matrices are current
        if cfg.refresh_schedule == "geometric":
            return gap >= math.ceil(self._next_gap - 1e-9)
        if t % self._refresh:
            return False
        if cfg.refresh_schedule == "fixed" or gap >= cfg.refresh_max_gap:
            return True
        drift = float(np.abs(self.w - self._w_refresh).sum(axis=1).max())
        return drift > cfg.refresh_drift

    def step(self) -> None:
        """Play one round: refresh the region values when due, then Hedge (thesis G)."""
        if self.done:
            raise RuntimeError(f"the composition has played its T = "
                               f"{self.config.iterations} rounds")
        t, cfg, w, q = self.iteration, self.config, self.w, self.q
        mats, comp_vals = self._mats, self._comp_vals
        self._W_hist[t] = w
        self._Q_hist[t] = q
        if not self._due(t):
            pass  # Hedge plays on the latest values (docs/model.md section 4.2)
        else:
            if t:
                self._next_gap *= cfg.refresh_growth
            self._last_refresh = t
            self._w_refresh = w.copy()
            self.refreshes.append(t)
            if self._exact is not None:
                _value_exact(self._exact, w, cfg, self.road.region_length, comp_vals, mats)
            else:
                _value_mc(self.road, self.basis, self._road_j, self._alone, w, t, cfg,
                          self.sampler, comp_vals, mats)
        # Hedge for the agent (thesis G) and, when nature has a choice, for nature
        for r in range(self.road.n_regions):
            v_comp = float(comp_vals[r] @ q[r])
            v_i = mats[r] @ q[r]  # (n,)
            self._values[t, r] = v_comp
            self._payoff[t, r] = float(w[r] @ v_i)
            G = np.clip((cfg.gain_scale * (v_comp - v_i) + 2.0) / 4.0, 0.0, 1.0)
            new_w = hedge_update(w[r], G, self._step_agent(r, G))
            if q.shape[1] > 1:
                Gn = np.clip((cfg.gain_scale * (comp_vals[r] - v_comp) + 2.0) / 4.0, 0.0, 1.0)
                # nature minimises: a process under which the composite does well loses weight
                q[r] = hedge_update(q[r], Gn, self._step_nature(r, Gn))
            w[r] = new_w
        self.iteration += 1

    def result(self) -> CompositionResult:
        """The composite of the current weights and the history of the rounds played so far
        (``weights`` (t + 1, R, n), ``game_values`` (t, R), ... for t = :attr:`iteration`)."""
        t = self.iteration
        if t < 1:
            raise RuntimeError("the composition has played no round yet")
        self._W_hist[t] = self.w
        self._Q_hist[t] = self.q
        games = _region_games(self._mats, self._payoff[:t], t)
        policy = mix_policies(self.basis, self.w, self.road.rows,
                              name=f"composite:{self.road.name}")
        extra = {}
        if self._exact is not None:
            engines = self._exact.engines
            extra = {"exact_solves": sum(e_.solves for e_ in engines),
                     "refreshes": sum(e_.calls for e_ in engines),
                     "max_tracking_error": max(e_.max_error for e_ in engines)}
        return CompositionResult(self.names, tuple(self.processes),
                                 self._W_hist[:t + 1].copy(), self._Q_hist[:t + 1].copy(),
                                 self._values[:t].copy(), self._mats.copy(), games, policy,
                                 time.time() - self._t0, extra)


def compose(road, basis: list[Policy], config: CompositionConfig = CompositionConfig(),
            names: list[str] | None = None, progress: bool = False,
            processes: tuple[TrafficProcess, ...] | None = None, sampler=None
            ) -> CompositionResult:
    """Thesis Algorithm 3 on ``road`` (a :class:`lanegame.scenarios.Road`) with the primitives
    ``basis`` (each a :class:`Policy` of period D or N): ``config.iterations`` rounds of
    :class:`CompositionSolver`. Returns a :class:`CompositionResult`.

    ``processes`` overrides nature's set (default: the road's own traffic for
    ``nature="random"``, :func:`nature_processes` for ``"adversarial"``). ``sampler``
    replaces the grid simulator for ``solver="mc"`` (``sampler(road, policy, episodes, steps,
    seed)`` -> Records (steps, episodes), e.g. a highway-env or SUMO backend)."""
    solver = CompositionSolver(road, basis, config, names, processes, sampler)
    iterator: Iterable[int] = range(config.iterations)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=f"compose {road.name}", unit="it", leave=False)
    for _ in iterator:
        solver.step()
    return solver.result()
