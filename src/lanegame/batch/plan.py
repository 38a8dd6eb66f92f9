"""Planning a batch: a suite's ``[batch]`` table -> the tasks, dependencies first.

The table's structure was checked when the suite was read (:mod:`lanegame.scenarios.suites`,
:class:`~lanegame.scenarios.BatchTable`); this module checks what only the batch knows: that
the kind is a registered suite kind, that the backends and simulators are registered
(:mod:`lanegame.adapters.registry`), that the learners fit the kind, and that every setting is
one the kind reads (a typo such as ``replicats = 2`` names the suite file and the key).
"""

from __future__ import annotations

import itertools

from ..adapters.registry import backend_names
from ..errors import UserError
from ..scenarios import BatchTable, Suite
from ..traffic import DEFAULT_TRAFFIC, Traffic
from .tasks import (
    BASIS_SETTINGS,
    CALIBRATE_SETTINGS,
    COMPOSE_SETTINGS,
    DEFAULT_SETTINGS,
    TASK_KINDS,
    TaskKind,
    TaskSpec,
    settings_tuple,
    task_settings,
)

__all__ = ["CALIBRATED", "batch_backends", "batch_settings", "plan_tasks", "simulators"]

#: The backend that drives the grid with traffic calibrated on a simulator.
CALIBRATED = "grid-calibrated"


def simulators() -> tuple[str, ...]:
    """Backends whose traffic a ``calibrate`` task can observe (registry capability
    ``arrivals``)."""
    return backend_names("arrivals")


def batch_backends() -> tuple[str, ...]:
    """What ``batch.backends`` may name: the registered backends and ``grid-calibrated``."""
    return (*backend_names(), CALIBRATED)


def suite_kinds() -> tuple[str, ...]:
    return tuple(name for name, kind in TASK_KINDS.items() if kind.suite)


def _expand_settings(settings: dict) -> list[dict]:
    """The cartesian product of the list-valued settings (a scalar is a one-value list)."""
    keys = sorted(settings)
    values = [v if isinstance(v, list) else [v] for v in (settings[k] for k in keys)]
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*values)]


def _check_names(items: tuple[str, ...], allowed: tuple, source: str, key: str) -> None:
    for k, item in enumerate(items, start=1):
        if item not in allowed:
            raise UserError(f"{source}: batch.{key}: entry {k}: unknown {key[:-1]} {item!r} "
                            f"(known: {', '.join(allowed)})")


def _check_settings(batch: BatchTable, kind: TaskKind, source: str) -> None:
    for table, values in (("settings", batch.settings), ("quick", batch.quick)):
        for name in values:
            if name not in kind.settings:
                raise UserError(f"{source}: batch.{table}.{name}: not a setting of kind "
                                f"{kind.name} (its settings: {', '.join(sorted(kind.settings))})")


def _on(backend: str, traffic: Traffic, calibrate: tuple[str, ...]) -> tuple[str, ...]:
    """The simulators a cell of ``backend`` with mode ``traffic`` runs on: ``("",)`` for a
    plain backend that runs the mode, the calibration simulators that run it for
    ``grid-calibrated``, ``()`` when the mode does not belong (a sweep over traffic modes runs
    each mode on its own simulators: docs/model.md section 8)."""
    sims = traffic.simulators
    if backend == CALIBRATED:
        return tuple(s for s in calibrate if s in sims)
    return ("",) if backend in sims else ()


def batch_settings(suite: Suite, quick: bool) -> dict:
    """The settings table of the suite's batch, with the ``quick`` table laid over it."""
    return suite.batch.settings_for(quick) if suite.batch is not None else {}


def _checked(suite: Suite) -> tuple[BatchTable, TaskKind, list[str]]:
    """The suite's batch table and kind, its meaning checked; the learners to plan for."""
    source, batch = suite.source, suite.batch
    if batch is None:
        raise UserError(f"{source}: batch: missing table (this suite declares no batch; add a "
                        f"[batch] table with kind and backends)")
    if batch.kind not in suite_kinds():
        raise UserError(f"{source}: batch.kind: unknown task kind {batch.kind!r} "
                        f"(known: {', '.join(suite_kinds())})")
    kind = TASK_KINDS[batch.kind]
    _check_names(batch.backends, batch_backends(), source, "backends")
    _check_names(batch.calibrate, simulators(), source, "calibrate")
    if CALIBRATED in batch.backends and not batch.calibrate:
        raise UserError(f"{source}: batch.calibrate: missing key (backend {CALIBRATED} needs "
                        f"the simulators to calibrate on, e.g. calibrate = [\"sumo\"])")
    if batch.calibrate and CALIBRATED not in batch.backends:
        raise UserError(f"{source}: batch.calibrate: given but batch.backends has no "
                        f"{CALIBRATED}")
    learners = list(batch.learners)
    if kind.learns and not learners:
        raise UserError(f"{source}: batch.learners: missing key (kind {kind.name} learns a "
                        f"basis per learner, e.g. learners = [\"mwal\"])")
    if not kind.learns:
        if learners:
            raise UserError(f"{source}: batch.learners: kind {kind.name} learns nothing")
        if kind.grid_only and list(batch.backends) != ["grid"]:
            raise UserError(f"{source}: batch.backends: kind {kind.name} runs on [\"grid\"] "
                            f"only")
        learners = ["expert"]
    _check_settings(batch, kind, source)
    return batch, kind, learners


def plan_tasks(suite: Suite, quick: bool = False) -> list[TaskSpec]:
    """All tasks of a suite's batch, dependencies before the tasks that read them: one task per
    road x backend x learner x seed x settings cell, plus one ``basis`` task per basis road
    and learner, one ``compose`` task per road (kinds that learn) and one ``calibrate`` task
    per simulator (``grid-calibrated``), each shared by every cell that reads it."""
    batch, kind, learners = _checked(suite)
    cells = [task_settings(cell) for cell in
             _expand_settings({**DEFAULT_SETTINGS, **batch.settings_for(quick)})]
    tasks: dict[str, TaskSpec] = {}

    def add(spec: TaskSpec) -> str:
        tasks.setdefault(spec.id, spec)
        return spec.id

    for seed, learner, cell in itertools.product(batch.seeds, learners, cells):
        deps: tuple[str, ...] = ()
        composed: dict[str, str] = {}
        if kind.learns:  # one basis task per basis road, one composite per road
            deps = tuple(add(TaskSpec("basis", b, "", learner, seed,
                                      settings_tuple(cell, lambda k: k in BASIS_SETTINGS),
                                      roads=suite.basis)) for b in suite.basis)
            for road in suite.roads:
                composed[road] = add(TaskSpec(
                    "compose", road, "", learner, seed,
                    settings_tuple(cell, lambda k: k in BASIS_SETTINGS + COMPOSE_SETTINGS),
                    roads=suite.basis, depends=deps))
        for road, backend in itertools.product(suite.roads, batch.backends):
            on = _on(backend, cell.get("traffic", DEFAULT_TRAFFIC), batch.calibrate)
            for sim in on:
                more: tuple[str, ...] = (composed[road],) if road in composed else ()
                if sim:
                    more += (add(TaskSpec("calibrate", "", sim, "", seed,
                                         settings_tuple(cell,
                                                         lambda k: k in CALIBRATE_SETTINGS),
                                         roads=suite.roads)),)
                add(TaskSpec(kind.name, road, backend, learner, seed, settings_tuple(cell),
                             calibrated_on=sim, roads=suite.basis if composed else (),
                             depends=more or deps))
    return sorted(tasks.values(), key=lambda s: TASK_KINDS[s.kind].stage)
