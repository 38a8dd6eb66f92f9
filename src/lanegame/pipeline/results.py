"""Typed, frozen results of the pipeline's Phase 2 steps: what :func:`lanegame.pipeline.compose.
run_composition`, :func:`lanegame.pipeline.evaluate.evaluate_roads` and
:func:`lanegame.pipeline.reproduce.reproduce` compute. They write nothing; the evaluation layer
writes them as run directories and reads them back (:mod:`lanegame.evaluation.runs`).

Every table is a :class:`pandas.DataFrame` (its columns listed below), every array a numpy
array (its shape below). The results are plain data (picklable), so a worker process returns
them to the parent that forked it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from ..grid.space import Policy
from ..learning.composition import CompositionConfig, CompositionResult
from ..scenarios import Road
from .verdicts import Verdicts

if TYPE_CHECKING:  # the configs' modules import this one
    from .compose import Experiment
    from .evaluate import EvaluateConfig
    from .reproduce import ReproduceConfig

__all__ = ["COMPOSITION_FILES", "EvaluationResult", "ReproductionResult", "RoadComposition"]

#: The composites of a composition, in the order they are made, and their files in its run
#: directory (``lanegame compose``'s outputs).
COMPOSITION_FILES = {"composite": "composite.npz",
                     "composite-purified": "composite_purified.npz",
                     "composite-assigned": "composite_assigned.npz",
                     "composite-assigned-rows": "composite_assigned_rows.npz",
                     "composite-gpi": "composite_gpi.npz",
                     "composite-gated": "composite_gated.npz"}


@dataclass(frozen=True)
class RoadComposition:
    """Phase 2 on one road (thesis Algorithm 3, section 4.4; docs/model.md section 4): what
    ``lanegame compose`` writes, in memory.

    road, config     the road and the composition settings
    basis_dir        the basis directory (``lanegame basis``); ``names`` its primitives (n,)
                     in the order used, ``basis_hash`` the SHA-256 of their files
    values_from      ``grid`` or the backend that sampled Monte Carlo values
    label            the figure's title (None: a title made of the road, basis and settings)
    result           the learning step's :class:`lanegame.learning.composition.CompositionResult`
                     (weights (T + 1, R, n), game values (T, R), ...); None when the
                     composition was read back from a run directory
    composites       name -> :class:`lanegame.grid.Policy` over the road's rows (C, L, N, 3), as
                     saved (metadata included), in the order of :data:`COMPOSITION_FILES`
    weights          weights.csv: iteration, region, player (agent|nature), strategy, weight
    game_values      game_values.csv: iteration, region, game_value
    games            games.csv: region, mw_value, lp_value, mw_check, lp_weights (text), ...
    assignment       assignment.csv: composite, segment, first_row, last_row, primitive
    gate             gate.csv: composite, region, first_row, last_row, member, state_share,
                     occupancy_share
    gate_arrays      gate.npz: ``gate`` (C, L, N) int16, ``gpi_member`` (C, L, N) int16,
                     ``primitives`` (n,), ``members`` (m,), ``gated_occupancy`` (N, L, n),
                     ``gpi_occupancy`` (N, L, m)
    nature           nature.csv (policy, process, spawn_probability, lane_weights,
                     reward_per_step, off_paved_rate, collision_rate) or None (not computed)
    worst_case       worst_case.csv (policy, process, reward_per_step, off_paved_rate,
                     collision_rate: each policy's worst process) or None
    usage            (R, L) long-run lane usage per region; ``collisions`` (R,) per step
    search           the assignment search's cost per composite (manifest ``assignment_search``)
    state_cost       the state-level composites' cost (manifest ``state_composition``)
    started          wall-clock start (``time.time()``) and ``seconds`` the composition's wall
                     time, for the manifest (the same whenever and wherever it is written)
    """

    road: Road
    config: CompositionConfig
    basis_dir: str
    names: tuple[str, ...]
    basis_hash: str
    values_from: str
    label: str | None
    result: CompositionResult | None
    composites: dict[str, Policy]
    weights: pd.DataFrame
    game_values: pd.DataFrame
    games: pd.DataFrame
    assignment: pd.DataFrame
    gate: pd.DataFrame
    gate_arrays: dict[str, np.ndarray]
    nature: pd.DataFrame | None
    worst_case: pd.DataFrame | None
    usage: np.ndarray
    collisions: np.ndarray
    search: dict[str, dict]
    state_cost: dict[str, dict]
    composition_seconds: float = 0.0
    solver_stats: dict = field(default_factory=dict)
    started: float = 0.0
    seconds: float = 0.0

    @property
    def final_weights(self) -> np.ndarray:
        """(R, n) the agent's final weights per region (iteration T of ``weights``)."""
        if self.result is not None:
            return self.result.final_weights
        w = self.weights[self.weights.player == "agent"]
        last = w[w.iteration == w.iteration.max()]
        R, n = self.road.n_regions, len(self.names)
        return last.weight.to_numpy(float).reshape(R, n)

    def summary(self) -> dict[str, Any]:
        """The manifest's summary of the run (what ``lanegame compose`` records beside its
        config): basis, final weights per region (4 decimals), games, seconds, solver
        statistics, the searches' and the state-level composites' costs."""
        fw = self.final_weights
        return {"road": self.road.name, "basis": list(self.names),
                "basis_hash": self.basis_hash,
                "final_weights": {f"region {r + 1}": dict(zip(self.names, fw[r].round(4)
                                                              .tolist(), strict=True))
                                  for r in range(fw.shape[0])},
                "games": self.games.to_dict("records"),
                "composition_seconds": self.composition_seconds,
                "solver_stats": self.solver_stats, "assignment_search": self.search,
                "state_composition": self.state_cost}


@dataclass(frozen=True)
class EvaluationResult:
    """The section 4.5 evaluation (Appendix C; docs/model.md section 5) on one or more roads:
    what ``lanegame evaluate`` writes, in memory.

    config        the :class:`lanegame.pipeline.evaluate.EvaluateConfig`
    roads         the roads' names, in order; ``basis_dir``, ``basis_hash`` the basis
    metrics       metrics.csv: the columns of :data:`lanegame.pipeline.evaluate.COLUMNS`, one
                  row per (road, policy)
    replicates    replicates.csv: :data:`lanegame.pipeline.evaluate.REPLICATE_COLUMNS`, one row
                  per drive
    gaps          gaps.csv: :data:`lanegame.pipeline.evaluate.GAP_COLUMNS`
    search        assignment_search.csv: road, composite, evaluations, sweeps, seconds,
                  reward_per_step, start, start_reward_per_step (roads with a composition)
    exact         road -> policy (and ``random``) -> exact long-run reward per step (empty for
                  a simulator backend)
    composites    road -> name -> the composite driven (``DIR/composites/<road>*.npz``)
    compositions  road -> the :class:`RoadComposition` its composites come from
                  (``DIR/compositions/<road>/``; roads composed or handed in)
    reused        the roads whose composition was handed in rather than composed
    seed          the drives' master seed; ``started`` wall-clock start
    front         front.csv: the corners of each grid road's exact front of (off-paved,
                  collisions) (:data:`lanegame.pipeline.front.FRONT_COLUMNS`; empty for a
                  simulator backend or without ``config.front``)
    verdicts      the run's verdicts (:class:`lanegame.pipeline.verdicts.Verdicts`: the
                  paired comparisons, the agreement tests, the aggregates, the verdicts
                  against the demonstrator, the model check) over all its roads; None for
                  one road's part before :func:`lanegame.pipeline.evaluate.combine` (and a
                  run directory read back without them)
    """

    config: EvaluateConfig
    roads: tuple[str, ...]
    basis_dir: str
    basis_hash: str
    metrics: pd.DataFrame
    replicates: pd.DataFrame
    gaps: pd.DataFrame
    search: pd.DataFrame
    exact: dict[str, dict[str, float]]
    composites: dict[str, dict[str, Policy]]
    compositions: dict[str, RoadComposition]
    reused: tuple[str, ...] = ()
    seed: int = 0
    started: float = 0.0
    front: pd.DataFrame = field(default_factory=pd.DataFrame)
    verdicts: Verdicts | None = None


@dataclass(frozen=True)
class ReproductionResult:
    """The thesis's Chapter 4 end to end (:func:`lanegame.pipeline.reproduce.reproduce`).

    config        the :class:`lanegame.pipeline.reproduce.ReproduceConfig`
    basis_dir     the Phase 1 basis; ``names`` its primitives, ``basis_hash`` their SHA-256
    experiments   the section 4.4 experiments run, in the order of the text
    compositions  experiment id -> its :class:`RoadComposition`
    evaluation    the section 4.5 evaluation (:class:`EvaluationResult`)
    times         step -> seconds (basis, compositions, evaluation)
    started       wall-clock start
    """

    config: ReproduceConfig
    basis_dir: Path
    names: tuple[str, ...]
    basis_hash: str
    experiments: tuple[Experiment, ...]
    compositions: dict[str, RoadComposition]
    evaluation: EvaluationResult
    times: dict[str, float]
    started: float = 0.0
