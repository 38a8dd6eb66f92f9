"""Phase 1 apprenticeship learners (docs/model.md section 3): MWAL (thesis Algorithm 2; Syed &
Schapire 2008), LPAL (Syed, Bowling & Schapire 2008), projection (Abbeel & Ng 2004),
behaviour cloning and the random baseline (thesis 4.3.2), and the conversion of a mixture of
policies into one stationary policy through discounted state-action occupancy measures.

Feature expectations are ``mu(pi) = E[sum_t gamma^t phi_t]`` (k,), ``k = L + 1``, features in
[-1, 1]. The game value of a policy against the expert's ``mu_E`` is
``min_i (mu(i) - mu_E(i))`` (>= 0: at least as good as the expert for every weighting of the
features on the simplex).

Learners see the model contract (:class:`lanegame.grid.model.RoadModel`) and, for Monte Carlo
best responses, a sampler (:mod:`lanegame.learning.montecarlo`); never the simulator.

MWAL is :class:`MWALSolver`, stepped one round at a time (as OpenSpiel's solvers are), and
:func:`mwal` its loop. The one contract all Phase 1 learners share, ``learn(model,
demonstrations, config, rng) -> LearnerResult``, and their registry are in
:mod:`lanegame.learning.learners`.

The module is over 500 lines (about 610) on purpose: the four learners share the
best-response protocol, the ``Iterate``/``Mixture`` types and the stationary policy with its
fill of unreached states (docs/model.md section 3.5), and each is one class or function of
40-100 lines; split per learner, every file would import the same shared half, and the
callers that import the learners from here (``apprenticeship.lpal``, ``.mwal``) would need
re-exports that close an import circle.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import scipy.sparse as sp

from ..grid.model import RoadModel
from ..grid.space import N_ACTIONS, Policy, uniform_policy
from .hedge import STEP_SIZES, hedge_regret_bound, hedge_update, thesis_beta
from .planning import best_response, deterministic_table

__all__ = [
    "STEP_SIZES",
    "ApprenticeResult",
    "ExactResponder",
    "Iterate",
    "LPALResult",
    "MWALSolver",
    "Mixture",
    "Responder",
    "behaviour_cloning",
    "game_value",
    "lpal",
    "lpal_full",
    "mwal",
    "mwal_regret_bound",
    "projection",
    "random_policy",
    "filled_share",
    "stationary_policy",
    "stationary_table",
]


def game_value(mu: np.ndarray, mu_E: np.ndarray) -> float:
    """``min_i (mu(i) - mu_E(i))``: the policy's value in the MWAL game (thesis 3.2)."""
    return float(np.min(np.asarray(mu) - np.asarray(mu_E)))


def mwal_regret_bound(k: int, T: int, gamma: float) -> float:
    """Hedge's average-regret bound converted to feature units: ``4/(1-gamma)`` times
    ``sqrt(2 ln k / T) + ln k / T`` (G = ((1-gamma) dmu + 2)/4 compresses by that factor).
    MWAL's mixture game value is at least ``v* -`` this with exact best responses."""
    return 4.0 / (1.0 - gamma) * hedge_regret_bound(k, T)


# -- best-response solvers -------------------------------------------------------------------
@dataclass(frozen=True)
class Iterate:
    """One best response: ``actions`` (C, L, N) int8 greedy action per state, played
    epsilon-soft with ``epsilon`` (0 = deterministic); ``mu`` (k,) its feature expectations as
    the learner measured them (exact or Monte Carlo); ``evaluations`` work done;
    ``occupancy`` the exact discounted state occupancy when the solver computed it."""

    actions: np.ndarray
    epsilon: float
    mu: np.ndarray
    evaluations: int = 0
    occupancy: np.ndarray | None = None  # (C, L, N) exact discounted occupancy, if known

    def table(self) -> np.ndarray:
        """Policy table (C, L, N, 3)."""
        return deterministic_table(self.actions, self.epsilon)


class Responder(Protocol):
    """A best-response solver: ``responder(weights (k,)) -> Iterate`` for the reward
    ``R = weights . phi``. ``name`` is ``"exact"`` or ``"mc"``."""

    name: str

    def __call__(self, weights: np.ndarray) -> Iterate: ...


class ExactResponder:
    """Exact best responses by policy iteration (:func:`planning.best_response`), warm-started
    from the previous call's policy and values; ``mu`` exact from the occupancy."""

    name = "exact"

    def __init__(self, model: RoadModel):
        self.model = model
        # the last best response, the warm start of the next one
        self._actions: np.ndarray | None = None
        self._values: np.ndarray | None = None

    def __call__(self, weights: np.ndarray) -> Iterate:
        br = best_response(self.model, weights, start=self._actions, V0=self._values)
        self._actions, self._values = br.actions, br.values
        table = deterministic_table(br.actions)
        d = self.model.occupancy(table)
        mu = self.model.feature_expectations(table, occupancy=d)
        return Iterate(br.actions, 0.0, mu, br.evaluations, d)


# -- mixtures and stationary policies -----------------------------------------------------------
@dataclass(frozen=True)
class Mixture:
    """A mixture of epsilon-soft deterministic policies: ``actions`` (T, C, L, N) int8,
    ``epsilon`` (T,), ``weights`` (T,) on the simplex. Playing it means drawing one policy with
    ``weights`` at the start and following it for the whole episode."""

    actions: np.ndarray
    epsilon: np.ndarray
    weights: np.ndarray

    def __len__(self) -> int:
        return int(self.weights.shape[0])

    def table(self, i: int) -> np.ndarray:
        return deterministic_table(self.actions[i], float(self.epsilon[i]))

    def feature_expectations(self, model: RoadModel) -> np.ndarray:
        """Exact ``sum_i w_i mu(pi_i)`` (k,)."""
        # summed in index order from the first term, as the built-in sum did (bit-identical)
        terms = [w * model.feature_expectations(self.table(i))
                 for i, w in enumerate(self.weights) if w > 0]
        return functools.reduce(np.add, terms)


def stationary_table(x: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """Per-state normalisation of a state-action measure ``x`` (C, L, N, 3) into a policy
    table (C, L, N, 3).

    A state with zero measure is one the mixture never reaches on the road it was learned on;
    its action distribution does not change the feature expectations there, but a longer road
    reaches it. ``fallback`` (C, L, N, 3), a policy table, fills those states: the learner's
    own iterates mixed with their weights, ``sum_i w_i pi_i(a|s)`` (every best response is
    defined in every state), so a primitive acts off its basis road as what the learner
    learned, not at random. Without ``fallback`` they get the uniform distribution (thesis
    4.3.2's random policy)."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, None)
    tot = x.sum(axis=-1, keepdims=True)
    reached = tot > 0
    if fallback is None:
        fill = np.full(x.shape, 1.0 / N_ACTIONS)
    else:
        fill = np.asarray(fallback, dtype=np.float64)
        if fill.shape != x.shape:
            raise ValueError(f"fallback {fill.shape} must have the shape of x {x.shape}")
    return np.where(reached, x / np.where(reached, tot, 1.0), fill)


def filled_share(x: np.ndarray) -> float:
    """Share of the states of a state-action measure ``x`` (C, L, N, 3) with zero measure:
    the states :func:`stationary_table` fills from its ``fallback``."""
    return float((np.clip(np.asarray(x), 0.0, None).sum(axis=-1) <= 0).mean())


def stationary_policy(model: RoadModel, tables, weights, name: str = "apprentice",
                      meta: dict | None = None) -> Policy:
    """One stationary policy with exactly the feature expectations of the mixture
    ``sum_i weights[i] pi_i`` (Syed, Bowling & Schapire 2008, Theorem 2; docs/model.md
    section 3).

    ``tables``: iterable of policy tables (C, L, N, 3); ``weights`` (n,) on the simplex. The
    mixture's state-action occupancy ``sum_i w_i d_i(s) pi_i(a|s)`` is normalised per state;
    states it never reaches act as ``sum_i w_i pi_i(a|s)`` (:func:`stationary_table`). The
    share of those states is ``meta["filled_share"]``."""
    x = np.zeros(model.shape + (N_ACTIONS,))
    mean = np.zeros_like(x)
    for w, t in zip(weights, tables, strict=True):
        if w > 0:
            x += w * model.occupancy(t)[..., None] * t
            mean += w * t
    meta = dict(meta or {})
    meta["filled_share"] = filled_share(x)
    return Policy(stationary_table(x, mean / mean.sum(axis=-1, keepdims=True)), name, meta)


@dataclass
class ApprenticeResult:
    """Result of :func:`mwal` or :func:`projection`.

    ``policy`` the stationary policy (C, L, N, 3) with the mixture's feature expectations;
    ``mixture`` the iterates and their weights; ``mu`` (k,) exact feature expectations of
    ``policy``; ``iterate_mu`` (T, k) each iterate's mu as the learner measured it;
    ``game_values`` (T,) the game value of the running mixture after each iteration (learner's
    measurements); ``weights`` (T, k) the feature weights each best response answered;
    ``evaluations`` total exact policy evaluations; ``seconds``."""

    policy: Policy
    mixture: Mixture
    mu: np.ndarray
    iterate_mu: np.ndarray
    game_values: np.ndarray
    weights: np.ndarray
    evaluations: int
    seconds: float
    info: dict = field(default_factory=dict)


def _progress(iterable, progress, desc):
    if not progress:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, desc=desc, unit="it", leave=False)


class MWALSolver:
    """MWAL (thesis Algorithm 2; Syed & Schapire 2008) one iteration at a time, as OpenSpiel's
    solvers are stepped: :meth:`step` plays one round (nature's weights ``W`` (k,), the best
    response to ``R = W . phi``, Hedge's update), :attr:`iteration` counts the rounds played,
    :meth:`result` is the uniform mixture of the iterates so far. :func:`mwal` is ``T`` steps
    and :meth:`result`.

    ``mu_E`` (k,) the expert's (estimated) feature expectations. Round t: best response
    ``pi_t`` to ``R = w_t . phi`` (``responder``, default exact), its ``mu_t``,
    ``G(i) = ((1-gamma)(mu_t(i) - mu_E(i)) + 2)/4`` in [0, 1], ``W(i) <- W(i) beta^G(i)``.

    Step sizes: ``"thesis"``: ``beta = 1/(1 + sqrt(2 ln k / T))``. ``"tuned"``: Hedge's
    ``eta = sqrt(8 ln k / T)`` for gains of range 1, divided by the largest spread
    ``max_i G - min_i G`` seen so far (the gains actually occupy a small part of [0, 1], so the
    thesis step barely moves the weights). ``"optimistic"``: the tuned step, and the best
    response answers the weights one more Hedge step with the last gains would give
    (optimistic Hedge, Rakhlin & Sridharan 2013: consecutive gains are close, so the guess
    halves the lag of plain Hedge). ``eta`` overrides the rate with a fixed one. ``T`` is the
    horizon the step sizes are tuned for and the number of rounds :meth:`step` allows.
    """

    def __init__(self, model: RoadModel, mu_E: np.ndarray, T: int = 100,
                 responder: Responder | None = None, step_size: str = "tuned",
                 eta: float | None = None, name: str = "mwal"):
        if step_size not in STEP_SIZES:
            raise ValueError(f"step_size must be one of {STEP_SIZES}, got {step_size!r}")
        if T < 1:
            raise ValueError("T must be positive")
        self._started = time.perf_counter()
        self.model, self.T, self.step_size, self.eta, self.name = model, T, step_size, eta, name
        self.mu_E = np.asarray(mu_E, dtype=np.float64)
        k = model.n_features
        self.responder = responder or ExactResponder(model)
        self.beta_thesis = thesis_beta(k, T)
        self._eta_tuned = math.sqrt(8.0 * math.log(k) / T)
        self.weights = np.full(k, 1.0 / k)  # nature's Hedge weights W (k,)
        self._played = self.weights  # the weights the next best response answers
        self._spread = 0.0
        self._x = np.zeros(model.shape + (N_ACTIONS,))  # sum of the iterates' occupancies
        self._mean = np.zeros_like(self._x)  # sum of their tables: the fill off the mixture
        self._acts: list[np.ndarray] = []
        self._eps: list[float] = []
        self._mus: list[np.ndarray] = []
        self._ws: list[np.ndarray] = []
        self._gvs: list[float] = []
        self._evaluations = 0
        self._mu_sum = np.zeros(k)
        self.iteration = 0

    @property
    def done(self) -> bool:
        """All ``T`` rounds played."""
        return self.iteration >= self.T

    def step(self) -> Iterate:
        """Play one round; returns its best response."""
        if self.done:
            raise RuntimeError(f"MWAL has played its T = {self.T} rounds")
        model, mu_E = self.model, self.mu_E
        it = self.responder(self._played)
        self._ws.append(self._played.copy())
        table = it.table()
        d = model.occupancy(table) if it.occupancy is None else it.occupancy
        self._x += d[..., None] * table
        self._mean += table
        self._acts.append(it.actions)
        self._eps.append(it.epsilon)
        self._mus.append(it.mu)
        self._evaluations += it.evaluations
        self._mu_sum += it.mu
        self.iteration += 1
        self._gvs.append(game_value(self._mu_sum / self.iteration, mu_E))
        G = np.clip(((1.0 - model.gamma) * (it.mu - mu_E) + 2.0) / 4.0, 0.0, 1.0)
        if self.eta is not None:
            beta = math.exp(-self.eta)
        elif self.step_size == "thesis":
            beta = self.beta_thesis
        else:
            self._spread = max(self._spread, float(G.max() - G.min()), 1e-12)
            beta = math.exp(-min(self._eta_tuned / self._spread, 700.0))  # > 0 for equal gains
        self.weights = hedge_update(self.weights, G, beta)
        # optimistic Hedge: answer the weights the last gains would give one step further
        self._played = (hedge_update(self.weights, G, beta) if self.step_size == "optimistic"
                        else self.weights)
        return it

    def result(self) -> ApprenticeResult:
        """The uniform mixture of the iterates so far and its stationary policy; states that
        mixture never reaches act as the iterates' mean action (:func:`stationary_table`)."""
        t = self.iteration
        if t < 1:
            raise RuntimeError("MWAL has played no round yet")
        model = self.model
        weights = np.full(t, 1.0 / t)
        policy = Policy(stationary_table(self._x / t, self._mean / t), self.name,
                        {"learner": "mwal", "filled_share": filled_share(self._x)})
        mu = model.feature_expectations(policy)
        return ApprenticeResult(
            policy, Mixture(np.stack(self._acts), np.asarray(self._eps), weights), mu,
            np.stack(self._mus), np.asarray(self._gvs), np.stack(self._ws), self._evaluations,
            time.perf_counter() - self._started,
            {"step_size": self.step_size if self.eta is None else f"eta={self.eta}",
             "beta_thesis": self.beta_thesis,
             "regret_bound": mwal_regret_bound(model.n_features, self.T, model.gamma),
             "solver": self.responder.name})


def mwal(model: RoadModel, mu_E: np.ndarray, T: int = 100, responder: Responder | None = None,
         step_size: str = "tuned", eta: float | None = None, progress: bool = False,
         name: str = "mwal") -> ApprenticeResult:
    """MWAL (thesis Algorithm 2; Syed & Schapire 2008): ``T`` rounds of :class:`MWALSolver`
    (which documents the game and the step sizes) and its :meth:`~MWALSolver.result`, the
    uniform mixture of the iterates and its stationary policy."""
    solver = MWALSolver(model, mu_E, T, responder, step_size, eta, name)
    for _ in _progress(range(T), progress, f"{name} {model.name}"):
        solver.step()
    return solver.result()


def projection(model: RoadModel, mu_E: np.ndarray, T: int = 100,
               responder: Responder | None = None, tol: float = 1e-6,
               progress: bool = False, name: str = "projection") -> ApprenticeResult:
    """Projection apprenticeship learning (Abbeel & Ng 2004, section 3.1).

    ``mubar_0 = mu(pi_0)`` (pi_0: best response to equal weights); then ``w = mu_E - mubar``,
    ``pi_i`` best response to ``R = w . phi`` (any sign), and ``mubar`` moves to the point of
    the segment ``[mubar, mu_i]`` nearest ``mu_E``. The mixture weights follow the convex
    combinations, so ``mubar`` is exactly the mixture's ``mu``. Stops after ``T`` best
    responses or when ``||mu_E - mubar|| <= tol``."""
    started = time.perf_counter()
    mu_E = np.asarray(mu_E, dtype=np.float64)
    k = model.n_features
    responder = responder or ExactResponder(model)
    it = responder(np.full(k, 1.0 / k))
    iterates, lam = [it], [1.0]
    mubar = it.mu.copy()
    gvs, ws = [game_value(mubar, mu_E)], [np.full(k, 1.0 / k)]
    for _ in _progress(range(1, T), progress, f"{name} {model.name}"):
        w = mu_E - mubar
        if np.linalg.norm(w) <= tol:
            break
        it = responder(w)
        d = it.mu - mubar
        dd = float(d @ d)
        alpha = 0.0 if dd <= 0 else float(np.clip(d @ w / dd, 0.0, 1.0))
        mubar = mubar + alpha * d
        lam = [v * (1.0 - alpha) for v in lam] + [alpha]
        iterates.append(it)
        ws.append(w)
        gvs.append(game_value(mubar, mu_E))
    weights = np.asarray(lam)
    tables = (i.table() for i in iterates)
    policy = stationary_policy(model, tables, weights, name, {"learner": "projection"})
    mu = model.feature_expectations(policy)
    mix = Mixture(np.stack([i.actions for i in iterates]),
                  np.asarray([i.epsilon for i in iterates]), weights)
    return ApprenticeResult(policy, mix, mu, np.stack([i.mu for i in iterates]),
                            np.asarray(gvs), np.stack(ws), sum(i.evaluations for i in iterates),
                            time.perf_counter() - started,
                            {"distance": float(np.linalg.norm(mu_E - mubar)),
                             "solver": responder.name})


# -- LPAL -----------------------------------------------------------------------------------------
@dataclass
class LPALResult:
    """``value`` v* the max-min game value; ``policy`` the stationary policy from the optimal
    occupancy ``x`` (C, L, N, 3); ``mu`` (k,) the LP's feature expectations ``sum x phi``;
    ``seconds``; ``status`` the solver's message; ``upper`` an upper bound on v* (equal to
    ``value`` for the full LP)."""

    value: float
    policy: Policy
    x: np.ndarray
    mu: np.ndarray
    seconds: float
    status: str
    upper: float = float("nan")


def transition_matrices(model: RoadModel) -> list[sp.csr_matrix]:
    """``P_a[s, s']`` (S, S) CSR per action, state index ``(c L + l) N + n``: the factorised
    model ``P_traffic (x) lane map (x) row shift`` (docs/model.md section 1)."""
    L, N = model.lanes, model.rows
    shift = sp.csr_matrix((np.ones(N), (np.arange(N), model.next_row)), shape=(N, N))
    out = []
    for a in range(N_ACTIONS):
        lanes = sp.csr_matrix((np.ones(L), (np.arange(L), model.next_lane[:, a])), shape=(L, L))
        out.append(sp.kron(model.traffic, sp.kron(lanes, shift, "csr"), "csr"))
    return out


def action_features(model: RoadModel) -> list[np.ndarray]:
    """``phi(s, a)`` as (S, k) per action."""
    out = []
    for a in range(N_ACTIONS):
        t = deterministic_table(np.full(model.shape, a, dtype=np.int8))
        out.append(model.policy_features(t).reshape(model.n_states, -1))
    return out


def _lpal_refine(responder, iterates: list, mu_E: np.ndarray, floor: float, tol: float,
                 max_columns: int) -> np.ndarray:
    """Second, lexicographic stage of LPAL: among the mixtures whose game value is at least
    ``floor`` (v* less a small slack), maximise the total margin ``sum_i (mu(i) - mu_E(i))``.

    The max-min LP has many optima and leaves the non-binding features free: a vertex may
    give up feature value it could keep (on R6 the first-stage policy drifts into unpaved
    lanes in the long run while meeting every discounted bound). Column generation again:
    the master maximises ``1' M lambda`` s.t. ``M lambda >= floor``; its duals ``y >= 0`` price
    a new column by the best response to ``R = (1 + y) . phi``. Returns lambda over
    ``iterates`` (extended in place)."""
    from scipy.optimize import linprog

    k = mu_E.shape[0]
    for _ in range(max_columns):
        M = np.stack([i.mu for i in iterates], axis=1) - mu_E[:, None]
        n = M.shape[1]
        res = linprog(-M.sum(axis=0), A_ub=-M, b_ub=np.full(k, -floor),
                      A_eq=np.ones((1, n)), b_eq=[1.0], bounds=[(0, None)] * n,
                      method="highs")
        if res.status != 0:
            raise RuntimeError(f"LPAL refinement failed: {res.message}")
        assert res.x is not None and res.ineqlin is not None  # status 0 carries a solution
        lam = np.clip(res.x, 0.0, None)
        y = np.clip(-res.ineqlin.marginals, 0.0, None)
        sigma = float(res.eqlin.marginals[0])  # dual of sum(lambda) = 1 (minimisation form)
        weights = 1.0 + y
        it = responder(weights / weights.sum())
        reduced = float(weights @ (it.mu - mu_E)) + sigma  # > 0: the column improves
        if reduced <= tol * max(1.0, abs(sigma)):
            break
        iterates.append(it)
    return lam / lam.sum()


def lpal(model: RoadModel, mu_E: np.ndarray, name: str = "lpal", method: str = "columns",
         tol: float = 1e-7, max_columns: int = 500, refine: bool = True,
         refine_slack: float = 1e-6) -> LPALResult:
    """LPAL (Syed, Bowling & Schapire 2008): ``v* = max_x min_i (sum x phi_i - mu_E(i))`` over
    the discounted occupancy polytope, and a stationary policy attaining it.

    ``method="full"``: the LP over all 3S + 1 variables (:func:`lpal_full`); exact but slow
    on a 5 x 5 region (HiGHS needs minutes). ``method="columns"`` (default): the same LP by
    Dantzig-Wolfe column generation. The polytope's vertices are the occupancies of
    deterministic policies, so the LP equals ``max_{lambda in simplex} min_i sum_j lambda_j
    (mu_j(i) - mu_E(i))`` over all deterministic ``pi_j``. A restricted master over the
    columns found so far (HiGHS, k + n variables) gives a lower bound and dual feature weights
    ``w``; the exact best response to ``R = w . phi`` prices a new column and gives the upper
    bound ``w . (mu_br - mu_E)``. Stops when the bounds meet within ``tol`` (absolute, in
    feature units). ``value`` is the lower bound (attained by the returned policy).

    ``refine`` (default): among the optimal mixtures (game value >= v* - ``refine_slack``),
    return the one with the largest total margin (:func:`_lpal_refine`)."""
    if method == "full":
        return lpal_full(model, mu_E, name)
    if method != "columns":
        raise ValueError(f"method must be 'columns' or 'full', got {method!r}")
    from scipy.optimize import linprog

    started = time.perf_counter()
    mu_E = np.asarray(mu_E, dtype=np.float64)
    k = model.n_features
    responder = ExactResponder(model)
    iterates: list[Iterate] = []
    w = np.full(k, 1.0 / k)
    lower, upper = -np.inf, np.inf
    lam = np.ones(1)
    status = "column limit reached"
    for _ in range(max_columns):
        it = responder(w)
        iterates.append(it)
        upper = min(upper, float(w @ (it.mu - mu_E)))
        M = np.stack([i.mu for i in iterates], axis=1) - mu_E[:, None]  # (k, n)
        n = M.shape[1]
        # variables (lambda (n), v): max v s.t. v - M lambda <= 0, sum lambda = 1
        res = linprog(np.r_[np.zeros(n), -1.0], A_ub=np.hstack([-M, np.ones((k, 1))]),
                      b_ub=np.zeros(k), A_eq=np.r_[np.ones(n), 0.0][None, :], b_eq=[1.0],
                      bounds=[(0, None)] * n + [(None, None)], method="highs")
        if res.status != 0:
            raise RuntimeError(f"LPAL master problem failed: {res.message}")
        # status 0 carries a solution
        assert res.x is not None and res.ineqlin is not None and res.fun is not None
        lam, lower = np.clip(res.x[:n], 0.0, None), float(-res.fun)
        lam = lam / lam.sum()
        w = np.clip(-res.ineqlin.marginals, 0.0, None)
        w = w / w.sum() if w.sum() > 0 else np.full(k, 1.0 / k)
        if upper - lower <= tol:
            status = f"converged: gap {upper - lower:.2e} after {n} columns"
            break
    if refine:
        lam = _lpal_refine(responder, iterates, mu_E, lower - refine_slack, tol, max_columns)
        status += f"; refined to {len(iterates)} columns"
    x = np.zeros(model.shape + (N_ACTIONS,))
    mean = np.zeros_like(x)  # the columns mixed with lambda: the fill off the mixture's states
    for lw, i in zip(lam, iterates, strict=True):
        if lw > 0:
            assert i.occupancy is not None  # LPAL's columns are exact best responses
            table = i.table()
            x += lw * i.occupancy[..., None] * table
            mean += lw * table
    policy = Policy(stationary_table(x, mean / mean.sum(axis=-1, keepdims=True)), name,
                    {"learner": "lpal", "filled_share": filled_share(x)})
    mu = model.features_of(x)
    return LPALResult(lower, policy, x, mu, time.perf_counter() - started, status,
                      upper)


def lpal_full(model: RoadModel, mu_E: np.ndarray, name: str = "lpal") -> LPALResult:
    """LPAL (Syed, Bowling & Schapire 2008): maximise ``v`` over occupancy ``x(s, a) >= 0``
    subject to the Bellman flow ``sum_a x(s,a) - gamma sum_{s',a'} P(s|s',a') x(s',a') =
    rho(s)`` and ``v <= sum_{s,a} x(s,a) phi_i(s,a) - mu_E(i)`` for every feature i; HiGHS via
    ``scipy.optimize.linprog``. 3S + 1 variables (S = 38,650 on a 5 x 5 region)."""
    from scipy.optimize import linprog

    started = time.perf_counter()
    mu_E = np.asarray(mu_E, dtype=np.float64)
    S, k = model.n_states, model.n_features
    eye = sp.identity(S, format="csr")
    P = transition_matrices(model)
    A_eq = sp.hstack([eye - model.gamma * Pa.T for Pa in P]
                     + [sp.csr_matrix((S, 1))], format="csc")
    rho = model.start.reshape(-1)
    Phi = action_features(model)
    A_ub = sp.hstack([sp.csr_matrix(-f.T) for f in Phi]
                     + [sp.csr_matrix(np.ones((k, 1)))], format="csc")
    c = np.zeros(3 * S + 1)
    c[-1] = -1.0
    bounds = np.zeros((3 * S + 1, 2))
    bounds[:, 1] = np.inf
    bounds[-1] = (-np.inf, np.inf)
    # scipy accepts bounds as an (n, 2) array; its stubs list only sequences of pairs
    res = linprog(c, A_ub=A_ub, b_ub=-mu_E, A_eq=A_eq, b_eq=rho,  # type: ignore[call-overload]
                  bounds=bounds, method="highs")
    if res.status != 0:
        raise RuntimeError(f"LPAL linear program failed: {res.message}")
    xa = np.clip(res.x[:-1], 0.0, None).reshape(N_ACTIONS, S)
    x = xa.T.reshape(model.shape + (N_ACTIONS,))
    mu = functools.reduce(np.add, [Phi[a].T @ xa[a] for a in range(N_ACTIONS)])
    policy = Policy(stationary_table(x), name, {"learner": "lpal"})
    return LPALResult(float(-res.fun), policy, x, mu, time.perf_counter() - started,
                      str(res.message), float(-res.fun))


# -- baselines ------------------------------------------------------------------------------------
def behaviour_cloning(config: np.ndarray, lane: np.ndarray, row: np.ndarray,
                      action: np.ndarray, n_configs: int, lanes: int, rows: int,
                      name: str = "bc", configs: np.ndarray | None = None) -> Policy:
    """Behaviour cloning: the expert's empirical action frequencies per state.

    ``config``, ``lane`` (the lane the decision was taken in), ``row`` and ``action``: arrays
    of equal shape (e.g. (steps, episodes)) from the demonstrations; ``row`` is taken modulo
    ``rows`` (the policy's period: D for a basis policy). Returns a :class:`Policy`
    (C, L, rows, 3); ``meta["filled_share"]`` is the share of states no demonstration reached.

    Those states are filled from what the demonstrations do show, as MWAL's are filled from its
    iterates (:func:`stationary_table`): with ``configs`` (C, L), the car rows of each
    configuration (:class:`lanegame.grid.space.CarSpace`), the frequencies among demonstrated
    states with the same lane, row and the same cars in the two rows nearest the agent (the
    ones an action can collide with); then those of the same lane and row; uniform only where
    the demonstrations never were in that lane and row."""
    c = np.asarray(config, dtype=np.int64).ravel()
    l = np.asarray(lane, dtype=np.int64).ravel()
    r = np.asarray(row, dtype=np.int64).ravel() % rows
    a = np.asarray(action, dtype=np.int64).ravel()
    flat = ((c * lanes + l) * rows + r) * N_ACTIONS + a
    counts = np.bincount(flat, minlength=n_configs * lanes * rows * N_ACTIONS)
    counts = counts.reshape(n_configs, lanes, rows, N_ACTIONS).astype(np.float64)
    # coarser and coarser views of the same records, each filling what the finer one lacks
    lane_row = counts.sum(axis=0, keepdims=True)  # (1, L, rows, 3)
    fill = stationary_table(np.broadcast_to(lane_row, counts.shape))
    if configs is not None:
        cfg = np.asarray(configs)
        depth = int(cfg.max())
        near = np.where(cfg >= depth - 1, cfg, 0)  # cars in the last two rows, per lane
        _, group = np.unique(near, axis=0, return_inverse=True)
        group = group.ravel()
        coarse = np.zeros((group.max() + 1,) + counts.shape[1:])
        np.add.at(coarse, group, counts)
        fill = stationary_table(coarse[group], fill)
    return Policy(stationary_table(counts, fill), name,
                  {"learner": "bc", "samples": int(c.size),
                   "filled_share": filled_share(counts)})


def random_policy(model: RoadModel) -> Policy:
    """The thesis's random baseline (4.3.2): each action with probability 1/3."""
    return uniform_policy(model.lanes, model.rows, model.n_configs)
