"""``lanegame batch SUITE [--workers N] [--executor local|dask] [--scheduler ADDRESS]
[--resume] [--quick] [--retries K] --out DIR``: run a suite's batch of tasks.

A suite file (:mod:`lanegame.scenarios`) declares a batch in its ``[batch]`` table::

    [batch]
    kind = "evaluate"           # task kind (below)
    backends = ["grid", "highway", "sumo", "grid-calibrated"]
    learners = ["mwal"]         # phase-1 learners; one basis task per basis road, learner, seed
    seeds = [0]                 # one task per seed (default [0])
    calibrate = ["highway", "sumo"]  # simulators whose traffic calibrates "grid-calibrated"
    [batch.settings]            # passed to every task; a list sweeps (one task per value)
    steps = 4500
    replicates = 20
    [batch.quick]               # replaces settings under --quick (small budget, CI)
    steps = 300

The batch is the product roads x backends x learners x seeds x settings: one *task* per cell
(:class:`TaskSpec`, a frozen, picklable dataclass), run by the module-level
:func:`run_task` ``(spec, out_dir) -> path of its result file``. Work shared by many cells is a
dependency task run once and cached on disk: the primitives of one learner (one ``basis`` task
per basis road, ``DIR/basis/<learner>-s<seed>[-<hash>]/policies/<road>.npz``) and the traffic
calibration on one simulator (``calibrate`` tasks,
``DIR/calibration/<backend>-s<seed>[-<hash>]/calibration.json``), which feeds the
``grid-calibrated`` rows (column ``calibrated_on``). ``<hash>`` names the basis (calibration)
settings when the suite sets any, so a sweep over them keeps each version apart.

Task kinds: ``evaluate`` (basis -> composition -> drives on a backend; thesis 4.5, MODEL.md
section 5), ``baseline`` (the expert, random and keep-lane policies on any backend: no
learning), ``grid-expert`` (the thesis expert and the random baseline, thesis 4.3, driven on
the grid: no learning, fast), and two kinds that test the runner itself: ``flaky`` (fails its
first attempt, then runs as ``grid-expert``) and ``fail`` (always fails on the road named by
setting ``fail_road``, default every road, and runs as ``grid-expert`` on the others).

Run directory ``DIR``:

- ``ledger.sqlite``: one row per task (id, spec JSON, state pending/running/done/failed,
  attempts, seconds, error, result path), written by the coordinating process only;
- ``tasks/<id>.csv``: each evaluation task's rows, written atomically (temp file + rename);
- ``metrics.csv`` and ``metrics.parquet``: all rows, in plan order, with the columns of
  ``lanegame evaluate`` followed by the task's settings columns
  (load with ``pandas.read_parquet("DIR/metrics.parquet")``);
- ``manifest.json``.

A failed task is retried up to ``--retries`` times (not when it failed on bad input, a
:class:`UserError`), then recorded failed; the others go on (tasks that depend on it are
recorded failed too). ``--resume`` continues an interrupted run
(even one killed with ``kill -9``): finished tasks are skipped, tasks left running are run
again, and the table ends up identical to an uninterrupted run's, because each task's numbers
depend only on its spec (its random generator is seeded from the task's seed and cell).

Distributed execution (``--executor dask``). Without ``--scheduler`` a
``LocalCluster`` of ``--workers`` single-threaded worker *processes* on 127.0.0.1 is started
(libsumo runs one simulation per process, so SUMO tasks need process workers). To use other
machines, install lanegame (with its extras, e.g. ``pip install 'lanegame[all]'``) on each
machine, make ``DIR`` visible at the same path on all of them (a shared file system: tasks read
their dependencies' files and write their results there), then::

    dask scheduler                                   # on the head node; listens on :8786
    dask worker tcp://HEAD:8786 --nthreads 1         # on each machine, once per core
    lanegame batch compare --executor dask --scheduler tcp://HEAD:8786 --out /shared/runs/x

(``--nthreads 1``: one task per worker process; start several workers, or add
``--nworkers N``, to use N cores of a machine.)
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import io
import itertools
import json
import os
import sqlite3
import sys
import threading
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import UserError
from ..grid.space import Policy
from ..runio import atomic_write_bytes, atomic_write_text, prepare_output_dir, write_manifest
from ..scenarios import Suite, load_road, load_suite
from .evaluate import COLUMNS as METRIC_COLUMNS
from .evaluate import metrics_from_records

__all__ = [
    "METRIC_COLUMNS",
    "TASK_KINDS",
    "BatchConfig",
    "BatchResult",
    "Ledger",
    "TaskSpec",
    "plan_tasks",
    "register",
    "run_batch",
    "run_task",
]

#: Columns every batch row adds after :data:`METRIC_COLUMNS`, before the settings.
TASK_COLUMNS = ("task", "kind", "learner", "seed", "calibrated_on")

SIMULATORS = ("highway", "sumo")
BACKENDS = ("grid", *SIMULATORS, "grid-calibrated")
# Settings read by the dependency tasks; a sweep over any other setting shares their results.
BASIS_SETTINGS = ("basis_iterations", "demos", "demo_steps", "solver", "demos_from")
CALIBRATE_SETTINGS = ("calibration_steps", "calibration_episodes")
COMPOSE_SETTINGS = ("iterations", "values", "nature", "compose_solver", "refresh_every")
DEFAULT_SETTINGS = {"steps": 4500, "replicates": 20}

LEDGER = "ledger.sqlite"
STATES = ("pending", "running", "done", "failed")


# ----------------------------------------------------------------------------------------------
# Tasks


@dataclass(frozen=True)
class TaskSpec:
    """One cell of a batch: what to run, with which settings. Plain data, picklable, JSON-able.

    ``kind`` names the function in :data:`TASK_KINDS`; ``road`` is a built-in road name or a
    road file path ("" for basis/calibrate tasks, which read ``roads``); ``settings`` is a
    sorted tuple of ``(name, value)`` pairs; ``depends`` lists the ids of the tasks whose
    results this one reads."""

    kind: str
    road: str
    backend: str
    learner: str
    seed: int
    settings: tuple[tuple[str, Any], ...] = ()
    calibrated_on: str = ""
    roads: tuple[str, ...] = ()
    depends: tuple[str, ...] = ()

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

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> TaskSpec:
        d = json.loads(text)
        d["settings"] = tuple((k, v) for k, v in d["settings"])
        d["roads"] = tuple(d["roads"])
        d["depends"] = tuple(d["depends"])
        return cls(**d)


def _settings_tuple(settings: dict, keep: Callable[[str], bool] = lambda k: True) -> tuple:
    return tuple(sorted((k, v) for k, v in settings.items() if keep(k)))


def _rng(spec: TaskSpec, *salt: str) -> np.random.Generator:
    """The task's generator: seeded by the seed and the cell (never by attempt or order), so a
    resumed or retried task draws the same numbers."""
    words = [spec.seed] + [zlib.crc32(s.encode()) for s in (spec.road, spec.backend, *salt)]
    return np.random.default_rng(words)


def _result_path(out_dir: Path, spec: TaskSpec) -> Path:
    return out_dir / "tasks" / f"{spec.id}.csv"


def _suffix(spec: TaskSpec, names: tuple[str, ...]) -> str:
    chosen = [(k, v) for k, v in spec.settings if k in names]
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


def _write_rows(path: Path, rows: list[dict]) -> Path:
    atomic_write_text(path, pd.DataFrame(rows).to_csv(index=False))
    return path


def drive_metrics(road, policy, steps: int, replicates: int, rng: np.random.Generator,
                  backend: str = "grid") -> dict:
    """One row of :data:`METRIC_COLUMNS` for ``policy`` driven ``replicates`` times for
    ``steps`` steps on ``backend`` (``grid``: the batched simulator with ``road``'s traffic;
    ``highway``/``sumo``: the adapters' ``drive_records``, one seed per replicate drawn from
    ``rng``). The exact long-run rates of the grid road model stand beside the grid's rows
    (NaN for a simulator, which has no exact model)."""
    from ..grid import RoadModel, simulate_road

    if backend == "grid":
        records = [simulate_road(road, policy, replicates, steps, rng, record=True).records]
        exact = RoadModel.from_road(road).long_run_rates(policy)
        exact_off, exact_coll = exact["off_paved"], exact["collisions"]
    else:
        adapter = _require(f"lanegame.adapters.{backend}", f"backend {backend}")
        seeds = rng.integers(0, 2**31 - 1, size=replicates)
        records = [adapter.drive_records(road, policy, steps, int(s)) for s in seeds]
        exact_off = exact_coll = float("nan")
    row = {"road": road.name, "policy": policy.name, "backend": backend}
    row.update(metrics_from_records(records))
    row.update(exact_off_paved_rate=exact_off, exact_collision_rate=exact_coll)
    return {c: row[c] for c in METRIC_COLUMNS}


def _baseline_policies(road, names: tuple[str, ...]) -> list:
    """The thesis expert (4.3.1), the random policy (4.3.2) and a keep-lane policy, over the
    road's rows (C, L, N, 3)."""
    from ..grid import STAY, Policy, expert_policy, uniform_policy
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


def _calibrated_road(road, out_dir: Path, spec: TaskSpec):
    cal = json.loads(_calibration_path(out_dir, spec, spec.calibrated_on).read_text())
    return road.with_traffic(cal["spawn_probability"], cal["lane_weights"])


def _run_baselines(spec: TaskSpec, out_dir: Path, names: tuple[str, ...]) -> Path:
    road = load_road(spec.road)
    backend = spec.backend
    if backend == "grid-calibrated":
        road, backend = _calibrated_road(road, out_dir, spec), "grid"
    steps = int(spec.setting("steps", DEFAULT_SETTINGS["steps"]))
    reps = int(spec.setting("replicates", DEFAULT_SETTINGS["replicates"]))
    rows = [drive_metrics(road, pi, steps, reps, _rng(spec, pi.name), backend)
            for pi in _baseline_policies(road, names)]
    for row in rows:
        row["backend"] = spec.backend
    return _write_rows(_result_path(out_dir, spec), rows)


def _run_grid_expert(spec: TaskSpec, out_dir: Path) -> Path:
    """The expert (thesis 4.3.1) and the random baseline (4.3.2) on the grid."""
    if spec.backend != "grid":
        raise ValueError(f"kind grid-expert runs on the grid backend only, not {spec.backend}")
    return _run_baselines(spec, out_dir, ("expert", "random"))


def _run_baseline(spec: TaskSpec, out_dir: Path) -> Path:
    """Expert, random and keep-lane policies on any backend: no learning, so a cross-backend
    comparison that needs only the simulators."""
    return _run_baselines(spec, out_dir, ("expert", "random", "keep-lane"))


def _run_flaky(spec: TaskSpec, out_dir: Path) -> Path:
    """Fails its first attempt (a marker file remembers it), then runs as ``grid-expert``."""
    marker = out_dir / "tasks" / f"{spec.id}.first-attempt"
    if not marker.exists():
        atomic_write_text(marker, "failed once\n")
        raise RuntimeError("flaky task: first attempt fails on purpose")
    return _run_grid_expert(spec, out_dir)


def _run_fail(spec: TaskSpec, out_dir: Path) -> Path:
    """Always fails on the road named by setting ``fail_road`` (default ``"*"``: every road);
    runs as ``grid-expert`` on the others."""
    target = spec.setting("fail_road", "*")
    if target in ("*", spec.road, Path(spec.road).stem):
        raise RuntimeError("fail task: always fails on purpose")
    return _run_grid_expert(spec, out_dir)


def _require(module: str, what: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise RuntimeError(f"{what} needs {module}, which is not available: {exc}") from None


def _run_basis(spec: TaskSpec, out_dir: Path) -> Path:
    """Phase 1 (thesis Algorithm 2) on one basis road ``spec.road`` with learner
    ``spec.learner``: ``lanegame.evaluation.basis.learn_road``, seeded as ``lanegame basis
    --seed S`` seeds that road (the road's child of ``SeedSequence(S)`` in the basis list
    ``spec.roads``), so the primitives equal those of ``lanegame basis``. Writes
    ``DIR/basis/<learner>-s<seed>/policies/<road>.npz`` (what Phase 2 reads) and returns the
    road's row of ``basis.csv`` (``rows/<road>.csv``)."""
    basis = _require("lanegame.evaluation.basis", "a basis task")
    target = _basis_dir(out_dir, spec)
    names = {"basis_iterations": "iterations", "demos": "demos", "solver": "solver",
             "demos_from": "demos_from", "demo_steps": "demo_steps"}
    kwargs = {names[k]: v for k, v in spec.settings if k in names}
    cfg = basis.BasisConfig(learners=(spec.learner,), seed=spec.seed, workers=1, figures=False,
                            **kwargs)
    roads = list(spec.roads)
    seed_seq = np.random.SeedSequence(spec.seed).spawn(len(roads))[roads.index(spec.road)]
    road = load_road(spec.road)
    result = basis.learn_road(road, cfg, seed_seq)
    table, meta = result["policies"][spec.learner]
    Policy(table, f"{road.name}:{spec.learner}", {}).save(
        target / "policies" / f"{road.name}.npz", **meta)
    return _write_rows(target / "rows" / f"{road.name}.csv", result["rows"])


def _run_calibrate(spec: TaskSpec, out_dir: Path) -> Path:
    """Grid traffic parameters estimated from a simulator's arrivals -> calibration.json."""
    calibrate = _require("lanegame.evaluation.calibrate", "a calibrate task")
    path = _calibration_path(out_dir, spec, spec.backend)
    kwargs = {k: v for k, v in spec.settings if k in CALIBRATE_SETTINGS}
    return Path(calibrate.batch_calibrate(list(spec.roads), spec.backend, spec.seed, path,
                                          **kwargs))


def _work_dir(out_dir: Path, spec: TaskSpec) -> Path:
    """Shared by the compose task of a road and its evaluate tasks on every backend: holds
    ``composites/<road>.npz``, which ``evaluate.batch_evaluate`` reuses (same basis, same
    composition settings) instead of composing again."""
    name = f"{spec.learner}-s{spec.seed}{_suffix(spec, BASIS_SETTINGS + COMPOSE_SETTINGS)}"
    return out_dir / "work" / name


def _composition_settings(spec: TaskSpec) -> dict:
    """The ``CompositionConfig`` fields among the task's settings (``compose_solver`` is the
    composition's ``solver``; plain ``solver`` is the basis learner's)."""
    names = {"iterations": "iterations", "values": "values", "nature": "nature",
             "compose_solver": "solver", "refresh_every": "refresh_every"}
    return {names[k]: v for k, v in spec.settings if k in names}


def _run_compose(spec: TaskSpec, out_dir: Path) -> Path:
    """Phase 2 (thesis Algorithm 3) on one road with the learner's primitives, once for all
    backends: ``lanegame evaluate``'s own compose-or-reuse step (its composites in
    ``work/composites/``, checked by basis hash and settings), so that the evaluate tasks of
    this road on every backend reuse the composite instead of composing again."""
    from ..learning.composition import CompositionConfig

    evaluate = _require("lanegame.evaluation.evaluate", "a compose task")
    road = load_road(spec.road)
    work = prepare_output_dir(_work_dir(out_dir, spec), "work")
    comp = replace(CompositionConfig(), **_composition_settings(spec))
    # the worst case over nature's processes is lanegame compose's report, not the batch's
    cfg = evaluate.EvaluateConfig(composition=comp, nature_table=False)
    evaluate.composite_policies(road, _basis_dir(out_dir, spec), cfg, work, False)
    return work / "composites" / f"{road.name}.npz"


def _run_evaluate(spec: TaskSpec, out_dir: Path) -> Path:
    """The road's composite and every primitive driven on the backend
    (``lanegame.evaluation.evaluate.batch_evaluate``; thesis 4.5, MODEL.md section 5): rows
    with :data:`METRIC_COLUMNS`. The same policies (composed on the grid with the road's own
    traffic) go to every backend, so backends are compared on identical strategies;
    ``grid-calibrated`` drives them on the grid with the simulator's calibrated traffic."""
    evaluate = _require("lanegame.evaluation.evaluate", "an evaluate task")
    calibrated = None
    backend = spec.backend
    if backend == "grid-calibrated":
        calibrated, backend = _calibration_path(out_dir, spec, spec.calibrated_on), "grid"
    rows = evaluate.batch_evaluate(
        spec.road, backend, _basis_dir(out_dir, spec), _work_dir(out_dir, spec), _rng(spec),
        calibrated=calibrated, steps=int(spec.setting("steps", DEFAULT_SETTINGS["steps"])),
        replicates=int(spec.setting("replicates", DEFAULT_SETTINGS["replicates"])),
        **_composition_settings(spec))
    rows = pd.DataFrame(rows)
    rows["backend"] = spec.backend
    return _write_rows(_result_path(out_dir, spec), rows.to_dict("records"))


#: Task kind -> function ``(spec, out_dir) -> result path``.
TASK_KINDS: dict[str, Callable[[TaskSpec, Path], Path]] = {
    "grid-expert": _run_grid_expert,
    "baseline": _run_baseline,
    "flaky": _run_flaky,
    "fail": _run_fail,
    "basis": _run_basis,
    "calibrate": _run_calibrate,
    "compose": _run_compose,
    "evaluate": _run_evaluate,
}
_KIND_ORDER = {"basis": 0, "calibrate": 1, "compose": 2}
# Kinds a suite's [batch] table may name (the others are dependency tasks planned for it).
SUITE_KINDS = ("evaluate", "baseline", "grid-expert", "flaky", "fail")


def run_task(spec: TaskSpec, out_dir: str | os.PathLike) -> Path:
    """Run one task in this process and return the path of its result file (written
    atomically, so it either exists complete or not at all)."""
    return Path(TASK_KINDS[spec.kind](spec, Path(out_dir)))


def _execute(spec: TaskSpec, out_dir: str) -> tuple[str, float]:
    """What a worker runs: :func:`run_task` and its wall time in seconds."""
    t0 = time.perf_counter()
    path = run_task(spec, out_dir)
    return str(path), time.perf_counter() - t0


# ----------------------------------------------------------------------------------------------
# Planning


def _expand_settings(settings: dict) -> list[dict]:
    """The cartesian product of the list-valued settings (a scalar is a one-value list)."""
    keys = sorted(settings)
    values = [v if isinstance(v, list) else [v] for v in (settings[k] for k in keys)]
    return [dict(zip(keys, combo)) for combo in itertools.product(*values)]


def _check_names(items: list[str], allowed: tuple, source: str, key: str) -> None:
    for k, item in enumerate(items, start=1):
        if item not in allowed:
            raise UserError(f"{source}: batch.{key}: entry {k}: unknown {key[:-1]} {item!r} "
                            f"(known: {', '.join(allowed)})")


def batch_settings(suite: Suite, quick: bool) -> dict:
    """The settings table of the suite's batch, with the ``quick`` table laid over it."""
    batch = suite.data["batch"]
    settings = dict(batch.get("settings", {}))
    if quick:
        settings.update(batch.get("quick", {}))
    return settings


def plan_tasks(suite: Suite, quick: bool = False) -> list[TaskSpec]:
    """All tasks of a suite's batch, dependencies before the tasks that read them."""
    source = suite.source
    batch = suite.data.get("batch")
    if batch is None:
        raise UserError(f"{source}: batch: missing table (this suite declares no batch; add a "
                        f"[batch] table with kind and backends)")
    kind = batch["kind"]
    if kind not in SUITE_KINDS:
        raise UserError(f"{source}: batch.kind: unknown task kind {kind!r} "
                        f"(known: {', '.join(SUITE_KINDS)})")
    backends = list(batch["backends"])
    _check_names(backends, BACKENDS, source, "backends")
    calibrate = list(batch.get("calibrate", []))
    _check_names(calibrate, SIMULATORS, source, "calibrate")
    if "grid-calibrated" in backends and not calibrate:
        raise UserError(f"{source}: batch.calibrate: missing key (backend grid-calibrated needs "
                        f"the simulators to calibrate on, e.g. calibrate = [\"sumo\"])")
    if calibrate and "grid-calibrated" not in backends:
        raise UserError(f"{source}: batch.calibrate: given but batch.backends has no "
                        f"grid-calibrated")
    seeds = list(batch.get("seeds", [0]))
    learners = list(batch.get("learners", []))
    if kind == "evaluate" and not learners:
        raise UserError(f"{source}: batch.learners: missing key (kind evaluate learns a basis "
                        f"per learner, e.g. learners = [\"mwal\"])")
    if kind != "evaluate":
        if learners:
            raise UserError(f"{source}: batch.learners: kind {kind} learns nothing")
        if kind != "baseline" and backends != ["grid"]:
            raise UserError(f"{source}: batch.backends: kind {kind} runs on [\"grid\"] only")
        learners = ["expert"]
    settings = batch_settings(suite, quick)
    cells = _expand_settings({**DEFAULT_SETTINGS, **settings})

    tasks: dict[str, TaskSpec] = {}

    def add(spec: TaskSpec) -> str:
        tasks.setdefault(spec.id, spec)
        return spec.id

    for seed, learner, cell in itertools.product(seeds, learners, cells):
        deps: tuple[str, ...] = ()
        if kind == "evaluate":  # one task per basis road, shared by every evaluation
            deps = tuple(add(TaskSpec("basis", b, "", learner, seed,
                                      _settings_tuple(cell, lambda k: k in BASIS_SETTINGS),
                                      roads=suite.basis)) for b in suite.basis)
        composed: dict[str, str] = {}
        if kind == "evaluate":  # one composite per road, driven on every backend
            for road in suite.roads:
                composed[road] = add(TaskSpec(
                    "compose", road, "", learner, seed,
                    _settings_tuple(cell, lambda k: k in BASIS_SETTINGS + COMPOSE_SETTINGS),
                    roads=suite.basis, depends=deps))
        for road, backend in itertools.product(suite.roads, backends):
            on = calibrate if backend == "grid-calibrated" else [""]
            for sim in on:
                more = (composed[road],) if road in composed else ()
                if sim:
                    more += (add(TaskSpec("calibrate", "", sim, "", seed,
                                         _settings_tuple(cell,
                                                         lambda k: k in CALIBRATE_SETTINGS),
                                         roads=suite.roads)),)
                add(TaskSpec(kind, road, backend, learner, seed, _settings_tuple(cell),
                             calibrated_on=sim, roads=suite.basis if composed else (),
                             depends=more or deps))
    order = sorted(tasks.values(), key=lambda s: _KIND_ORDER.get(s.kind, 3))
    return order


# ----------------------------------------------------------------------------------------------
# Ledger


class Ledger:
    """``DIR/ledger.sqlite``: the state of every task. Only the coordinating process writes
    it (workers never touch it), each change committed at once, so a killed run leaves a
    consistent ledger behind."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.db = sqlite3.connect(str(self.path), isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
        self.db.execute(
            "CREATE TABLE IF NOT EXISTS tasks (id TEXT PRIMARY KEY, position INTEGER, "
            "spec TEXT NOT NULL, state TEXT NOT NULL, attempts INTEGER NOT NULL DEFAULT 0, "
            "seconds REAL, error TEXT, result TEXT)")

    def close(self) -> None:
        self.db.close()

    def get_meta(self, key: str) -> str | None:
        row = self.db.execute("SELECT value FROM meta WHERE key=?", (key,)).fetchone()
        return None if row is None else row[0]

    def set_meta(self, key: str, value: str) -> None:
        self.db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))

    def add_tasks(self, specs: list[TaskSpec]) -> None:
        with self.db:
            self.db.execute("BEGIN")
            for k, spec in enumerate(specs):
                self.db.execute("INSERT OR IGNORE INTO tasks (id, position, spec, state) "
                                "VALUES (?, ?, ?, 'pending')", (spec.id, k, spec.to_json()))

    def rows(self) -> list[dict]:
        cur = self.db.execute("SELECT id, position, spec, state, attempts, seconds, error, "
                              "result FROM tasks ORDER BY position")
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r)) for r in cur.fetchall()]

    def state(self, task_id: str) -> str:
        return self.db.execute("SELECT state FROM tasks WHERE id=?", (task_id,)).fetchone()[0]

    def mark(self, task_id: str, state: str, **fields) -> None:
        assert state in STATES
        sets = ", ".join(["state=?"] + [f"{k}=?" for k in fields])
        self.db.execute(f"UPDATE tasks SET {sets} WHERE id=?",
                        (state, *fields.values(), task_id))

    def start_attempt(self, task_id: str) -> int:
        self.db.execute("UPDATE tasks SET state='running', attempts=attempts+1 WHERE id=?",
                        (task_id,))
        return self.db.execute("SELECT attempts FROM tasks WHERE id=?",
                               (task_id,)).fetchone()[0]


# ----------------------------------------------------------------------------------------------
# Executors


def _watch_parent(parent: int) -> None:
    """Worker initializer: exit when the coordinator dies (e.g. ``kill -9``), instead of
    lingering as an orphan that keeps a core busy."""
    def watch():
        while True:
            if os.getppid() != parent:
                os._exit(1)
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True).start()


class _LocalExecutor:
    """A process pool (spawned processes: no state shared with the coordinator; one
    simulation per process, as libsumo needs)."""

    def __init__(self, workers: int):
        import multiprocessing

        self.workers = workers
        self._ctx = multiprocessing.get_context("spawn")
        self._new_pool()

    def _new_pool(self) -> None:
        from concurrent.futures import ProcessPoolExecutor

        self.pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=self._ctx,
                                        initializer=_watch_parent, initargs=(os.getpid(),))

    def submit(self, spec: TaskSpec, out_dir: str, attempt: int):
        return self.pool.submit(_execute, spec, out_dir)

    def wait_any(self, futures):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(futures, return_when=FIRST_COMPLETED)
        return done

    def broken(self, exc: BaseException) -> bool:
        """A worker died (segfault, OOM kill): the pool is unusable; start a new one."""
        from concurrent.futures.process import BrokenProcessPool

        if isinstance(exc, BrokenProcessPool):
            self.pool.shutdown(wait=False, cancel_futures=True)
            self._new_pool()
            return True
        return False

    def close(self, wait: bool = True) -> None:
        self.pool.shutdown(wait=wait, cancel_futures=True)  # a second call does nothing


class _DaskExecutor:
    """The same tasks on a Dask distributed cluster (``scheduler`` address, or a LocalCluster of
    ``workers`` single-threaded processes on loopback)."""

    def __init__(self, workers: int, scheduler: str | None):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise UserError("--executor dask: needs dask[distributed] "
                            "(pip install 'lanegame[dask]')") from None
        self.cluster = None
        try:
            if scheduler:
                self.client = Client(scheduler, timeout="20s")
            else:
                self.cluster = LocalCluster(processes=True, n_workers=workers,
                                            threads_per_worker=1, host="127.0.0.1",
                                            dashboard_address=None)
                self.client = Client(self.cluster)
        except (OSError, TimeoutError) as exc:
            raise UserError(f"--scheduler: cannot reach {scheduler}: {exc}") from None

    def submit(self, spec: TaskSpec, out_dir: str, attempt: int):
        # retries are the ledger's business, not Dask's; a unique key per attempt
        return self.client.submit(_execute, spec, out_dir, key=f"{spec.id}-a{attempt}",
                                  pure=False, retries=0)

    def wait_any(self, futures):
        from distributed import wait

        return wait(list(futures), return_when="FIRST_COMPLETED").done

    def broken(self, exc: BaseException) -> bool:
        return False  # Dask reschedules work of a lost worker itself, or raises KilledWorker

    def close(self, wait: bool = True) -> None:
        if self.client is None:
            return
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        self.client = self.cluster = None


# ----------------------------------------------------------------------------------------------
# The runner


@dataclass(frozen=True)
class BatchConfig:
    """``lanegame batch`` options."""

    suite: str                    # suite name or file
    out: str                      # run directory
    workers: int = 1              # worker processes
    executor: str = "local"       # local | dask
    scheduler: str | None = None  # dask scheduler address (tcp://host:8786)
    resume: bool = False          # continue the run in ``out``
    quick: bool = False           # the suite's [batch.quick] budget
    retries: int = 2              # extra attempts of a failing task


@dataclass(frozen=True)
class BatchResult:
    out: Path
    done: int
    failed: int
    table: pd.DataFrame


_RUN_MARKERS = (LEDGER, "metrics.csv", "metrics.parquet", "manifest.json", "tasks")


def _fingerprint(suite: Suite, quick: bool, specs: list[TaskSpec]) -> str:
    ids = "\n".join(s.id for s in specs)
    return json.dumps({"suite": suite.name, "quick": quick,
                       "tasks": hashlib.sha1(ids.encode()).hexdigest()})


def _one_line(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".strip()
    return " ".join(text.split())[:500]


def combine(out: Path, specs: list[TaskSpec], ledger: Ledger) -> pd.DataFrame:
    """All done tasks' rows, in plan order: :data:`METRIC_COLUMNS`, :data:`TASK_COLUMNS`, then
    the settings columns (sorted)."""
    by_id = {s.id: s for s in specs}
    frames = []
    setting_names: set[str] = set()
    for row in ledger.rows():
        spec = by_id.get(row["id"])
        if spec is None or row["state"] != "done" or spec.kind in _KIND_ORDER:
            continue
        df = pd.read_csv(out / row["result"])
        extra = {"task": spec.id, "kind": spec.kind, "learner": spec.learner,
                 "seed": spec.seed, "calibrated_on": spec.calibrated_on}
        for name, value in spec.settings:
            if name not in METRIC_COLUMNS:
                extra[name] = value
                setting_names.add(name)
        for k, v in extra.items():
            df[k] = v
        frames.append(df)
    columns = list(METRIC_COLUMNS) + list(TASK_COLUMNS) + sorted(setting_names)
    if not frames:
        return pd.DataFrame(columns=columns)
    table = pd.concat(frames, ignore_index=True)
    for c in columns:
        if c not in table:
            table[c] = None
    table["calibrated_on"] = table["calibrated_on"].fillna("").astype(str)
    return table[columns]


def run_batch(config: BatchConfig, progress: bool = True) -> BatchResult:
    """Run (or resume) a suite's batch into ``config.out``; see the module docstring."""
    started = time.time()
    if config.workers < 1:
        raise UserError(f"--workers: {config.workers}: need at least 1")
    if config.retries < 0:
        raise UserError(f"--retries: {config.retries}: need 0 or more")
    if config.executor not in ("local", "dask"):
        raise UserError(f"--executor: {config.executor!r}: expected local or dask")
    if config.scheduler and config.executor != "dask":
        raise UserError("--scheduler: only with --executor dask")
    suite = load_suite(config.suite)
    specs = plan_tasks(suite, config.quick)
    for road in suite.roads:  # validate the roads before anything is written
        load_road(road)
    out_path = Path(config.out)
    if out_path.is_dir() and not config.resume:
        held = [m for m in _RUN_MARKERS if (out_path / m).exists()]
        if held:
            raise UserError(f"{out_path}: --out: holds a previous run ({held[0]}); use --resume "
                            f"to continue it, or choose another directory")
    # start (or reach) the workers before writing anything: a cluster that cannot be reached
    # leaves no half-made run directory behind
    executor = (_LocalExecutor(config.workers) if config.executor == "local"
                else _DaskExecutor(config.workers, config.scheduler))
    try:
        out = prepare_output_dir(out_path, "--out").resolve()
    except BaseException:
        executor.close(wait=False)
        raise
    fingerprint = _fingerprint(suite, config.quick, specs)
    ledger = Ledger(out / LEDGER)
    try:
        previous = ledger.get_meta("plan")
        if previous is not None and previous != fingerprint:
            raise UserError(f"{out}: --resume: this run was started with another suite or "
                            f"budget ({json.loads(previous)['suite']}, quick="
                            f"{json.loads(previous)['quick']}); choose another directory")
        if previous is None:
            ledger.add_tasks(specs)  # idempotent, so a kill between these two lines is harmless
            ledger.set_meta("plan", fingerprint)
        return _run(config, suite, specs, out, ledger, executor, started, progress)
    finally:
        ledger.close()
        executor.close(wait=False)  # already closed by _run unless it never started


def _run(config: BatchConfig, suite: Suite, specs: list[TaskSpec], out: Path, ledger: Ledger,
         executor, started: float, progress: bool) -> BatchResult:
    from tqdm import tqdm

    by_id = {s.id: s for s in specs}
    # a resumed run: tasks left running are run again; a done task whose file is gone too
    for row in ledger.rows():
        if row["state"] == "running" or (
                row["state"] == "done" and not (out / (row["result"] or "")).is_file()):
            ledger.mark(row["id"], "pending")
    states = {r["id"]: r["state"] for r in ledger.rows()}
    # failed tasks of an earlier attempt get a fresh set of retries on --resume
    for tid, st in states.items():
        if st == "failed":
            ledger.mark(tid, "pending", attempts=0, error=None)
            states[tid] = "pending"
    tries = {tid: 0 for tid in states}  # attempts in this session (a kill is not an attempt)
    n_done_before = sum(st == "done" for st in states.values())
    bar = tqdm(total=len(specs), initial=n_done_before, unit="task", desc=f"batch {suite.name}",
               disable=not progress, file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
    running: dict[Any, str] = {}
    out_str = str(out)
    finished = False
    try:
        while True:
            # dependencies: a failed dependency fails its dependents; submit the ready ones
            changed = True
            while changed:
                changed = False
                for tid, st in states.items():
                    if st != "pending":
                        continue
                    deps = by_id[tid].depends
                    bad = [d for d in deps if states[d] == "failed"]
                    if bad:
                        ledger.mark(tid, "failed", error=f"dependency {bad[0]} failed")
                        states[tid] = "failed"
                        bar.update(1)
                        changed = True
                    elif all(states[d] == "done" for d in deps):
                        attempt = ledger.start_attempt(tid)
                        tries[tid] += 1
                        states[tid] = "running"
                        running[executor.submit(by_id[tid], out_str, attempt)] = tid
            if not running:
                break
            for fut in executor.wait_any(list(running)):
                tid = running.pop(fut)
                try:
                    path, seconds = fut.result()
                except Exception as exc:  # noqa: BLE001 - any task error: retry or record it
                    if executor.broken(exc):
                        # every task in flight died with the pool; run them again
                        lost = [tid] + list(running.values())
                        running.clear()
                        for t in lost:
                            states[t] = "pending" if tries[t] <= config.retries else "failed"
                            ledger.mark(t, states[t], error=_one_line(exc))
                            if states[t] == "failed":
                                bar.update(1)
                        break
                    # bad input (UserError) fails the same way every time: no retry
                    if tries[tid] <= config.retries and not isinstance(exc, UserError):
                        ledger.mark(tid, "pending", error=_one_line(exc))
                        states[tid] = "pending"
                    else:
                        ledger.mark(tid, "failed", error=_one_line(exc))
                        states[tid] = "failed"
                        bar.update(1)
                        tqdm.write(f"lanegame batch: task {tid} failed: {_one_line(exc)}",
                                   file=sys.stderr)
                    continue
                rel = os.path.relpath(path, out)
                ledger.mark(tid, "done", seconds=round(seconds, 3), result=rel, error=None)
                states[tid] = "done"
                bar.update(1)
        finished = True
    finally:
        bar.close()
        # interrupted (Ctrl-C): do not wait for running tasks; the ledger says "running" and
        # --resume runs them again
        executor.close(wait=finished)
    table = combine(out, specs, ledger)
    atomic_write_text(out / "metrics.csv", table.to_csv(index=False))
    buf = io.BytesIO()
    table.to_parquet(buf, index=False)
    atomic_write_bytes(out / "metrics.parquet", buf.getvalue())
    rows = ledger.rows()
    done = sum(r["state"] == "done" for r in rows)
    failed = sum(r["state"] == "failed" for r in rows)
    write_manifest(out, "batch", config, None, started,
                   {"suite": suite.name, "suite_source": suite.source,
                    "settings": batch_settings(suite, config.quick),
                    "tasks": len(rows), "done": done, "failed": failed,
                    "task_seconds": round(sum(r["seconds"] or 0.0 for r in rows), 3)})
    return BatchResult(out, done, failed, table)


# ----------------------------------------------------------------------------------------------
# CLI


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "batch", help="run a suite's batch of tasks (local processes or Dask)",
        description=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("suite", metavar="SUITE", help="built-in suite name (thesis, compare) or a "
                                                  "suite .toml file with a [batch] table")
    p.add_argument("--out", required=True, metavar="DIR", help="run directory")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="worker processes (default 1)")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local process pool (default) or a Dask distributed cluster")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask scheduler, e.g. tcp://host:8786 (default: a LocalCluster)")
    p.add_argument("--resume", action="store_true",
                   help="continue the interrupted run in DIR, skipping finished tasks")
    p.add_argument("--quick", action="store_true",
                   help="small budget from the suite's [batch.quick] table (CI, first look)")
    p.add_argument("--retries", type=int, default=2, metavar="K",
                   help="retry a failing task up to K times (default 2)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    config = BatchConfig(args.suite, args.out, args.workers, args.executor, args.scheduler,
                         args.resume, args.quick, args.retries)
    result = run_batch(config)
    print(f"{result.done} task(s) done, {result.failed} failed; {len(result.table)} row(s) in "
          f"{result.out / 'metrics.csv'} and metrics.parquet")
    if result.failed:
        print(f"failed tasks and their errors: {result.out / LEDGER} (table tasks)",
              file=sys.stderr)
        return 1
    return 0
