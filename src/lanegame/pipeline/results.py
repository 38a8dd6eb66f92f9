"""Typed, frozen settings and results of the pipeline's Phase 2 steps: what
:func:`lanegame.pipeline.compose.run_composition`, :func:`lanegame.pipeline.evaluate.
evaluate_roads` and :func:`lanegame.pipeline.reproduce.reproduce` take (:class:`EvaluateConfig`,
:class:`ReproduceConfig`, the thesis's :data:`EXPERIMENTS`) and compute. The steps import them
from here, never the other way round. They write nothing; the evaluation layer writes them as
run directories and reads them back (:mod:`lanegame.evaluation.runs`); the inputs are
:mod:`lanegame.pipeline.values`.

Every table is a :class:`pandas.DataFrame` (its columns listed below), every array a numpy
array (its shape below). The results are plain data (picklable), so a worker process returns
them to the parent that forked it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ..grid.space import Policy
from ..learning.composition import CompositionConfig, CompositionResult
from ..scenarios import Road, load_suite
from ..stats import check_replicates
from ..traffic import DEFAULT_TRAFFIC, Traffic
from .basis import BasisConfig
from .verdicts import Verdicts

__all__ = ["COMPOSITION_NAMES", "EXPERIMENTS", "EvaluateConfig", "EvaluationResult", "Experiment",
           "ReproduceConfig", "ReproductionResult", "RoadComposition"]

#: The composites of a composition, in the order they are made (their files in a run
#: directory: :data:`lanegame.evaluation.runs.COMPOSITION_FILES`).
COMPOSITION_NAMES = ("composite", "composite-purified", "composite-assigned",
                     "composite-assigned-rows", "composite-gpi", "composite-gated")


@dataclass(frozen=True)
class Experiment:
    """One of the thesis's section 4.4 experiments: a road and the basis subset it uses
    (``None``: the full basis), with the thesis figure it reproduces."""

    id: str
    road: str
    use: tuple[str, ...] | None
    figure: str
    description: str


#: The thesis's section 4.4 experiments, in the order of the text.
EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment("road6", "road6", None, "4.12", "R3 -> R4 -> R1 with the full basis"),
    Experiment("road1-R7R8", "road1", ("R7", "R8"), "4.13", "R7 -> R8 with the basis {R7, R8}"),
    Experiment("road1-R1-R6", "road1", ("R1", "R2", "R3", "R4", "R5", "R6"), "4.14",
               "R7 -> R8 with the basis {R1..R6}"),
    Experiment("road1", "road1", None, "4.15", "R7 -> R8 with the full basis {R1..R8}"),
    Experiment("road7", "road7", None, "4.16", "unseen road 7"),
    Experiment("road8", "road8", None, "4.17", "unseen road 8"),
    Experiment("road9", "road9", None, "4.18", "unseen road 9"),
    Experiment("road2", "road2", None, "4.19", "diagonal 1: right part paved, widening"),
    Experiment("road3", "road3", None, "4.20", "diagonal 2: left part paved, widening"),
    Experiment("road4", "road4", None, "4.21", "diagonal 3: narrowing to the right"),
    Experiment("road5", "road5", None, "4.22", "diagonal 4: narrowing to the left"),
)


@dataclass(frozen=True)
class EvaluateConfig:
    """Settings of ``lanegame evaluate`` (:func:`lanegame.pipeline.evaluate.evaluate_roads`).

    steps        steps per drive (thesis 4,500)   [steps]
    replicates   drives per policy and road, at least 2 (replicate j of every policy meets
                 the same traffic: lanegame.seeds, docs/model.md section 9)
    backend      grid | highway | sumo (lanegame.adapters.registry)
    workers      processes for the simulator backends
    seed         master seed of the drives
    calibrated   where the grid's calibrated traffic came from (its calibration.json), or
                 None: recorded with the settings; the traffic itself is the
                 :class:`lanegame.pipeline.values.Calibration` handed to ``evaluate_roads``
                 (which sets this field from it)
    composition  the composition settings (lanegame compose)
    nature_table whether each composition also writes its worst case over nature (12
                 exact evaluations per policy)
    traffic      the simulators' traffic mode, MODE[:key=value,...] (lanegame.traffic)
    margin       equivalence margin of the paired verdicts (comparisons.csv)  [reward/step]
    off_paved_tolerance  a policy is as good as the demonstrator when its off-paved rate is
                 at most the demonstrator's plus this (docs/model.md section 5.6)  [per step]
    collision_tolerance  ... and its collision rate at most the demonstrator's plus this
                 [per step]
    front        whether each grid road's exact front of (off-paved, collisions) is computed
                 (front.csv; docs/model.md section 5.7)
    """

    steps: int = 4500
    replicates: int = 20
    backend: str = "grid"
    workers: int = 1
    seed: int = 0
    calibrated: str | None = None
    composition: CompositionConfig = field(default_factory=CompositionConfig)
    nature_table: bool = True
    traffic: Traffic = DEFAULT_TRAFFIC
    margin: float = 0.01
    off_paved_tolerance: float = 0.005
    collision_tolerance: float = 0.0005
    front: bool = True

    def __post_init__(self):
        check_replicates(self.replicates)
        if not self.margin >= 0:
            raise ValueError(f"margin must be >= 0 (got {self.margin})")
        for name in ("off_paved_tolerance", "collision_tolerance"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0 (got {getattr(self, name)})")


def _thesis_roads() -> tuple[str, ...]:
    # read when a config is made, not when the module is imported
    return tuple(load_suite("thesis").roads)


@dataclass(frozen=True)
class ReproduceConfig:
    """Budgets of one reproduction (:func:`lanegame.pipeline.reproduce.reproduce`; defaults:
    the thesis's; ``--quick``: a smoke test).

    basis         the Phase 1 settings (``lanegame basis``; its ``workers`` is replaced by
                  :func:`reproduce`'s)
    experiments   ids of the 4.4 experiments to run
    roads         evaluation roads (default: the ``thesis`` suite's, road1..road11)
    evaluate      drive settings and composition settings (lanegame evaluate)
    """

    basis: BasisConfig = field(default_factory=BasisConfig)
    experiments: tuple[str, ...] = tuple(e.id for e in EXPERIMENTS)
    roads: tuple[str, ...] = field(default_factory=_thesis_roads)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    quick: bool = False


@dataclass(frozen=True)
class RoadComposition:
    """Phase 2 on one road (thesis Algorithm 3, section 4.4; docs/model.md section 4): what
    ``lanegame compose`` writes, in memory.

    road, config     the road and the composition settings
    basis_dir        where the basis came from (:attr:`lanegame.pipeline.values.Basis.source`:
                     its directory, ``""`` in memory); ``names`` its primitives (n,) in the
                     order used, ``basis_hash`` their digest (``Basis.digest``)
    values_from      ``grid`` or the backend that sampled Monte Carlo values
    label            the figure's title (None: a title made of the road, basis and settings)
    result           the learning step's :class:`lanegame.learning.composition.CompositionResult`
                     (weights (T + 1, R, n), game values (T, R), ...); None when the
                     composition was read back from a run directory
    composites       name -> :class:`lanegame.grid.Policy` over the road's rows (C, L, N, 3), as
                     saved (metadata included), in the order of :data:`COMPOSITION_NAMES`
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
    roads         the roads' names, in order; ``basis_dir``, ``basis_hash`` the basis's source
                  and digest (:class:`lanegame.pipeline.values.Basis`)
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
    basis_dir     where the Phase 1 basis came from (``Basis.source``; ``""`` in memory);
                  ``names`` its primitives, ``basis_hash`` their digest
    experiments   the section 4.4 experiments run, in the order of the text
    compositions  experiment id -> its :class:`RoadComposition`
    evaluation    the section 4.5 evaluation (:class:`EvaluationResult`)
    times         step -> seconds (basis, compositions, evaluation)
    started       wall-clock start
    """

    config: ReproduceConfig
    basis_dir: str
    names: tuple[str, ...]
    basis_hash: str
    experiments: tuple[Experiment, ...]
    compositions: dict[str, RoadComposition]
    evaluation: EvaluationResult
    times: dict[str, float]
    started: float = 0.0
