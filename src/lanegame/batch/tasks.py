"""Task kinds of ``lanegame batch``: what one cell of a batch runs, and where its results go
(written by :mod:`lanegame.evaluation.batch_runs`).

A task is a :class:`TaskSpec` (plain, picklable, JSON-able data); its *kind* names a
:class:`TaskKind` in :data:`TASK_KINDS`: the function ``run(spec, out_dir) -> path of its
result file`` and the settings it reads. The kinds a suite may name are ``evaluate``,
``baseline`` and ``grid-expert``; ``basis``, ``calibrate`` and ``compose`` are dependency tasks
the planner adds for them. :func:`register_task_kind` adds a kind (the tests add two that fail
on purpose, to exercise the runner's retries).

This module is where the batch calls the pipeline; the call sites are
``pipeline.basis.learn_road`` (:func:`_run_basis`), ``pipeline.calibrate.calibrate``
and ``calibrated_road`` (:func:`_run_calibrate`, :func:`_run_baselines`),
``pipeline.compose.run_composition`` with ``evaluation.runs``' writers and reuse
(:func:`_run_compose`), ``pipeline.evaluate.evaluate_roads`` (:func:`_run_evaluate`) and
``pipeline.evaluate.metrics_from_records`` / ``COLUMNS`` (:func:`drive_metrics`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import UserError
from ..grid.space import Policy
from ..pipeline.evaluate import COLUMNS as METRIC_COLUMNS
from ..pipeline.evaluate import metrics_from_replicates, replicate_rows
from ..pipeline.results import RoadComposition
from ..scenarios import load_road
from ..scenarios.suites import TRAFFIC_SETTINGS
from ..seeds import replicate_seeds, road_seed
from ..stats import check_replicates
from ..traffic import DEFAULT_TRAFFIC, Traffic, parse_traffic

__all__ = [
    "METRIC_COLUMNS",
    "TASK_KINDS",
    "TaskKind",
    "TaskSpec",
    "drive_metrics",
    "register_task_kind",
    "run_task",
    "task_settings",
    "unregister_task_kind",
]

#: The settings every kind reads, with their defaults (thesis 4.5: 4,500 steps, 20 drives).
DEFAULT_SETTINGS = {"steps": 4500, "replicates": 20}
# Settings read by the dependency tasks; a sweep over any other setting shares their results.
BASIS_SETTINGS = ("basis_iterations", "demos", "demo_steps", "solver", "demos_from",
                  "demo_traffic")
# ``traffic`` (lanegame.traffic) is a calibration setting too: every simulator mode
# is calibrated on its own arrivals
CALIBRATE_SETTINGS = ("calibration_steps", "calibration_episodes", "traffic")
COMPOSE_SETTINGS = ("iterations", "values", "nature", "compose_solver", "refresh_every",
                    "collision_weight", "collision_budget")
# Read by the report only (expert.csv's margins, "as good as the demonstrator"; docs/model.md
# section 5.6): the drives do not depend on them
YARDSTICK_SETTINGS = ("off_paved_tolerance", "collision_tolerance")


def task_settings(settings: dict) -> dict:
    """A suite's settings as a task holds them: each traffic setting (``traffic``,
    ``demo_traffic``) a :class:`~lanegame.traffic.Traffic`, parsed once here (the suite's
    reader has checked the text), the others as they are."""
    return {k: parse_traffic(v, k) if k in TRAFFIC_SETTINGS else v for k, v in settings.items()}


def _plain(value: Any) -> Any:
    """A setting's JSON value: a :class:`~lanegame.traffic.Traffic` is its spec."""
    return value.spec() if isinstance(value, Traffic) else value


@dataclass(frozen=True)
class TaskSpec:
    """One cell of a batch: what to run, with which settings. Picklable, JSON-able.

    ``kind`` names the function in :data:`TASK_KINDS`; ``road`` is a built-in road name or a
    road file path ("" for basis/calibrate tasks, which read ``roads``); ``settings`` is a
    sorted tuple of ``(name, value)`` pairs, a traffic setting a
    :class:`~lanegame.traffic.Traffic` value (:func:`task_settings`; text given here is parsed
    once, and the spec is written only at the edge: :meth:`to_json`, :attr:`plain_settings`);
    ``depends`` lists the ids of the tasks whose results this one reads."""

    kind: str
    road: str
    backend: str
    learner: str
    seed: int
    settings: tuple[tuple[str, Any], ...] = ()
    calibrated_on: str = ""
    roads: tuple[str, ...] = ()
    depends: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if any(k in TRAFFIC_SETTINGS and not isinstance(v, Traffic) for k, v in self.settings):
            object.__setattr__(self, "settings", tuple(task_settings(dict(self.settings))
                                                       .items()))

    @property
    def id(self) -> str:
        """Readable, file-name safe and unique: the cell's names plus a hash of the spec."""
        parts = [self.kind]
        if self.road:
            parts.append(Path(self.road).stem if self.road.endswith(".toml") else self.road)
        if self.backend:
            parts.append(self.backend + (f"@{self.calibrated_on}" if self.calibrated_on else ""))
        if self.learner:
            parts.append(self.learner)
        parts.append(f"s{self.seed}")
        digest = hashlib.sha1(self.to_json().encode()).hexdigest()[:8]
        return "-".join(parts) + "-" + digest

    def setting(self, name: str, default: Any = None) -> Any:
        return dict(self.settings).get(name, default)

    @property
    def traffic(self) -> Traffic:
        """The task's traffic mode (setting ``traffic``; default the thesis's)."""
        return self.setting("traffic", DEFAULT_TRAFFIC)

    @property
    def plain_settings(self) -> tuple[tuple[str, Any], ...]:
        """:attr:`settings` with JSON values (a traffic mode its spec): what a table's
        settings columns and the task's JSON hold."""
        return tuple((k, _plain(v)) for k, v in self.settings)

    def to_json(self) -> str:
        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return json.dumps({**data, "settings": self.plain_settings}, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> TaskSpec:
        d = json.loads(text)
        d["settings"] = tuple((k, v) for k, v in d["settings"])
        d["roads"] = tuple(d["roads"])
        d["depends"] = tuple(d["depends"])
        return cls(**d)


@dataclass(frozen=True)
class TaskKind:
    """A registered task kind.

    ``run(spec, out_dir) -> Path`` writes the task's result file atomically and returns its
    path (module-level, so a worker process can unpickle it); ``settings`` the suite settings
    it reads (a suite naming any other is refused, to catch typos); ``suite``: a suite's
    ``[batch]`` table may name it (else it is a dependency task the planner adds);
    ``grid_only``: it runs on ``backends = ["grid"]`` only; ``learns``: it needs
    ``batch.learners`` (and other kinds refuse them); ``stage``: plan order (dependency stages
    0-2 come first; stage 3 tasks write the metric rows of ``metrics.csv``)."""

    name: str
    run: Callable[[TaskSpec, Path], Path]
    settings: frozenset[str] = frozenset(DEFAULT_SETTINGS)
    suite: bool = True
    grid_only: bool = False
    learns: bool = False
    stage: int = 3

    @property
    def rows(self) -> bool:
        """Its result file holds rows of the batch's table."""
        return self.stage >= 3


def settings_tuple(settings: dict, keep: Callable[[str], bool] = lambda k: True) -> tuple:
    return tuple(sorted((k, v) for k, v in settings.items() if keep(k)))


def result_path(out_dir: Path, spec: TaskSpec) -> Path:
    return out_dir / "tasks" / f"{spec.id}.csv"


def replicates_path(result: Path) -> Path:
    """The per-replicate rows (``replicates.csv`` columns) beside a driving task's result."""
    return result.with_name(result.stem + ".replicates.csv")


def _suffix(spec: TaskSpec, names: tuple[str, ...]) -> str:
    chosen = [(k, v) for k, v in spec.plain_settings if k in names]
    if not chosen:
        return ""
    return "-" + hashlib.sha1(json.dumps(chosen).encode()).hexdigest()[:6]


def _basis_dir(out_dir: Path, spec: TaskSpec) -> Path:
    """Where the basis of ``spec``'s learner, seed and basis settings lives."""
    return out_dir / "basis" / f"{spec.learner}-s{spec.seed}{_suffix(spec, BASIS_SETTINGS)}"


def _calibration_path(out_dir: Path, spec: TaskSpec, backend: str) -> Path:
    """The calibration on ``backend`` for ``spec``'s seed and calibration settings."""
    name = f"{backend}-s{spec.seed}{_suffix(spec, CALIBRATE_SETTINGS)}"
    return out_dir / "calibration" / name / "calibration.json"


def _work_dir(out_dir: Path, spec: TaskSpec) -> Path:
    """Shared by the compose task of a road and its evaluate tasks on every backend: holds
    ``composites/<road>.npz`` and ``compositions/<road>/``, which the evaluate tasks reuse
    (same basis, same composition settings;
    :func:`lanegame.evaluation.runs.reusable_composition`) instead of composing again."""
    name = f"{spec.learner}-s{spec.seed}{_suffix(spec, BASIS_SETTINGS + COMPOSE_SETTINGS)}"
    return out_dir / "work" / name


def write_rows(path: Path, rows: list[dict], replicates: list[dict] | None = None) -> Path:
    """The task's rows into ``path``; with ``replicates`` its per-replicate rows beside it
    (:func:`replicates_path`), written first, so a result file never lacks them
    (:func:`lanegame.evaluation.batch_runs.write_rows` writes them)."""
    from ..evaluation import batch_runs

    return batch_runs.write_rows(path, rows, replicates,
                                 None if replicates is None else replicates_path(path))


# ----------------------------------------------------------------------------------------------
# Metrics of a drive


def drive_metrics(road, policy, steps: int, replicates: int, seed: int,
                  backend: str = "grid", traffic: Traffic = DEFAULT_TRAFFIC,
                  horizon: bool = False) -> tuple[dict, list[dict]]:
    """One row of :data:`METRIC_COLUMNS` for ``policy`` driven ``replicates`` times for
    ``steps`` steps on ``backend`` (``grid``: the batched simulator with ``road``'s traffic;
    ``highway``/``sumo``: the adapters' ``drive_records`` with the ``traffic`` mode,
    :mod:`lanegame.traffic`), and its rows of ``replicates.csv``. Replicate ``j`` is
    seeded by :func:`lanegame.seeds.replicate_seed` of (``seed``, road, traffic, ``j``), so
    every policy meets the same traffic. The exact long-run rates of the grid road model
    stand beside the grid's rows (NaN for a simulator, which has no exact model); with
    ``horizon`` (the grid with a simulator's calibrated traffic) also the exact expectation of
    a drive of ``steps`` steps (``horizon_*``), which the simulator's drives are tested
    against."""
    from ..adapters.registry import get_backend
    from ..grid import RoadModel
    from ..pipeline.evaluate import horizon_rates

    label = traffic.spec()
    seeds = replicate_seeds(seed, road.name, label, check_replicates(replicates))
    b = get_backend(backend)
    records = b.drive(road, policy, steps, seeds, 1,
                      None if b.exact else b.options(traffic))
    exact_off = exact_coll = exact_reward = float("nan")
    if b.exact:
        exact = RoadModel.from_road(road).long_run_rates(policy)
        exact_off, exact_coll = exact["off_paved"], exact["collisions"]
        exact_reward = exact["reward"]
    reps = replicate_rows(records, seeds, road=road.name, policy=policy.name, backend=backend,
                          traffic=label)
    row = metrics_from_replicates(pd.DataFrame(reps)).iloc[0].to_dict()
    row.update(exact_off_paved_rate=exact_off, exact_collision_rate=exact_coll,
               exact_reward_per_step=exact_reward)
    if horizon and b.exact:
        row.update(horizon_rates(RoadModel.from_road(road), policy, steps))
    return {c: row.get(c, float("nan")) for c in METRIC_COLUMNS}, reps


# ----------------------------------------------------------------------------------------------
# The built-in kinds


def _baseline_policies(road, names: tuple[str, ...]) -> list:
    """The thesis expert (4.3.1), the random policy (4.3.2) and a keep-lane policy, over the
    road's rows (C, L, N, 3)."""
    from ..grid import STAY, expert_policy, uniform_policy
    from ..grid.space import car_space

    C = car_space(road.lanes, road.region_length).size
    out = []
    for name in names:
        if name == "expert":
            out.append(expert_policy(road.terrain, road.region_length))
        elif name == "random":
            out.append(uniform_policy(road.lanes, road.rows, C))
        elif name == "keep-lane":
            table = np.zeros((C, road.lanes, road.rows, 3))
            table[..., STAY] = 1.0
            out.append(Policy(table, "keep-lane", {"kind": "keep-lane"}))
    return out


def _run_baselines(spec: TaskSpec, out_dir: Path, names: tuple[str, ...]) -> Path:
    from ..evaluation.basis_runs import load_calibration
    from ..pipeline.calibrate import calibrated_road

    road = load_road(spec.road)
    backend = spec.backend
    if backend == "grid-calibrated":
        path = _calibration_path(out_dir, spec, spec.calibrated_on)
        road, backend = calibrated_road(road, load_calibration(path)), "grid"
    steps = int(spec.setting("steps", DEFAULT_SETTINGS["steps"]))
    reps = int(spec.setting("replicates", DEFAULT_SETTINGS["replicates"]))
    traffic = spec.traffic
    rows, drives = [], []
    for pi in _baseline_policies(road, names):
        row, dr = drive_metrics(road, pi, steps, reps, spec.seed, backend,
                                DEFAULT_TRAFFIC if spec.calibrated_on else traffic,
                                horizon=bool(spec.calibrated_on))
        rows.append(row)
        drives.extend(dr)
    for row in rows + drives:
        row["traffic"] = traffic.spec()
        row["backend"] = spec.backend
    return write_rows(result_path(out_dir, spec), rows, drives)


def run_grid_expert(spec: TaskSpec, out_dir: Path) -> Path:
    """The expert (thesis 4.3.1) and the random baseline (4.3.2) on the grid."""
    if spec.backend != "grid":
        raise ValueError(f"kind grid-expert runs on the grid backend only, not {spec.backend}")
    return _run_baselines(spec, out_dir, ("expert", "random"))


def _run_baseline(spec: TaskSpec, out_dir: Path) -> Path:
    """Expert, random and keep-lane policies on any backend: no learning, so a cross-backend
    comparison that needs only the simulators."""
    return _run_baselines(spec, out_dir, ("expert", "random", "keep-lane"))


def _run_basis(spec: TaskSpec, out_dir: Path) -> Path:
    """Phase 1 (thesis Algorithm 2) on one basis road ``spec.road`` with learner
    ``spec.learner``: ``lanegame.pipeline.basis.learn_road``, seeded as ``lanegame basis
    --seed S`` seeds that road (the road's child of ``SeedSequence(S)`` in the basis list
    ``spec.roads``), so the primitives equal those of ``lanegame basis``. Writes
    ``DIR/basis/<learner>-s<seed>/policies/<road>.npz`` (what Phase 2 reads) and returns the
    road's row of ``basis.csv`` (``rows/<road>.csv``)."""
    from ..evaluation.basis_runs import write_primitive
    from ..pipeline import basis

    target = _basis_dir(out_dir, spec)
    names = {"basis_iterations": "iterations", "demos": "demos", "solver": "solver",
             "demos_from": "demos_from", "demo_steps": "demo_steps",
             "demo_traffic": "demo_traffic"}
    kwargs = {names[k]: v for k, v in spec.settings if k in names}  # demo_traffic: a Traffic
    cfg = basis.BasisConfig(learners=(spec.learner,), seed=spec.seed, workers=1, figures=False,
                            **kwargs)
    roads = list(spec.roads)
    seed_seq = road_seed(spec.seed, roads, spec.road)
    road = load_road(spec.road)
    result = basis.road_result(basis.learn_road(road, cfg, seed_seq))
    write_primitive(result.policies[spec.learner], road.name, target)
    return write_rows(target / "rows" / f"{road.name}.csv", list(result.rows))


def _run_calibrate(spec: TaskSpec, out_dir: Path) -> Path:
    """Grid traffic parameters estimated from a simulator's arrivals (on ``spec.roads``, names
    or files, under the simulator's ``traffic`` mode) -> calibration.json, manifest beside it."""
    import time

    from ..evaluation.basis_runs import write_calibration
    from ..pipeline.calibrate import CalibrateConfig, calibrate
    from ..scenarios import resolve_roads

    started = time.time()
    path = _calibration_path(out_dir, spec, spec.backend)
    settings = {k: v for k, v in spec.settings if k in CALIBRATE_SETTINGS}
    config = CalibrateConfig(spec.backend, tuple(spec.roads),
                             int(settings.get("calibration_steps", 2000)),
                             int(settings.get("calibration_episodes", 1)), int(spec.seed),
                             spec.traffic)
    result = calibrate(resolve_roads(list(spec.roads)), config, progress=False)
    return write_calibration(result, path, started)


def _composition_settings(spec: TaskSpec) -> dict:
    """The ``CompositionConfig`` fields among the task's settings (``compose_solver`` is the
    composition's ``solver``; plain ``solver`` is the basis learner's)."""
    names = {"iterations": "iterations", "values": "values", "nature": "nature",
             "compose_solver": "solver", "refresh_every": "refresh_every",
             "collision_weight": "collision_weight", "collision_budget": "collision_budget"}
    out = {names[k]: v for k, v in spec.settings if k in names}
    if "collision_weight" in out:  # a TOML integer is a weight too
        out["collision_weight"] = float(out["collision_weight"])
    if "collision_budget" in out:  # "off": the weight alone
        b = out["collision_budget"]
        out["collision_budget"] = None if b == "off" else float(b)
    return out


def _compose_in_work(road, basis, work: Path, cfg) -> RoadComposition:
    """The road's composition in the work directory (``lanegame evaluate``'s compose-or-reuse
    step): the one already there when composed from the same basis (a
    :class:`lanegame.pipeline.values.Basis`) with the same settings, else composed now and
    written there (``compositions/<road>/``, ``composites/``)."""
    from ..evaluation import runs
    from ..pipeline import evaluate

    rc = runs.reusable_composition(work, road, basis, cfg)
    if rc is None:
        _, rc = evaluate.composite_policies(road, basis, cfg, None, False)
        runs.write_composition(rc, work / "compositions" / road.name)
        runs.write_composites(work, road.name, rc.composites, cfg)
    return rc


def _run_compose(spec: TaskSpec, out_dir: Path) -> Path:
    """Phase 2 (thesis Algorithm 3) on one road with the learner's primitives, once for all
    backends: ``lanegame evaluate``'s own compose-or-reuse step (:func:`_compose_in_work`;
    its composites in ``work/composites/``, checked by basis hash and settings), so that the
    evaluate tasks of this road on every backend reuse the composite instead of composing
    again."""
    from ..learning.composition import CompositionConfig
    from ..pipeline import evaluate

    road = load_road(spec.road)
    work = _work_dir(out_dir, spec)  # made by the composition's writers
    comp = replace(CompositionConfig(), **_composition_settings(spec))
    # the worst case over nature's processes is lanegame compose's report, not the batch's
    cfg = evaluate.EvaluateConfig(composition=comp, nature_table=False)
    from ..evaluation.basis_runs import load_basis

    _compose_in_work(road, load_basis(_basis_dir(out_dir, spec)), work, cfg)
    return work / "composites" / f"{road.name}.npz"


def _run_evaluate(spec: TaskSpec, out_dir: Path) -> Path:
    """The road's composite and every primitive driven on the backend
    (``lanegame.pipeline.evaluate.evaluate_roads`` on the composition in the work directory,
    :func:`_compose_in_work`; thesis 4.5, docs/model.md section 5): rows with
    :data:`METRIC_COLUMNS`. The same policies (composed on the grid with the road's own
    traffic) go to every backend, so backends are compared on identical strategies;
    ``grid-calibrated`` drives them on the grid with the simulator's calibrated traffic."""
    from ..evaluation.basis_runs import load_basis, load_calibration
    from ..learning.composition import CompositionConfig
    from ..pipeline import evaluate

    calibrated = calibration = None
    backend = spec.backend
    if backend == "grid-calibrated":
        calibrated, backend = _calibration_path(out_dir, spec, spec.calibrated_on), "grid"
        calibration = load_calibration(calibrated)
    road = load_road(spec.road)
    comp = replace(CompositionConfig(), **_composition_settings(spec))
    cfg = evaluate.EvaluateConfig(
        int(spec.setting("steps", DEFAULT_SETTINGS["steps"])),
        int(spec.setting("replicates", DEFAULT_SETTINGS["replicates"])), backend, 1,
        int(spec.seed), None if calibrated is None else str(calibrated), comp,
        traffic=spec.traffic,
        # the exact front is evaluate's and reproduce's (front.csv), not the batch's
        front=False)
    basis = load_basis(_basis_dir(out_dir, spec))
    work = _work_dir(out_dir, spec)  # made by the compose task's writers
    rc = _compose_in_work(road, basis, work, cfg)
    result = evaluate.evaluate_roads([road], basis, cfg, calibration, {road.name: rc},
                                     progress=False)
    frame = result.metrics.copy()
    frame["backend"] = spec.backend
    reps = result.replicates.to_dict("records")
    for r in reps:
        r["backend"] = spec.backend
    return write_rows(result_path(out_dir, spec), frame.to_dict("records"), reps)


_DRIVES = frozenset(DEFAULT_SETTINGS)

#: Task kind name -> :class:`TaskKind`.
TASK_KINDS: dict[str, TaskKind] = {k.name: k for k in (
    TaskKind("basis", _run_basis, frozenset(BASIS_SETTINGS), suite=False, stage=0),
    TaskKind("calibrate", _run_calibrate, frozenset(CALIBRATE_SETTINGS), suite=False, stage=1),
    TaskKind("compose", _run_compose, frozenset(BASIS_SETTINGS + COMPOSE_SETTINGS),
             suite=False, stage=2),
    TaskKind("evaluate", _run_evaluate,
             _DRIVES | frozenset(BASIS_SETTINGS + CALIBRATE_SETTINGS + COMPOSE_SETTINGS
                                 + YARDSTICK_SETTINGS),
             learns=True),
    TaskKind("baseline", _run_baseline, _DRIVES | frozenset(CALIBRATE_SETTINGS)),
    TaskKind("grid-expert", run_grid_expert, _DRIVES, grid_only=True),
)}


def register_task_kind(kind: TaskKind) -> None:
    """Add (or replace) a task kind. ``kind.run`` must be importable by name in a worker
    process (a module-level function of a module on the workers' ``sys.path``)."""
    TASK_KINDS[kind.name] = kind


def unregister_task_kind(name: str) -> None:
    """Remove a task kind added with :func:`register_task_kind`."""
    TASK_KINDS.pop(name, None)


def get_kind(name: str) -> TaskKind:
    try:
        return TASK_KINDS[name]
    except KeyError:
        raise UserError(f"task kind {name!r} is not registered (known: "
                        f"{', '.join(TASK_KINDS)})") from None


def run_task(spec: TaskSpec, out_dir) -> Path:
    """Run one task in this process and return the path of its result file (written
    atomically, so it either exists complete or not at all)."""
    return Path(get_kind(spec.kind).run(spec, Path(out_dir)))
