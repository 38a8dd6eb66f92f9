"""State-level composition of the primitives (beyond the thesis; docs/model.md section 4.9).

Thesis Algorithm 3 and the region assignment (:mod:`lanegame.learning.assignment`) choose one
primitive (or one mixture) per region; a band that moves every row cannot be followed so.
Two finer composites, both built from the primitives and the road's exact model only (no
other learning):

- **GPI** (generalised policy improvement; Barreto et al. 2017, "Successor features for
  transfer in reinforcement learning", Theorem 1): a library of policies ``pi_1 .. pi_m`` (the
  primitives and the region composites), each evaluated exactly on the road, ``Q_i(s, a) =
  R_w(s, a) + gamma E[V_i(s') | s, a]``; the composite acts by ``argmax_a max_i Q_i(s, a)``.
  Then ``V^gpi(s) >= max_i V^{pi_i}(s)`` in every state (discounted criterion of ``R_w``).
- **The gate**: a deterministic choice ``k(s)`` of a primitive per state; the composite acts
  as ``pi_{k(s)}(. | s)``. The gate is the optimal policy of the road's MDP restricted, in
  each state, to the primitives' own action distributions, found by policy iteration over
  those ``n`` choices, started from the best (value at the start distribution) of the region
  composites and policy switching (Chang, Givan & Chong 2000: ``k(s) = argmax_i V_i(s)``).
  Every primitive and every region assignment is a gate, so at convergence ``V^gated(s) >=
  V^{pi}(s)`` in every state for each of them; the gate never acts outside the primitives'
  supports.

Both optimise the collision-aware reward ``R_w = sum_j phi_j + (w - 1) phi_no_collision``
(:func:`lanegame.learning.planning.criterion_weights`, ``w`` the config's
``collision_weight``; 1 the equal-weights reward): the equal-weights reward prices a
collision like an off-paved step, so its optimum keeps collisions that buy nothing. Both
guarantees hold for the discounted values of ``R_w`` (gamma = 0.99) on the grid's exact
model; the long-run equal-weights reward per step that the evaluation reports, and the
collision rate, are measured, not guaranteed (docs/model.md section 4.9).

Ties are broken by the region composition's preference (:func:`region_preference`): in
region r the assigned composite's primitive first, then the purified composite's, then the
primitives by their final Hedge weight, so that both composites are deterministic and
reproducible. Cost: one exact evaluation of all library members at once (one sparse product
per layer for all of them), one of policy switching, one per policy-iteration step and one of
the GPI policy; each is linear in the road length (:mod:`lanegame.grid.operators`).

Shapes: C car configurations, L lanes, N road rows, D rows per region, R = N / D regions,
n primitives, m library members; a value array is (C, L, N), a policy table (C, L, N, 3).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..grid import operators as ops
from ..grid.model import RoadModel
from ..grid.space import Policy
from .planning import (
    COLLISION_BUDGET,
    COLLISION_WEIGHT,
    MAX_COLLISION_WEIGHT,
    check_collision_budget,
    check_collision_weight,
    criterion_weights,
    long_run_collisions,
    weight_ladder,
)

__all__ = ["StateCompositionConfig", "StateCompositionResult", "composites_at", "evaluate_many",
           "gate_occupancy", "gate_shares", "region_preference", "state_compositions"]


@dataclass(frozen=True)
class StateCompositionConfig:
    """Settings of :func:`state_compositions`.

    tol             relative GMRES residual of every exact evaluation
    tie_tol         action values within this (absolute, x max(1, |Q|)) count as tied; the
                    tie goes to the preferred member (module docstring). The GPI guarantee
                    then holds to ``tie_tol |Q| / (1 - gamma)``
    improve_tol     policy iteration keeps a state's primitive unless another one improves
                    its value by more than this (relative); it stops when none does
    max_iterations  policy-iteration steps at most
    collision_weight  the factor on the ``no_collision`` feature in the reward both
                    composites optimise (:func:`lanegame.learning.planning.criterion_weights`;
                    docs/model.md section 4.9): 1 is the equal-weights reward the evaluation
                    reports
    collision_budget  collisions per step: a composite whose exact long-run collision rate
                    exceeds it is computed again with the weight doubled, up to
                    ``max_collision_weight`` (:func:`lanegame.learning.planning.
                    weight_ladder`); None: ``collision_weight`` alone
    max_collision_weight  the largest weight the budget's search tries
    """

    tol: float = 1e-12
    tie_tol: float = 1e-12
    improve_tol: float = 1e-10
    max_iterations: int = 100
    collision_weight: float = COLLISION_WEIGHT
    collision_budget: float | None = COLLISION_BUDGET
    max_collision_weight: float = MAX_COLLISION_WEIGHT

    def __post_init__(self):
        if not (self.tol > 0 and self.tie_tol >= 0 and self.improve_tol >= 0):
            raise ValueError("tol must be positive, tie_tol and improve_tol non-negative")
        if self.max_iterations < 1:
            raise ValueError("max_iterations must be at least 1")
        check_collision_weight(self.collision_weight)
        check_collision_budget(self.collision_budget)
        check_collision_weight(self.max_collision_weight)


@dataclass
class StateCompositionResult:
    """Output of :func:`state_compositions`.

    gpi, gated     the two composites, Policy tables (C, L, N, 3) over the road's rows
    members        (m,) the GPI library's names (region composites, then primitives)
    gpi_member     (C, L, N) int: the library member whose action value GPI follows in
                   each state (index into ``members``)
    gate           (C, L, N) int: the primitive the gate drives in each state (index into
                   the basis); where several primitives act identically, the preferred one
    gate_start     the gate's start: a region composite's name or "policy switching"
    iterations     policy-iteration steps (the last one changes nothing)
    evaluations    exact policy evaluations (a library member, a start or an iterate each)
    guarantee      the discounted guarantee as measured: ``min_s (V^c(s) - max_i V_i(s))``
                   for c = gpi (over the library) and gated (over the primitives and the
                   region composites); >= -1e-9 up to the solver's tolerance
    start_values   value at the start distribution of each library member and both
                   composites (discounted; the members' in GPI's reward)
    seconds        wall time of the GPI part, the gate part and the total
    collision_weights  per composite the collision weight of the reward it optimised
    collision_rates    per composite its exact long-run collisions per step
    weights_tried  the collision weights computed (one full composition each)
    """

    gpi: Policy
    gated: Policy
    members: list[str]
    gpi_member: np.ndarray
    gate: np.ndarray
    gate_start: str
    iterations: int
    evaluations: int
    guarantee: dict[str, float]
    start_values: dict[str, float]
    seconds: dict[str, float] = field(default_factory=dict)
    collision_weights: dict[str, float] = field(default_factory=dict)
    collision_rates: dict[str, float] = field(default_factory=dict)
    weights_tried: int = 1


def region_preference(final_weights: np.ndarray, assignment: np.ndarray | None = None
                      ) -> np.ndarray:
    """The region composition's order of the primitives, (R, n) ranks (0 = preferred): in
    region r the region assignment's primitive ``assignment[r]`` first (when given), then
    by the final Hedge weights ``final_weights`` (R, n) (largest first, so the purified
    composite's primitive next), then by basis order."""
    w = np.asarray(final_weights, dtype=np.float64)
    R, n = w.shape
    rank = np.empty((R, n), dtype=np.int64)
    for r in range(R):
        key = [(-w[r, i], i) for i in range(n)]
        order = [i for _, i in sorted(key)]
        if assignment is not None:
            a = int(assignment[r])
            order.remove(a)
            order.insert(0, a)
        rank[r, order] = np.arange(n)
    return rank


def evaluate_many(model: RoadModel, tables, R: np.ndarray, tol: float,
                  V0: np.ndarray | None = None) -> np.ndarray:
    """Exact discounted values of ``m`` policies at once, (C, L, N, m).

    ``tables`` m policy tables (C, L, N, 3) (a sequence, or an array (m, C, L, N, 3)), ``R``
    (C, L, N, 3) the reward of each state and action. The evaluation of
    :func:`lanegame.grid.operators.evaluate` (GMRES on the row-0 layer of the lap operator,
    then one backward pass), with every policy's action blocks side by side so that each
    layer step is one sparse product for all of them; ``V0`` (C, L, N, m) warm-starts it. The
    blocks are filled one policy at a time, so the tables are never stacked a second time."""
    C, L, N = model.shape
    m = len(tables)
    blocks = np.empty((N, 3, C, L, m))  # the layout of lanegame.grid.operators.action_blocks
    rewards = np.empty((C, L, N, m))
    for j, t in enumerate(tables):
        blocks[..., j] = np.moveaxis(t, (2, 3), (0, 1))
        rewards[..., j] = np.einsum("clna,clna->cln", t, R)
    r = np.moveaxis(rewards, 2, 0)  # (N, C, L, m)
    a = ops.back_pass(model, blocks, r, np.zeros_like(r[0]))
    v0 = ops.solve_lap(lambda v: ops.lap_back(model, blocks, v), a, model.gamma ** N, tol,
                       None if V0 is None else V0[:, :, 0])
    V = np.empty_like(rewards)
    ops.back_pass(model, blocks[1:], r[1:], v0, out=np.moveaxis(V, 2, 0)[1:])
    V[:, :, 0] = v0
    return V


def _one_hot(actions: np.ndarray) -> np.ndarray:
    return np.eye(3)[actions]


def _gate_table(prim: np.ndarray, gate: np.ndarray) -> np.ndarray:
    """The gated policy (C, L, N, 3): ``prim[gate[s]][s]`` with ``prim`` (n, C, L, N, 3)."""
    return np.take_along_axis(prim, gate[None, ..., None], axis=0)[0]


def _preferred(values: np.ndarray, rank: np.ndarray, tie_tol: float) -> np.ndarray:
    """Per state the index of the largest of ``values`` (..., k), ties (within ``tie_tol``
    x max(1, |max|)) going to the smallest ``rank`` (..., k)."""
    vmax = values.max(axis=-1, keepdims=True)
    tied = values >= vmax - tie_tol * np.maximum(1.0, np.abs(vmax))
    return np.where(tied, rank, np.iinfo(np.int64).max).argmin(axis=-1)


def _check_composites(model: RoadModel, n: int, region_composites: dict[str, np.ndarray],
                      preference: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The region composites as index arrays (N,) and the preference (R, n), checked."""
    if n < 1:
        raise ValueError("the basis is empty")
    pref = np.asarray(preference, dtype=np.int64)
    if pref.shape != (model.n_regions, n):
        raise ValueError(f"preference must have shape ({model.n_regions}, {n}), got "
                         f"{pref.shape}")
    comps = {k: np.asarray(v, dtype=np.int64) for k, v in region_composites.items()}
    for key, v in comps.items():
        if v.shape != (model.rows,) or v.min() < 0 or v.max() >= n:
            raise ValueError(f"region composite {key!r} must be {model.rows} indices into "
                             f"the basis")
    return comps, pref


def _gpi(model: RoadModel, tables: list, V_lib: np.ndarray, R: np.ndarray, rank: np.ndarray,
         tie_tol: float) -> tuple[np.ndarray, np.ndarray]:
    """GPI over the library: ``argmax_a max_i Q_i(s, a)``, one member's Q at a time.

    ``tables`` the m members' tables (C, L, N, 3), ``V_lib`` (C, L, N, m) their values,
    ``R`` (C, L, N, 3) the reward, ``rank`` (N, m) the members' ranks per row (ties go to the
    smaller). Returns the GPI action (C, L, N) and the member it follows (C, L, N)."""
    C, L, N = model.shape
    bestQ = np.zeros((C, L, N))
    best_i = np.zeros((C, L, N), dtype=np.int64)
    best_a = np.ones((C, L, N), dtype=np.int64)
    best_rank = np.full((C, L, N), np.iinfo(np.int64).max)
    for j in range(len(tables)):
        Q = model.q_values(np.ascontiguousarray(V_lib[..., j]), R)  # (C, L, N, 3)
        # the member's own greedy action: among its tied maxima the one it plays most
        # (then stay, left, right), so a tie keeps this member's own action
        own = tables[j] + np.array([1e-3, 2e-3, 0.0])  # (C, L, N, 3) stay > left > right
        a_j = _preferred(Q, -own, tie_tol)  # rank: the larger share first
        q_j = np.take_along_axis(Q, a_j[..., None], -1)[..., 0]
        r_j = rank[None, None, :, j]
        if j == 0:
            better = np.ones((C, L, N), dtype=bool)
        else:
            scale = tie_tol * np.maximum(1.0, np.abs(bestQ))
            better = (q_j > bestQ + scale) | ((q_j >= bestQ - scale) & (r_j < best_rank))
        bestQ = np.where(better, q_j, bestQ)
        best_i = np.where(better, j, best_i)
        best_a = np.where(better, a_j, best_a)
        best_rank = np.where(better, r_j, best_rank)
        del Q, own
    return best_a, best_i


def _gate_iteration(model: RoadModel, prim: np.ndarray, R: np.ndarray, gate: np.ndarray,
                    V: np.ndarray, prank_full: np.ndarray, cfg: StateCompositionConfig
                    ) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Policy iteration over the primitives' own action distributions from the gate ``gate``
    (C, L, N) of values ``V`` (C, L, N); ``prim`` (n, C, L, N, 3), ``prank_full``
    (C, L, N, n) the primitives' ranks. Returns the gate, its values, the steps taken (the
    last one changes nothing, unless ``cfg.max_iterations`` stops it) and the evaluations."""
    iterations = evaluations = 0
    for _ in range(cfg.max_iterations):
        iterations += 1
        Q = model.q_values(V, R)  # (C, L, N, 3)
        G = np.einsum("iclna,clna->clni", prim, Q)  # value of following primitive i once
        cur = np.take_along_axis(G, gate[..., None], -1)[..., 0]
        gmax = G.max(axis=-1)
        improve = gmax > cur + cfg.improve_tol * np.maximum(1.0, np.abs(cur))
        if not improve.any():
            break
        choice = _preferred(G, prank_full, cfg.tie_tol)
        gate = np.where(improve, choice, gate)
        V = evaluate_many(model, _gate_table(prim, gate)[None], R, cfg.tol, V0=V[..., None]
                          )[..., 0]
        evaluations += 1
    return gate, V, iterations, evaluations


def _name_preferred(prim: np.ndarray, gate: np.ndarray, prank_full: np.ndarray) -> np.ndarray:
    """Where several primitives act identically, the gate names the preferred one (the policy
    is the same; the gate array then shows where the gate departs from the region
    composition)."""
    own = _gate_table(prim, gate)
    named = np.take_along_axis(prank_full, gate[..., None], -1)[..., 0]
    for i in range(prim.shape[0]):  # one primitive at a time: no (n, C, L, N, 3) temporary
        same = (np.all(np.abs(prim[i] - own) <= 1e-12, axis=-1)
                & (prank_full[..., i] < named))
        gate = np.where(same, i, gate)
        named = np.where(same, prank_full[..., i], named)
    return gate


def state_compositions(model: RoadModel, basis: list[Policy],
                       region_composites: dict[str, np.ndarray], preference: np.ndarray,
                       config: StateCompositionConfig = StateCompositionConfig(),
                       names: list[str] | None = None, label: str | None = None
                       ) -> StateCompositionResult:
    """``composite-gpi`` and ``composite-gated`` on ``model`` for the collision-aware
    criterion of ``config`` (docs/model.md section 4.9): both composed
    (:func:`composites_at`) for ``config.collision_weight``, and with a budget each one whose
    exact long-run collision rate exceeds ``config.collision_budget`` composed again at the
    next weight of :func:`lanegame.learning.planning.weight_ladder` (the last one when the
    ladder ends first). Each composite carries the weight of its reward
    (``collision_weights``, ``meta["collision_weight"]``); its guarantee holds in that
    reward. The other arguments as :func:`composites_at`."""
    cfg = config
    budget = cfg.collision_budget
    ladder = weight_ladder(cfg.collision_weight, budget, cfg.max_collision_weight)
    keys = ("composite-gpi", "composite-gated")
    picked: dict[str, tuple[float, float, StateCompositionResult]] = {}
    done = []
    for w in ladder:
        res = composites_at(model, basis, region_composites, preference, cfg, names, label, w)
        done.append(res)
        coll = long_run_collisions(model, np.stack([res.gpi.table, res.gated.table]))
        for key, c in zip(keys, coll, strict=True):
            if key not in picked and (budget is None or c <= budget):
                picked[key] = (w, float(c), res)
        if len(picked) == len(keys):
            break
    for key, c in zip(keys, coll, strict=True):  # the ladder's last weight, over budget
        picked.setdefault(key, (ladder[-1], float(c), done[-1]))
    (wg, cg, g), (wt, ct, t) = picked["composite-gpi"], picked["composite-gated"]
    g.gpi.meta["collision_weight"] = wg
    t.gated.meta["collision_weight"] = wt
    seconds = {k: sum(r.seconds[k] for r in done) for k in ("gpi", "gated", "total")}
    start_values = {**g.start_values, "composite-gated": t.start_values["composite-gated"],
                    "policy switching": t.start_values["policy switching"]}
    return StateCompositionResult(
        g.gpi, t.gated, g.members, g.gpi_member, t.gate, t.gate_start, t.iterations,
        sum(r.evaluations for r in done),
        {"composite-gpi": g.guarantee["composite-gpi"],
         "composite-gated": t.guarantee["composite-gated"]}, start_values, seconds,
        {"composite-gpi": wg, "composite-gated": wt},
        {"composite-gpi": cg, "composite-gated": ct}, len(done))


def composites_at(model: RoadModel, basis: list[Policy],
                  region_composites: dict[str, np.ndarray], preference: np.ndarray,
                  config: StateCompositionConfig, names: list[str] | None,
                  label: str | None, collision_weight: float) -> StateCompositionResult:
    """``composite-gpi`` and ``composite-gated`` on ``model`` (module docstring) for the
    reward with ``collision_weight`` on ``no_collision``.

    ``basis`` the n primitives (period D or N); ``region_composites`` the region composites
    by name, each a row assignment (N,) of primitive indices (e.g. the assigned composite's
    :meth:`lanegame.learning.assignment.AssignmentResult.row_assignment`, the purified
    composite's largest-weight primitive per region repeated over its rows), in the order of
    preference for ties; ``preference`` (R, n) the primitives' ranks per region
    (:func:`region_preference`). The objective is the reward of
    :func:`lanegame.learning.planning.criterion_weights` with ``collision_weight``
    (docs/model.md section 4.9; weight 1: the equal-weights reward per step the evaluation
    reports, docs/model.md section 5); ``guarantee`` and ``start_values`` are in it."""
    t0 = time.perf_counter()
    cfg = config
    C, L, N = model.shape
    D, Rn = model.region_length, model.n_regions
    n = len(basis)
    comps, pref = _check_composites(model, n, region_composites, preference)
    names = list(names) if names is not None else [p.name for p in basis]
    label = label or model.name
    R = model.reward(criterion_weights(model.n_features, collision_weight))  # (C, L, N, 3)
    prim = np.stack([model.table(p) for p in basis])  # (n, C, L, N, 3)
    rows = np.arange(N)
    comp_tables = [prim[a, :, :, rows].transpose(1, 2, 0, 3) for a in comps.values()]
    members = [*comps, *names]
    tables = [*comp_tables, *prim]  # views of prim's tables, no second stack
    start = model.start[:, :, 0]

    # -- the library's values, all members in one evaluation ----------------------------------
    V_lib = evaluate_many(model, tables, R, cfg.tol)  # (C, L, N, m)
    start_values = {name: float((start * V_lib[:, :, 0, j]).sum())
                    for j, name in enumerate(members)}
    best_member_value = V_lib.max(axis=-1)  # (C, L, N)

    # -- GPI: member ranks per row, the region composites first (in their order), then the
    # primitives by the region's preference
    k = len(comps)
    row_rank = np.concatenate([np.broadcast_to(np.arange(k), (Rn, k)), k + pref], axis=1)
    best_a, best_i = _gpi(model, tables, V_lib, R, row_rank[rows // D], cfg.tie_tol)
    gpi_table = _one_hot(best_a)
    V_gpi = evaluate_many(model, gpi_table[None], R, cfg.tol)[..., 0]
    t_gpi = time.perf_counter() - t0

    # -- the gate: policy iteration restricted to the primitives' own action distributions,
    # from the best of the region composites and policy switching
    t1 = time.perf_counter()
    prank = pref[rows // D]  # (N, n)
    V_prim = V_lib[..., k:]
    switching = _preferred(V_prim, np.broadcast_to(prank, V_prim.shape), cfg.tie_tol)
    V_sw = evaluate_many(model, _gate_table(prim, switching)[None], R, cfg.tol)[..., 0]
    starts = [(name, np.broadcast_to(a[None, None, :], (C, L, N)), V_lib[..., j])
              for j, (name, a) in enumerate(comps.items())]
    starts.append(("policy switching", switching, V_sw))
    start_values["policy switching"] = float((start * V_sw[:, :, 0]).sum())
    s_best = max(range(len(starts)), key=lambda i: (start_values[starts[i][0]], -i))
    gate_start, gate, V = starts[s_best]
    prank_full = np.broadcast_to(prank, (C, L, N, n))
    gate, V_gated, iterations, steps = _gate_iteration(
        model, prim, R, np.array(gate, dtype=np.int64), V, prank_full, cfg)
    gate = _name_preferred(prim, gate, prank_full)
    gated_table = _gate_table(prim, gate)
    t_gate = time.perf_counter() - t1
    evaluations = len(members) + 2 + steps  # the library, GPI, switching, the gate's steps
    start_values["composite-gpi"] = float((start * V_gpi[:, :, 0]).sum())
    start_values["composite-gated"] = float((start * V_gated[:, :, 0]).sum())
    # the gate's guarantee covers the primitives and the region composites
    guarantee = {"composite-gpi": float((V_gpi - best_member_value).min()),
                 "composite-gated": float((V_gated - best_member_value).min())}
    meta = {"members": members, "gate_start": gate_start, "iterations": iterations}
    return StateCompositionResult(
        Policy(gpi_table, f"composite-gpi:{label}", {"library": members}),
        Policy(gated_table, f"composite-gated:{label}", meta),
        members, best_i, gate, gate_start, iterations, evaluations, guarantee, start_values,
        {"gpi": t_gpi, "gated": t_gate, "total": time.perf_counter() - t0},
        dict.fromkeys(("composite-gpi", "composite-gated"), float(collision_weight)))


def gate_occupancy(model: RoadModel, choice: np.ndarray, table: np.ndarray, k: int
                   ) -> np.ndarray:
    """Who drives where in the long run: the composite's long-run occupancy (``table``
    (C, L, N, 3); docs/model.md section 5.3, summing to 1) of each road cell, split by the
    member that drives there (``choice`` (C, L, N) indices in ``0 .. k-1``), (N, L, k)."""
    occ = model.stationary_distribution(table)  # (C, L, N)
    out = np.zeros((model.rows, model.lanes, k))
    for i in range(k):
        out[:, :, i] = np.where(choice == i, occ, 0.0).sum(axis=0).T
    return out


def gate_shares(model: RoadModel, choice: np.ndarray, occupancy: np.ndarray,
                labels: list[str]) -> list[dict]:
    """Per region and member (``choice`` (C, L, N) indices into ``labels``) the share of the
    region's states it drives and its share of the region's long-run occupancy
    (``occupancy`` (N, L, k) from :func:`gate_occupancy`), as rows with keys region,
    first_row, last_row, member, state_share, occupancy_share (members that never drive in a
    region are left out)."""
    D, Rn = model.region_length, model.n_regions
    out = []
    for r in range(Rn):
        sl = slice(r * D, (r + 1) * D)
        ch = choice[:, :, sl]
        oc = occupancy[sl].sum(axis=(0, 1))  # (k,)
        total = oc.sum()
        for i, name in enumerate(labels):
            mask = ch == i
            if not mask.any():
                continue
            out.append({"region": r + 1, "first_row": r * D + 1, "last_row": (r + 1) * D,
                        "member": name, "state_share": float(mask.mean()),
                        "occupancy_share": float(oc[i] / total) if total > 0
                        else float("nan")})
    return out
