"""Running a batch: plan, ledger, executor and the combined table (``lanegame batch``).

:func:`run_batch` plans the suite's tasks (:mod:`lanegame.batch.plan`), records them in the
ledger (:mod:`lanegame.batch.ledger`), submits every task whose dependencies are done to the
executor (:mod:`lanegame.batch.executors`), retries failures, and finally writes
``metrics.csv``/``metrics.parquet`` (all rows in plan order), ``replicates.csv``/``.parquet``
(one row per drive) with the verdicts computed from it (``comparisons.csv``, ``agreement.csv``,
``aggregates.csv``: :func:`lanegame.pipeline.verdicts.verdicts`, written by
:func:`lanegame.evaluation.runs.write_stat_tables`) and
``manifest.json``. Behaviour on failure, resume and kill: :mod:`lanegame.batch`.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from ..errors import SettingError, UserError
from ..pipeline.evaluate import REPLICATE_COLUMNS
from ..runio import prepare_output_dir
from ..scenarios import Suite, load_road, load_suite
from ..workers import check_workers, pool_size
from .executors import DaskExecutor, LocalExecutor
from .ledger import LEDGER, Ledger
from .plan import batch_settings, plan_tasks
from .tasks import METRIC_COLUMNS, TaskSpec, get_kind, replicates_path

__all__ = ["TASK_COLUMNS", "BatchConfig", "BatchResult", "combine", "combine_replicates",
           "run_batch"]

#: Columns every batch row adds after :data:`METRIC_COLUMNS`, before the settings.
TASK_COLUMNS = ("task", "kind", "learner", "seed", "calibrated_on")


@dataclass(frozen=True)
class BatchConfig:
    """``lanegame batch`` options (saved in the run's ``manifest.json``)."""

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
    """A finished (or partly failed) run: its directory, task counts and the combined table
    (the rows of ``metrics.csv``)."""

    out: Path
    done: int
    failed: int
    table: pd.DataFrame


_RUN_MARKERS = (LEDGER, "metrics.csv", "metrics.parquet", "manifest.json", "tasks")


def suite_fingerprint(suite: Suite, quick: bool, specs: list[TaskSpec]) -> str:
    ids = "\n".join(s.id for s in specs)
    return json.dumps({"suite": suite.name, "quick": quick,
                       "tasks": hashlib.sha1(ids.encode()).hexdigest()})


def _one_line(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".strip()
    return " ".join(text.split())[:500]


def _done_rows(specs: list[TaskSpec], ledger: Ledger):
    """``(spec, ledger row)`` of every done task whose kind writes rows, in plan order (the
    tasks :func:`combine` and :func:`combine_replicates` gather)."""
    by_id = {s.id: s for s in specs}
    for row in ledger.rows():
        spec = by_id.get(row["id"])
        if spec is not None and row["state"] == "done" and get_kind(spec.kind).rows:
            yield spec, row


def _stack(frames: list[pd.DataFrame], columns: list[str]) -> pd.DataFrame:
    """The tasks' frames one under the other with exactly ``columns`` (a column a task did not
    write is None), or an empty table with those columns."""
    if not frames:
        return pd.DataFrame(columns=columns)
    table = pd.concat(frames, ignore_index=True)
    for c in columns:
        if c not in table:
            table[c] = None
    return table[columns]


def combine(out: Path, specs: list[TaskSpec], ledger: Ledger) -> pd.DataFrame:
    """All done tasks' rows, in plan order: :data:`METRIC_COLUMNS`, :data:`TASK_COLUMNS`, then
    the settings columns (sorted)."""
    frames = []
    setting_names: set[str] = set()
    for spec, row in _done_rows(specs, ledger):
        df = pd.read_csv(out / row["result"])
        extra = {"task": spec.id, "kind": spec.kind, "learner": spec.learner,
                 "seed": spec.seed, "calibrated_on": spec.calibrated_on}
        for name, value in spec.plain_settings:
            if name not in METRIC_COLUMNS:
                extra[name] = value
                setting_names.add(name)
        for k, v in extra.items():
            df[k] = v
        frames.append(df)
    table = _stack(frames, list(METRIC_COLUMNS) + list(TASK_COLUMNS) + sorted(setting_names))
    if len(table):
        table["calibrated_on"] = table["calibrated_on"].fillna("").astype(str)
    return table


def combine_replicates(out: Path, specs: list[TaskSpec], ledger: Ledger) -> pd.DataFrame:
    """All done driving tasks' per-replicate rows, in plan order: :data:`REPLICATE_COLUMNS`,
    then ``calibrated_on``, ``learner``, ``master_seed`` (the task's seed) and the settings
    that are not columns already (sorted)."""
    frames = []
    names: set[str] = set()
    for spec, row in _done_rows(specs, ledger):
        path = replicates_path(out / row["result"])
        if not path.is_file():
            continue
        df = pd.read_csv(path, keep_default_na=False, na_values=[""])
        df["calibrated_on"] = spec.calibrated_on
        df["learner"] = spec.learner
        df["master_seed"] = spec.seed
        for name, value in spec.plain_settings:
            if name not in METRIC_COLUMNS and name not in REPLICATE_COLUMNS:
                df[name] = value
                names.add(name)
        frames.append(df)
    return _stack(frames, [*REPLICATE_COLUMNS, "calibrated_on", "learner", "master_seed",
                           *sorted(names)])


def run_batch(config: BatchConfig, progress: bool = True) -> BatchResult:
    """Run (or resume) a suite's batch into ``config.out``; see the module docstring."""
    started = time.time()
    check_workers(config.workers)  # 1 .. a few per core (lanegame.workers)
    if config.retries < 0:
        raise SettingError("retries", f"{config.retries}: need 0 or more")
    if config.executor not in ("local", "dask"):
        raise SettingError("executor", f"{config.executor!r}: expected local or dask")
    if config.scheduler and config.executor != "dask":
        raise SettingError("scheduler", "only with `executor` dask")
    suite = load_suite(config.suite)
    specs = plan_tasks(suite, config.quick)
    for road in suite.roads:  # validate the roads before anything is written
        load_road(road)
    out_path = Path(config.out)
    if out_path.is_dir() and not config.resume:
        held = [m for m in _RUN_MARKERS if (out_path / m).exists()]
        if held:
            raise SettingError("out", f"holds a previous run ({held[0]}); use `resume` to "
                                      f"continue it, or choose another directory", out_path)
    # start (or reach) the workers before writing anything: a cluster that cannot be reached
    # leaves no half-made run directory behind
    # at most one process per task
    executor = (LocalExecutor(config.workers, len(specs)) if config.executor == "local"
                else DaskExecutor(pool_size(config.workers, len(specs)), config.scheduler))
    try:
        out = prepare_output_dir(out_path).resolve()
    except BaseException:
        executor.close(wait=False)
        raise
    fingerprint = suite_fingerprint(suite, config.quick, specs)
    ledger = Ledger(out / LEDGER)
    try:
        previous = ledger.get_meta("plan")
        if previous is not None and previous != fingerprint:
            raise SettingError("resume", f"this run was started with another suite or budget "
                                         f"({json.loads(previous)['suite']}, quick="
                                         f"{json.loads(previous)['quick']}); choose another "
                                         f"directory", out)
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
    states = _resume_states(ledger, out)
    tries = dict.fromkeys(states, 0)  # attempts in this session (a kill is not an attempt)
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
                except Exception as exc:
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
    return _write_results(config, suite, specs, out, ledger, started)


def _resume_states(ledger: Ledger, out: Path) -> dict[str, str]:
    """Task id -> state at the start of a session. On a resumed run, tasks left running are run
    again, and so is a done task whose result file is gone; failed tasks of an earlier session
    get a fresh set of retries."""
    for row in ledger.rows():
        if row["state"] == "running" or (
                row["state"] == "done" and not (out / (row["result"] or "")).is_file()):
            ledger.mark(row["id"], "pending")
    states = {r["id"]: r["state"] for r in ledger.rows()}
    for tid, st in states.items():
        if st == "failed":
            ledger.mark(tid, "pending", attempts=0, error=None)
            states[tid] = "pending"
    return states


def _write_results(config: BatchConfig, suite: Suite, specs: list[TaskSpec], out: Path,
                   ledger: Ledger, started: float) -> BatchResult:
    """``metrics.csv``, ``metrics.parquet``, the drives' tables with their verdicts
    (:func:`lanegame.pipeline.verdicts.verdicts`) and ``manifest.json`` from the ledger's done
    tasks (written by :func:`lanegame.evaluation.batch_runs.write_batch_results`)."""
    from ..evaluation.batch_runs import write_batch_results
    from ..pipeline.verdicts import verdicts

    table = combine(out, specs, ledger)
    reps = combine_replicates(out, specs, ledger)
    found = None
    if len(reps):
        settings = batch_settings(suite, config.quick)
        # the demonstrator's margins (docs/model.md section 5.6), when the suite sets them
        tol = {rate: float(settings[name]) for rate, name in (
            ("off_paved_rate", "off_paved_tolerance"), ("collision_rate", "collision_tolerance"))
            if isinstance(settings.get(name), int | float)}
        found = verdicts(reps, table, tolerances=tol)
    rows = ledger.rows()
    done = sum(r["state"] == "done" for r in rows)
    failed = sum(r["state"] == "failed" for r in rows)
    write_batch_results(out, table, reps, found, config, started,
                        {"suite": suite.name, "suite_source": suite.source,
                         "settings": batch_settings(suite, config.quick),
                         "tasks": len(rows), "done": done, "failed": failed,
                         "task_seconds": round(sum(r["seconds"] or 0.0 for r in rows), 3)})
    return BatchResult(out, done, failed, table)
