"""The thesis's Chapter 4, end to end (:func:`reproduce`; ``lanegame reproduce [--out DIR]
[--quick]``, :mod:`lanegame.cli.reproduce`, runs it).

1. Phase 1, the basis on R1..R8 (thesis 4.3), as ``lanegame basis`` writes it, into
   ``DIR/basis`` (:func:`lanegame.evaluation.runs.run_basis_step`), or ``--basis DIR`` reuses
   one;
2. Phase 2, the section 4.4 experiments (:data:`lanegame.pipeline.compose.EXPERIMENTS`), each
   a :class:`~lanegame.pipeline.results.RoadComposition` (written into
   ``DIR/experiments/<id>/`` as ``lanegame compose --experiment <id>`` writes it);
3. the section 4.5 evaluation on road1..road11 (``lanegame evaluate``; the experiments'
   full-basis compositions are handed to it in memory), written into ``DIR/evaluation/``;
4. the report, built only from the written outputs (``DIR/report.md``, ``DIR/report/``,
   ``DIR/report.html``): :func:`lanegame.evaluation.runs.write_reproduction`.

:func:`reproduce` computes steps 2 and 3 and writes nothing; it returns a
:class:`~lanegame.pipeline.results.ReproductionResult`. ``--quick`` uses tiny budgets (a smoke
test, not a reproduction).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import SettingError
from ..grid.operators import limit_blas_threads
from ..learning.composition import CompositionConfig
from ..scenarios import load_road, load_suite
from ..workers import process_pool
from .basis import BasisConfig
from .compose import EXPERIMENTS, load_basis, run_composition
from .evaluate import EvaluateConfig, combine, evaluate_road
from .results import EvaluationResult, ReproductionResult, RoadComposition

__all__ = ["ReproduceConfig", "pool_map", "quick_config", "reproduce"]


def _thesis_roads() -> tuple[str, ...]:
    # read when a config is made, not when the module is imported
    return tuple(load_suite("thesis").roads)


@dataclass(frozen=True)
class ReproduceConfig:
    """Budgets of one reproduction (defaults: the thesis's; ``--quick``: a smoke test).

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


def quick_config() -> ReproduceConfig:
    comp = CompositionConfig(iterations=20, refresh_every=5)
    return ReproduceConfig(
        basis=BasisConfig(iterations=3, demos=10, demo_steps=50, figures=False),
        experiments=("road1-R7R8", "road1"), roads=("road1",),
        evaluate=EvaluateConfig(steps=200, replicates=3, composition=comp), quick=True)


def say(msg: str) -> None:
    import sys

    print(f"[reproduce] {msg}", file=sys.stderr, flush=True)


def reproduce(cfg: ReproduceConfig, basis_dir: Path | None = None, workers: int = 2,
              on_composition: Callable[[str | None, str | None, RoadComposition], None] | None
              = None) -> ReproductionResult:
    """Steps 2 and 3 (module docstring) on the basis in ``basis_dir``, in memory: each
    composition a :class:`~lanegame.pipeline.results.RoadComposition`, each full-basis one
    handed straight to its road's evaluation. Writes nothing. ``on_composition(experiment
    id, road, composition)`` is called in this process as each composition arrives, while
    the workers go on (``lanegame reproduce`` writes each one then:
    :class:`lanegame.evaluation.runs.ReproductionWriter`): the id is None for an evaluation
    road no experiment covers, the road None unless the composition is an evaluation road's
    (on the full basis: its evaluation follows). ``basis_dir`` is required
    until Phase 1 returns its basis in memory (step 1 is written by
    :func:`lanegame.evaluation.runs.run_basis_step` first). BLAS runs single-threaded
    meanwhile, in this process and the workers it forks (the pools use the cores;
    :func:`lanegame.grid.operators.limit_blas_threads`)."""
    if basis_dir is None:
        raise SettingError("basis", "no basis directory: write the basis first "
                                    "(lanegame.evaluation.runs.run_basis_step)")
    with limit_blas_threads():
        return _reproduce(cfg, Path(basis_dir), workers, on_composition)


def _jobs(cfg: ReproduceConfig, exps: list) -> list[tuple]:
    """One job per composition: (road, basis subset, experiment id or None, figure label,
    full): the experiments, then the evaluation roads no experiment covers. ``full``: a
    full-basis composition of an evaluation road (its evaluation follows it)."""
    jobs: list[tuple] = []
    covered = set()
    for e in exps:
        full = e.use is None and e.road in cfg.roads
        covered |= {e.road} if full else set()
        jobs.append((e.road, list(e.use) if e.use else None, e.id,
                     f"{e.id} (thesis Figure {e.figure}): {e.description}", full))
    for r in cfg.roads:
        if r not in covered:
            jobs.append((r, None, None, None, True))
    return jobs


def _reproduce(cfg: ReproduceConfig, basis_dir: Path, workers: int,
               on_composition: Callable | None) -> ReproductionResult:
    times = {}
    t0 = time.time()
    _preload()
    names, _, digest = load_basis(basis_dir)
    times["basis"] = time.time() - t0
    exps = [e for e in EXPERIMENTS if e.id in cfg.experiments]
    t1 = time.time()
    jobs = _jobs(cfg, exps)
    say(f"step 2/4: {len(jobs)} compositions ({len(exps)} section 4.4 experiments), "
         f"{workers} process(es); step 3/4, the evaluation on {len(cfg.roads)} roads, starts "
         f"on each road as soon as its composition is done")
    roads = {name: load_road(name) for name in dict.fromkeys(
        [j[0] for j in jobs] + list(cfg.roads))}
    _warm_traffic_cache(roads.values())
    # longest first: a composition costs about rows x primitives (x 2 with the nature table)
    cost = [roads[j[0]].rows * (len(j[1]) if j[1] else len(names)) * (2 if j[4] else 1)
            for j in jobs]
    experiments: dict[str, RoadComposition] = {}
    full: dict[str, RoadComposition] = {}
    parts: dict[str, EvaluationResult] = {}
    done = {"compositions": 0}

    def composed(result) -> list:
        """A composition finished: keep it, and return the evaluation job of its road when
        it is a full-basis one (the composition goes with it, in memory)."""
        (road, _, exp_id, _, is_full), rc = result
        done["compositions"] += 1
        say(f"  composed {done['compositions']}/{len(jobs)}: {exp_id or road}")
        if done["compositions"] == len(jobs):
            times["compositions"] = time.time() - t1
        if exp_id is not None:
            experiments[exp_id] = rc
        if not is_full:
            return []
        full[road] = rc
        return [(_evaluate_job, (road, str(basis_dir), cfg.evaluate, rc))]

    def arrived(result) -> None:
        """The caller's work on a composition (after its road's evaluation is submitted)."""
        assert on_composition is not None
        (road, _, exp_id, _, is_full), rc = result
        on_composition(exp_id, road if is_full else None, rc)

    def evaluated(result: EvaluationResult) -> list:
        parts[result.roads[0]] = result
        say(f"  evaluated {len(parts)}/{len(cfg.roads)}: {result.roads[0]}")
        return []

    order = sorted(range(len(jobs)), key=lambda i: -cost[i])
    _run_jobs([(_compose_job, (jobs[i], str(basis_dir), cfg.evaluate.composition))
               for i in order], {_compose_job: composed, _evaluate_job: evaluated}, workers,
              after={_compose_job: arrived} if on_composition is not None else {},
              tasks=len(jobs) + sum(1 for j in jobs if j[4]))
    times.setdefault("compositions", time.time() - t1)
    # the evaluation job returns its result without the composition it was handed
    evaluation = combine([replace(parts[r], compositions={r: full[r]}, reused=())
                          for r in cfg.roads], cfg.evaluate, t1)
    # the evaluation overlaps the compositions: its time is what it added after them
    times["evaluation"] = time.time() - t1 - times["compositions"]
    return ReproductionResult(
        config=cfg, basis_dir=basis_dir, names=tuple(names), basis_hash=digest,
        experiments=tuple(exps), compositions={e.id: experiments[e.id] for e in exps},
        evaluation=evaluation, times=times, started=t0)


def _compose_job(arg):
    job, basis_dir, comp_cfg = arg
    road_name, use, _, label, full = job
    return job, run_composition(load_road(road_name), basis_dir, use, comp_cfg, label=label,
                                nature_table=full, progress=False)


def _evaluate_job(arg):
    """The road's evaluation, returned without the composition it was handed (the parent
    holds it; it need not travel back)."""
    road_name, basis_dir, ecfg, rc = arg
    result = evaluate_road(load_road(road_name), basis_dir, ecfg, rc, progress=False)
    return replace(result, compositions={})


def _preload() -> None:
    """Import what every job imports (the figures' matplotlib, scipy's solvers) once, in this
    process, so that the forked workers inherit the modules instead of each importing its
    own (a second or more per worker; the workers of three pools)."""
    import importlib

    # scipy.stats: the drives' t intervals, and the parent's statistics tables after them
    for name in ("matplotlib.backends.backend_agg", "matplotlib.figure", "scipy.optimize",
                 "scipy.sparse.linalg", "scipy.stats"):
        importlib.import_module(name)


def _run_jobs(jobs: list, then: dict, workers: int, after: dict | None = None,
              tasks: int | None = None) -> None:
    """Run ``jobs`` (``(fn, arg)`` pairs) in ``workers`` forked processes, handing each result
    to ``then[fn](result)`` in this process as it arrives; that returns further jobs, which
    join the queue (the evaluation of a road once its composition is done, so no worker idles
    between the two steps). ``after[fn](result)``, where given, runs next, once those jobs are
    submitted: this process's own work on the result overlaps the workers'. In this process,
    in order, when ``workers <= 1``. The pool has at most one process per job (``tasks``:
    the jobs in all, those ``then`` adds included; default ``len(jobs)``), and Ctrl-C stops
    it at once (:func:`lanegame.workers.process_pool`)."""
    after = after or {}
    if workers <= 1:
        queue = list(jobs)
        while queue:
            fn, arg = queue.pop(0)
            res = fn(arg)
            queue += then[fn](res)
            if fn in after:
                after[fn](res)
        return
    from concurrent.futures import FIRST_COMPLETED, wait

    with process_pool(workers, tasks or len(jobs)) as pool:
        pending = {pool.submit(fn, arg): fn for fn, arg in jobs}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                fn = pending.pop(fut)
                res = fut.result()
                for fn2, arg2 in then[fn](res):
                    pending[pool.submit(fn2, arg2)] = fn2
                if fn in after:
                    after[fn](res)


def _warm_traffic_cache(roads) -> None:
    """Build the traffic matrices the jobs will ask for (each road's own traffic and nature's
    12 processes) once in this process, so that the forked workers inherit them from the
    model's cache instead of each building its own (about 0.1 s each)."""
    from ..grid.model import RoadModel
    from ..learning.composition import nature_processes

    seen = set()
    for road in roads:
        key = (road.lanes, road.region_length, float(road.spawn_probability),
               tuple(np.asarray(road.lane_weights, dtype=float).tolist()))
        if key in seen:
            continue
        RoadModel.from_road(road)
        if key[:2] not in seen:
            for pr in nature_processes(road.lanes):
                RoadModel.from_road(road, spawn_probability=pr.spawn_probability,
                                    lane_weights=np.array(pr.lane_weights))
        seen |= {key, key[:2]}


def pool_map(fn, args: list, workers: int, cost: list | None = None) -> list:
    """``[fn(a) for a in args]`` in order, in ``workers`` forked processes (at most one per
    job; Ctrl-C stops them at once: :func:`lanegame.workers.process_pool`; a progress bar
    on stderr counts finished jobs). With ``cost`` (one number per job) the jobs are
    submitted most costly first, so that a long job does not start last and leave the other
    workers idle."""
    from tqdm import tqdm

    if workers <= 1 or len(args) <= 1:
        return [fn(a) for a in tqdm(args, unit="job", leave=False)]
    from concurrent.futures import as_completed

    order = sorted(range(len(args)), key=lambda i: -cost[i]) if cost else range(len(args))
    with process_pool(workers, len(args)) as pool:
        futures = {pool.submit(fn, args[i]): i for i in order}
        out = [None] * len(args)
        for fut in tqdm(as_completed(futures), total=len(args), unit="job", leave=False):
            out[futures[fut]] = fut.result()
        return out
