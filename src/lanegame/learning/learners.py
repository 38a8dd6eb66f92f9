"""The Phase 1 learner contract and its registry (docs/model.md section 3; thesis 4.3).

Every Phase 1 learner is a :class:`Learner`: a registered ``name``, the capabilities the
pipeline dispatches on (``needs_records``, ``solves_lp``, ``hedge_step``, ``solver``) and one
method

    ``learn(model, demonstrations, config, rng) -> LearnerResult``

``model`` the basis road's exact model (:class:`lanegame.grid.model.RoadModel`), with
``k = model.n_features`` features; ``demonstrations`` (:class:`Demonstrations`) the expert's
estimated feature expectations ``mu_E`` (k,) and, for a learner that ``needs_records``, its
state-action records; ``config`` (:class:`LearnerConfig`) the typed, frozen settings; ``rng``
the generator Monte Carlo best responses draw from (the exact learners never draw from it).
:class:`FunctionLearner` makes one of a function and its capabilities (imitation's
``DemonstrationAlgorithm`` is the model: one base, thin variants); :func:`register` adds one.

The registered learners (:func:`learner_names`, in this order; :func:`get_learner`):

- ``mwal``: MWAL (thesis Algorithm 2; :class:`~lanegame.learning.apprenticeship.MWALSolver`),
  best responses exact or Monte Carlo (``config.solver``), Hedge's step ``config.step_size``;
- ``lpal``: LPAL, the max-min linear program (:func:`~lanegame.learning.apprenticeship.lpal`;
  ``solves_lp``);
- ``projection``: Abbeel & Ng's projection
  (:func:`~lanegame.learning.apprenticeship.projection`);
- ``bc``: behaviour cloning (:func:`~lanegame.learning.apprenticeship.behaviour_cloning`;
  ``needs_records``).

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
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..errors import SettingError
from ..grid.model import RoadModel
from ..grid.space import Policy
from .apprenticeship import (
    ApprenticeResult,
    ExactResponder,
    LPALResult,
    Responder,
    behaviour_cloning,
    lpal,
    mwal,
    projection,
)
from .hedge import STEP_SIZES
from .montecarlo import MCConfig, MCResponder, Sampler
from .planning import SOLVERS

__all__ = ["Demonstrations", "FunctionLearner", "LearnFunction", "Learner", "LearnerConfig",
           "LearnerResult", "StateActions", "Trace", "get_learner", "learner_names", "register",
           "unregister"]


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
    def from_lpal(cls, res: LPALResult, learner: str = "lpal") -> LearnerResult:
        """An LPAL solution (:func:`~lanegame.learning.apprenticeship.lpal`) as the result of
        ``learner``, e.g. one solved once for its ``v*`` and then used as a learner that
        :attr:`~Learner.solves_lp`."""
        return cls(learner, res.policy, float(res.value), Trace.empty(res.mu.shape[0]), {},
                   res)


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


@runtime_checkable
class Learner(Protocol):
    """A Phase 1 learner (module docstring): its registered :attr:`name`, the capabilities
    the pipeline dispatches on (never on the name), and :meth:`learn`.

    name           the registered name, e.g. ``"mwal"`` (``lanegame basis --learner``)
    needs_records  learns from the demonstrations' state-action records
                   (``demonstrations.state_actions``), not from ``mu_E`` alone: the pipeline
                   records the grid's demonstrations for it, and refuses demonstrations that
                   carry feature sums only (a simulator's)
    solves_lp      its policy is LPAL's linear program's solution for ``mu_E``: the pipeline
                   solves that program once per road (its ``v*`` is every row's
                   ``lpal_value``) and passes the solution to :meth:`from_lp` instead of
                   calling :meth:`learn`
    hedge_step     plays Hedge with ``config.step_size``: the basis figures draw its trace
                   per step size, and ``compare_steps`` runs it again with the other one
    solver         basis.csv's ``solver`` column: ``None`` for a learner that makes best
                   responses with ``config.solver`` (``"exact"`` / ``"mc"``, and has a trace
                   of them), else its own word (``"lp"``, ``"counts"``)
    """

    @property
    def name(self) -> str: ...

    @property
    def needs_records(self) -> bool: ...

    @property
    def solves_lp(self) -> bool: ...

    @property
    def hedge_step(self) -> bool: ...

    @property
    def solver(self) -> str | None: ...

    def learn(self, model: RoadModel, demonstrations: Demonstrations, config: LearnerConfig,
              rng: np.random.Generator) -> LearnerResult:
        """The learned policy and its value and trace (:class:`LearnerResult`)."""
        ...


#: the signature of a learner's function: ``learn(model, demonstrations, config, rng)``
LearnFunction = Callable[[RoadModel, Demonstrations, LearnerConfig, np.random.Generator],
                         LearnerResult]


@dataclass(frozen=True)
class FunctionLearner:
    """A :class:`Learner` made of one function ``learn(model, demonstrations, config, rng)
    -> LearnerResult`` and its capabilities (:class:`Learner`; the defaults are those of a
    learner that reads ``mu_E`` only, solves no LP, has no Hedge step and names its own
    ``solver``). Calling it calls the function."""

    name: str
    function: LearnFunction
    solver: str | None = None
    needs_records: bool = False
    solves_lp: bool = False
    hedge_step: bool = False

    def learn(self, model: RoadModel, demonstrations: Demonstrations, config: LearnerConfig,
              rng: np.random.Generator) -> LearnerResult:
        return self.function(model, demonstrations, config, rng)

    __call__ = learn


_REGISTRY: dict[str, Learner] = {}


def register(learner: Learner) -> Learner:
    """Register ``learner`` under its name, after those registered before it (the order the
    command line lists them in); ``lanegame basis --learner`` and a batch's ``learners``
    then accept it. A name registered already raises ``ValueError``. Returns ``learner``."""
    if not isinstance(learner, Learner):
        raise TypeError(f"{learner!r} does not keep the learner contract (Learner)")
    if learner.name in _REGISTRY:
        raise ValueError(f"a learner named {learner.name!r} is registered already")
    _REGISTRY[learner.name] = learner
    return learner


def unregister(name: str) -> None:
    """Remove the registered learner ``name`` (e.g. a test's own learner)."""
    del _REGISTRY[name]


for _learner in (FunctionLearner("mwal", learn_mwal, hedge_step=True),
                 FunctionLearner("lpal", learn_lpal, solver="lp", solves_lp=True),
                 FunctionLearner("projection", learn_projection),
                 FunctionLearner("bc", learn_bc, solver="counts", needs_records=True)):
    register(_learner)


def learner_names() -> tuple[str, ...]:
    """The registered learners' names, in the order the command line lists them (the four
    of the module docstring, then any registered since)."""
    return tuple(_REGISTRY)


def get_learner(name: str) -> Learner:
    """The registered learner ``name`` (one of :func:`learner_names`); an unknown name raises
    :class:`~lanegame.errors.SettingError` for the setting ``learner``."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise SettingError("learner", f"{name!r}: unknown learner (choose from "
                                      f"{', '.join(_REGISTRY)})") from None
