"""The Phase 1 learner contract and its registry (docs/model.md section 3; thesis 4.3).

Every Phase 1 learner is one function

    ``learn(model, demonstrations, config, rng) -> LearnerResult``

``model`` the basis road's exact model (:class:`lanegame.grid.model.RoadModel`), with
``k = model.n_features`` features; ``demonstrations`` (:class:`Demonstrations`) the expert's
estimated feature expectations ``mu_E`` (k,) and, for behaviour cloning, its state-action
records; ``config`` (:class:`LearnerConfig`) the typed, frozen settings; ``rng`` the
generator Monte Carlo best responses draw from (the exact learners never draw from it).

The registered learners (:data:`LEARNERS`, in this order; :func:`get_learner`):

- ``mwal``: MWAL (thesis Algorithm 2; :class:`~lanegame.learning.apprenticeship.MWALSolver`),
  best responses exact or Monte Carlo (``config.solver``);
- ``lpal``: LPAL, the max-min linear program (:func:`~lanegame.learning.apprenticeship.lpal`);
- ``projection``: Abbeel & Ng's projection
  (:func:`~lanegame.learning.apprenticeship.projection`);
- ``bc``: behaviour cloning (:func:`~lanegame.learning.apprenticeship.behaviour_cloning`).

:class:`LearnerResult` ``value`` is each learner's own guarantee or objective in the game
``min_i (mu(i) - mu_E(i))`` (thesis 3.2): MWAL's and projection's game value of their mixture
after the last iteration as the learner measured it (exact best responses: the mixture's
exact value), LPAL's ``v*`` (the master problem's lower bound, attained by its policy). Behaviour
cloning plays no game and optimises no game value: its ``value`` is NaN. The trace holds one
entry per iteration (a best response); LPAL (one linear program, its columns not a sequence
of plays) and behaviour cloning (counts) have an empty trace.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SettingError
from ..grid.model import RoadModel
from ..grid.space import Policy
from .apprenticeship import (
    STEP_SIZES,
    ApprenticeResult,
    ExactResponder,
    LPALResult,
    Responder,
    behaviour_cloning,
    lpal,
    mwal,
    projection,
)
from .montecarlo import MCConfig, MCResponder, Sampler

__all__ = ["LEARNERS", "SOLVERS", "Demonstrations", "Learner", "LearnerConfig",
           "LearnerResult", "StateActions", "Trace", "get_learner"]

SOLVERS = ("exact", "mc")


@dataclass(frozen=True, eq=False)
class StateActions:
    """The demonstrations' decisions, arrays of one shape (e.g. (steps, episodes) or (n,)):
    ``config`` the car-configuration index, ``lane`` the lane (0-based) the decision was
    taken in, ``row`` the terrain row (behaviour cloning takes it modulo the policy's period),
    ``action`` 0 left, 1 stay, 2 right."""

    config: np.ndarray
    lane: np.ndarray
    row: np.ndarray
    action: np.ndarray

    def __post_init__(self):
        shapes = {np.shape(a) for a in (self.config, self.lane, self.row, self.action)}
        if len(shapes) != 1:
            raise ValueError(f"config, lane, row and action must have one shape, got {shapes}")

    @classmethod
    def of(cls, records) -> StateActions | None:
        """From records with ``config``, ``prev_lane`` (the decision's lane), ``row`` and
        ``action`` (:class:`lanegame.grid.simulator.Records`); ``None`` stays ``None``."""
        if records is None:
            return None
        return cls(records.config, records.prev_lane, records.row, records.action)


@dataclass(frozen=True, eq=False)
class Demonstrations:
    """What the Phase 1 learners learn from: ``mu_E`` (k,) the expert's estimated feature
    expectations (the mean of the demonstrations' discounted feature sums
    ``sum_t gamma^t phi_t``), and ``state_actions`` their decisions (behaviour cloning needs
    them; the game learners read ``mu_E`` only). Not a stored demonstration set
    (:class:`lanegame.demos.Demonstrations`): what a learner is given from one."""

    mu_E: np.ndarray
    state_actions: StateActions | None = None

    def __post_init__(self):
        mu_E = np.asarray(self.mu_E, dtype=np.float64)
        if mu_E.ndim != 1 or not np.isfinite(mu_E).all():
            raise ValueError(f"mu_E must be a finite vector (k,), got shape {mu_E.shape}")
        object.__setattr__(self, "mu_E", mu_E)

    @classmethod
    def from_features(cls, features: np.ndarray, records=None) -> Demonstrations:
        """From the demonstrations' discounted feature sums ``features`` (E, k) and their
        records (:meth:`StateActions.of`)."""
        return cls(np.asarray(features).mean(axis=0), StateActions.of(records))


@dataclass(frozen=True)
class LearnerConfig:
    """Settings of a Phase 1 learner (the ones a learner does not use are ignored).

    iterations  T: MWAL's rounds, projection's best responses at most (thesis 100)
    step_size   MWAL's Hedge step: "tuned", "thesis" or "optimistic"
                (:class:`~lanegame.learning.apprenticeship.MWALSolver`)
    eta         MWAL: a fixed Hedge rate instead of ``step_size``'s (None: the step size's)
    solver      best responses of MWAL and projection: "exact" (policy iteration on the
                model) or "mc" (Monte Carlo control, thesis Algorithm 1)
    mc          the Monte Carlo control settings (needed for solver "mc")
    sampler     drives the Monte Carlo episodes (:class:`lanegame.learning.montecarlo.Sampler`;
                needed for solver "mc": the learner never sees a simulator)
    progress    show a progress bar per iterative learner
    label       appended to the policy's name (``mwal:<label>``), e.g. the road's name
    """

    iterations: int = 100
    step_size: str = "tuned"
    eta: float | None = None
    solver: str = "exact"
    mc: MCConfig | None = None
    sampler: Sampler | None = None
    progress: bool = False
    label: str = ""

    def __post_init__(self):
        if not isinstance(self.iterations, int | np.integer) or self.iterations < 1:
            raise SettingError("iterations", f"{self.iterations}: must be a positive integer")
        if self.step_size not in STEP_SIZES:
            raise SettingError("step_size", f"{self.step_size!r}: choose from "
                                            f"{', '.join(STEP_SIZES)}")
        if self.eta is not None and not self.eta > 0:
            raise SettingError("eta", f"{self.eta}: must be positive")
        if self.solver not in SOLVERS:
            raise SettingError("solver", f"{self.solver!r}: choose from {', '.join(SOLVERS)}")
        if self.solver == "mc" and (self.mc is None or self.sampler is None):
            raise SettingError("solver", "mc: Monte Carlo best responses need both the mc "
                                         "settings and a sampler")

    def name(self, learner: str) -> str:
        """The learned policy's name: ``learner`` or ``learner:label``."""
        return f"{learner}:{self.label}" if self.label else learner


@dataclass(frozen=True, eq=False)
class Trace:
    """A learner's iterations, one entry per best response (T of them; T = 0 for LPAL and
    behaviour cloning): ``game_values`` (T,) the game value ``min_i (mu(i) - mu_E(i))`` of
    the learner's running mixture after each iteration (its own measurements of ``mu``);
    ``weights`` (T, k) the reward weights each best response answered (MWAL: nature's
    weights on the simplex, as played: with the optimistic step one Hedge step ahead of
    nature's own; projection: ``mu_E - mubar``, any sign); ``mixture_weights``
    (T,) the final weight of each iterate in the learned mixture (MWAL: uniform 1/T)."""

    game_values: np.ndarray
    weights: np.ndarray
    mixture_weights: np.ndarray

    def __len__(self) -> int:
        return int(self.game_values.shape[0])

    @classmethod
    def empty(cls, k: int) -> Trace:
        return cls(np.zeros(0), np.zeros((0, k)), np.zeros(0))


@dataclass(frozen=True, eq=False)
class LearnerResult:
    """What every Phase 1 learner returns.

    learner     the registered name
    policy      the learned stationary policy (C, L, D, 3); ``policy.meta["filled_share"]``
                the share of states it acts in from its fill (docs/model.md section 3.5)
    value       the learner's own guarantee or objective (module docstring; NaN for
                behaviour cloning, which has none)
    trace       per-iteration arrays (:class:`Trace`; empty for LPAL and behaviour cloning)
    meta        what the learner records beside its policy, JSON-ready (MWAL: ``step_size``;
                projection: ``mixture_weights``)
    detail      the learner's own full result (MWAL, projection:
                :class:`~lanegame.learning.apprenticeship.ApprenticeResult`; LPAL:
                :class:`~lanegame.learning.apprenticeship.LPALResult`; behaviour cloning: None)
    """

    learner: str
    policy: Policy
    value: float
    trace: Trace
    meta: Mapping[str, Any] = field(default_factory=dict)
    detail: ApprenticeResult | LPALResult | None = None

    @property
    def iterations(self) -> int:
        """Best responses made (the trace's length; 0 for LPAL and behaviour cloning)."""
        return len(self.trace)

    def record(self) -> dict[str, Any]:
        """The trace's game values (when there are iterations) and :attr:`meta`, as one
        JSON-ready dict for the policy file's metadata."""
        out: dict[str, Any] = {}
        if self.iterations:
            out["game_values"] = self.trace.game_values.tolist()
        out.update(self.meta)
        return out

    @classmethod
    def from_lpal(cls, res: LPALResult) -> LearnerResult:
        """An LPAL solution (:func:`~lanegame.learning.apprenticeship.lpal`) as a learner
        result, e.g. one solved once for its ``v*`` and then used as a learner."""
        return cls("lpal", res.policy, float(res.value), Trace.empty(res.mu.shape[0]), {}, res)


#: a Phase 1 learner: ``learn(model, demonstrations, config, rng) -> LearnerResult``
Learner = Callable[[RoadModel, Demonstrations, LearnerConfig, np.random.Generator],
                   LearnerResult]


def _responder(model: RoadModel, config: LearnerConfig, rng: np.random.Generator) -> Responder:
    """A fresh best-response solver for one learner: exact, or Monte Carlo drawing from
    ``rng``."""
    if config.solver == "exact":
        return ExactResponder(model)
    assert config.mc is not None and config.sampler is not None  # LearnerConfig checks it
    return MCResponder(config.sampler, model.shape, model.gamma, config.mc, rng)


def _check(model: RoadModel, demos: Demonstrations) -> None:
    if demos.mu_E.shape != (model.n_features,):
        raise ValueError(f"mu_E has shape {demos.mu_E.shape}, the model "
                         f"{model.n_features} features")


def _game_result(learner: str, res: ApprenticeResult, meta: dict) -> LearnerResult:
    trace = Trace(res.game_values, res.weights, res.mixture.weights)
    return LearnerResult(learner, res.policy, float(res.game_values[-1]), trace, meta, res)


def learn_mwal(model: RoadModel, demos: Demonstrations, config: LearnerConfig,
               rng: np.random.Generator) -> LearnerResult:
    """MWAL (thesis Algorithm 2): ``config.iterations`` rounds; ``value`` the game value of
    the uniform mixture of the T best responses (as measured by them)."""
    _check(model, demos)
    res = mwal(model, demos.mu_E, config.iterations, _responder(model, config, rng),
               config.step_size, config.eta, progress=config.progress,
               name=config.name("mwal"))
    return _game_result("mwal", res, {"step_size": res.info["step_size"]})


def learn_projection(model: RoadModel, demos: Demonstrations, config: LearnerConfig,
                     rng: np.random.Generator) -> LearnerResult:
    """Projection (Abbeel & Ng 2004): at most ``config.iterations`` best responses; ``value``
    the game value of its mixture ``mubar``."""
    _check(model, demos)
    res = projection(model, demos.mu_E, config.iterations, _responder(model, config, rng),
                     progress=config.progress, name=config.name("projection"))
    return _game_result("projection", res,
                        {"mixture_weights": res.mixture.weights.tolist()})


def learn_lpal(model: RoadModel, demos: Demonstrations, config: LearnerConfig,
               rng: np.random.Generator) -> LearnerResult:
    """LPAL (Syed, Bowling & Schapire 2008), by column generation with its defaults;
    ``value`` v*. ``config`` and ``rng`` are not used."""
    _check(model, demos)
    res = lpal(model, demos.mu_E, name=config.name("lpal"))
    return LearnerResult.from_lpal(res)


def learn_bc(model: RoadModel, demos: Demonstrations, config: LearnerConfig,
             rng: np.random.Generator) -> LearnerResult:
    """Behaviour cloning: the demonstrations' action frequencies per state, unreached states
    from coarser states; ``value`` NaN (no game). Needs ``demos.state_actions``."""
    sa = demos.state_actions
    if sa is None:
        raise SettingError("learner", "bc: needs the demonstrations' state-action records; "
                                      "these demonstrations have feature sums only")
    policy = behaviour_cloning(sa.config, sa.lane, sa.row, sa.action, model.n_configs,
                               model.lanes, model.rows, name=config.name("bc"),
                               configs=model.space.configs)
    return LearnerResult("bc", policy, math.nan, Trace.empty(model.n_features))


_REGISTRY: dict[str, Learner] = {"mwal": learn_mwal, "lpal": learn_lpal,
                                 "projection": learn_projection, "bc": learn_bc}

#: the registered learners' names, in the order the command line lists them
LEARNERS: tuple[str, ...] = tuple(_REGISTRY)


def get_learner(name: str) -> Learner:
    """The registered learner ``name`` (one of :data:`LEARNERS`); an unknown name raises
    :class:`~lanegame.errors.SettingError` for the setting ``learner``."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise SettingError("learner", f"{name!r}: unknown learner (choose from "
                                      f"{', '.join(LEARNERS)})") from None
