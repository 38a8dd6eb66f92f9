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
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from ..grid import operators as ops
from ..grid.model import RoadModel
from ..grid.operators import action_blocks
from ..grid.space import Policy, mix_policies
from .hedge import hedge_regret_bound, hedge_update, thesis_beta
from .region_values import (
    _basis_blocks,
    _composite_local_values,
    _counterfactual,
    _entries,
    _ExactComposite,
    _mc_region_values,
    _mix_rewards,
    _mix_rows,
    _summed_reward,
    counterfactual_values,
    counterfactual_values_full,
    grid_sampler,
    region_values_alone,
)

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
# Batched layer operators: several value arrays (or distributions) at once, one sparse product.
# They live in lanegame.grid.operators (the one home of the exact numerics); the composition's
# older names for them stay importable here.

_back_many = ops.back  # (C, L, ...) values on the next layer, blocks (3, C, L, ...)
_forward_many = ops.forward  # its transpose: distributions pushed one step
_stationary_layer0 = ops.stationary_layer0  # long-run row-0 distributions (C, L, m)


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

    iterator: Iterable[int] = range(T)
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
                # update; it cancels in the agent's update (docs/model.md section 6, item 6)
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
