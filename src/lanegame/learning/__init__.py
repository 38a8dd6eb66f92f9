"""Phase 1 learners (docs/model.md section 3): Hedge, exact best responses, MWAL (thesis
Algorithm 2), LPAL, projection, behaviour cloning, the random baseline, and Monte Carlo control
(thesis Algorithm 1). Learners see the model contract and a sampler, never a simulator.

Every Phase 1 learner is a :class:`Learner` (its capabilities and one method ``learn(model,
demonstrations, config, rng) -> LearnerResult``), registered once and found by name:
:func:`register`, :func:`get_learner`, :func:`learner_names`
(:mod:`lanegame.learning.learners`)."""

from .apprenticeship import (
    ApprenticeResult,
    ExactResponder,
    Iterate,
    LPALResult,
    Mixture,
    MWALSolver,
    Responder,
    behaviour_cloning,
    filled_share,
    game_value,
    lpal,
    lpal_full,
    mwal,
    mwal_regret_bound,
    projection,
    random_policy,
    stationary_policy,
    stationary_table,
)
from .hedge import STEP_SIZES, hedge_beta_from_eta, hedge_regret_bound, hedge_update, thesis_beta
from .learners import (
    Demonstrations,
    FunctionLearner,
    Learner,
    LearnerConfig,
    LearnerResult,
    StateActions,
    Trace,
    get_learner,
    learner_names,
    register,
    unregister,
)
from .montecarlo import MCConfig, MCResponder, Sampler, Samples, mc_control
from .planning import SOLVERS, BestResponse, best_response, deterministic_table, optimal_policy

__all__ = [
    "SOLVERS", "STEP_SIZES", "ApprenticeResult", "BestResponse", "Demonstrations",
    "ExactResponder", "FunctionLearner", "Iterate", "LPALResult", "Learner", "LearnerConfig",
    "LearnerResult",
    "MCConfig", "MCResponder", "MWALSolver", "Mixture", "Responder", "Sampler", "Samples",
    "StateActions", "Trace", "behaviour_cloning", "best_response", "filled_share",
    "deterministic_table", "game_value", "get_learner", "learner_names", "register", "unregister",
    "hedge_beta_from_eta", "hedge_regret_bound", "hedge_update", "lpal", "lpal_full",
    "mc_control", "mwal", "mwal_regret_bound", "optimal_policy", "projection", "random_policy",
    "stationary_policy", "stationary_table", "thesis_beta",
]
