"""``lanegame batch``: the command line of the batch engine (:mod:`lanegame.batch`): parse,
run the suite's tasks (:func:`lanegame.batch.run_batch`) in a run directory, report."""

from __future__ import annotations

import argparse
import sqlite3
import sys
from dataclasses import replace
from pathlib import Path

from ..batch.ledger import LEDGER
from ..batch.plan import CALIBRATED, plan_tasks
from ..batch.runner import BatchConfig, run_batch, suite_fingerprint
from ..batch.tasks import DEFAULT_SETTINGS, TASK_KINDS
from ..grid.size import check_size
from ..pipeline.budget import DriveBudget, announce, check_memory, drive_budget
from ..pipeline.evaluate import EvaluateConfig, policy_count
from ..runio import run_directory
from ..scenarios import load_road, load_suite
from .options import add_memory_option, workers

__all__ = ["register", "run"]


# --help: what the command does and writes, then examples (docs/cli.md is built from these)
DESCRIPTION = """\
Runs the batch a suite declares: the product roads x backends x learners x seeds x settings,
one task per cell, on local processes (--workers) or a Dask cluster (--executor dask). The
suite's [batch] table declares it:

    [batch]
    kind = "evaluate"           # task kind: evaluate, baseline or grid-expert
    backends = ["grid", "highway", "sumo", "grid-calibrated"]
    learners = ["mwal"]         # Phase 1 learners; one basis task per basis road
    seeds = [0]                 # one task per seed
    calibrate = ["highway", "sumo"]  # simulators whose traffic calibrates grid-calibrated
    [batch.settings]            # passed to every task; a list sweeps (one task per value)
    steps = 4500
    replicates = 20
    [batch.quick]               # replaces the settings under --quick
    steps = 300

Every setting must be one the task kind reads (steps, replicates; for evaluate also
basis_iterations, demos, demo_steps, solver, demos_from, iterations, values, nature,
compose_solver, refresh_every, collision_weight, collision_budget, calibration_steps,
calibration_episodes and traffic), so a typo is refused before anything runs. traffic sweeps
the traffic modes; each mode runs on the simulators it belongs to, and grid-calibrated is
calibrated on each mode's arrivals.
Shared work (the basis of a learner, the calibration on a simulator) runs once and is cached
in DIR.

Writes into DIR: ledger.sqlite (every task's state, attempts, seconds and error),
tasks/<id>.csv (each task's rows), metrics.csv and metrics.parquet (all rows, with the
columns of `lanegame evaluate` and the task's settings) and manifest.json. A failed task is
retried up to --retries times, then recorded failed while the others go on. --resume
continues an interrupted run, even one killed with kill -9, with the same table an
uninterrupted run gives.

On a cluster: install lanegame on every machine, make DIR visible at the same path on all
of them, start `dask scheduler` on one and `dask worker tcp://HEAD:8786 --nthreads 1` once
per core on each (SUMO allows one simulation per process), then pass
--executor dask --scheduler tcp://HEAD:8786.
"""

EPILOG = """\
examples:
  lanegame batch thesis --quick --out runs/quick
  lanegame batch compare --workers 2 --out runs/compare
  lanegame batch compare --resume --out runs/compare
  lanegame batch compare --executor dask --scheduler tcp://HEAD:8786 --out /shared/runs/compare
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "batch", help="run a suite's batch of tasks (local processes or Dask)",
        description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("suite", metavar="SUITE", help="built-in suite name (thesis, compare) or a "
                                                  "suite .toml file with a [batch] table")
    p.add_argument("--out", required=True, metavar="DIR", help="run directory")
    p.add_argument("--workers", type=workers, default=1, metavar="N",
                   help="worker processes (default 1)")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local process pool (default) or a Dask distributed cluster")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask scheduler, e.g. tcp://host:8786 (default: a LocalCluster)")
    p.add_argument("--resume", action="store_true",
                   help="continue the interrupted run of DIR (in DIR.incomplete, or DIR itself "
                        "to retry its failed tasks), skipping finished tasks")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a previous run in DIR as a whole (when the new run completes)")
    add_memory_option(p)
    p.add_argument("--quick", action="store_true",
                   help="small budget from the suite's [batch.quick] table (CI, first look)")
    p.add_argument("--retries", type=int, default=2, metavar="K",
                   help="retry a failing task up to K times (default 2)")
    p.set_defaults(func=run)


def _unfinished(suite, quick: bool):
    """For :func:`lanegame.runio.run_directory`: whether the complete batch in a run
    directory is not the finished run asked for: its ledger holds tasks that are not done
    (failed ones, which ``--resume`` retries), or it was planned from another suite or budget
    (the runner refuses that with its own line). An unreadable ledger counts too, so that the
    runner reports it."""
    fingerprint = suite_fingerprint(suite, quick, plan_tasks(suite, quick))

    def unfinished(run_dir: Path) -> bool:
        try:
            con = sqlite3.connect(f"file:{run_dir / LEDGER}?mode=ro", uri=True)
            try:
                (n,) = con.execute("SELECT COUNT(*) FROM tasks WHERE state != 'done'").fetchone()
                plan = con.execute("SELECT value FROM meta WHERE key = 'plan'").fetchone()
            finally:
                con.close()
        except sqlite3.Error:
            return True
        return bool(n) or plan is None or plan[0] != fingerprint

    return unfinished


def _drive_specs(suite, args: argparse.Namespace) -> list:
    """The tasks that drive and write metric rows; a settings cell whose drive records exceed
    ``--max-memory`` is refused (naming the suite file and the settings), before anything
    runs."""
    specs = [t for t in plan_tasks(suite, args.quick) if TASK_KINDS[t.kind].rows]
    where = f"{suite.source}: batch.{'quick' if args.quick else 'settings'}"
    for t in specs:
        steps = int(t.setting("steps", DEFAULT_SETTINGS["steps"]))
        replicates = int(t.setting("replicates", DEFAULT_SETTINGS["replicates"]))
        # a task's records, and its rows of replicates.csv until they are written
        policies = (policy_count(EvaluateConfig(), len(suite.basis))
                    if TASK_KINDS[t.kind].learns else 3)
        check_memory(steps, replicates, args.max_memory,
                     place=f"{where}: steps = {{steps:,}} x replicates = {{replicates:,}}",
                     advice="lower steps or replicates", rows=policies * replicates,
                     row_what="rows of replicates.csv")
    return specs


def _budget(suite, specs: list, args: argparse.Namespace) -> DriveBudget | None:
    """The estimated drives of ``specs``: ``policies x replicates x steps`` each (policies:
    the basis, the composites and the optimum for a kind that learns, three baselines
    otherwise), shared by ``--workers``; the longest total over the backends."""
    per_backend: dict[str, list] = {}
    for t in specs:
        backend = "grid" if t.backend == CALIBRATED else t.backend
        # a learning kind drives what evaluate drives (its tasks compose no per-row
        # assignment, so the default composition's composites)
        policies = (policy_count(EvaluateConfig(), len(suite.basis))
                    if TASK_KINDS[t.kind].learns else 3)
        per_backend.setdefault(backend, []).append(
            (int(t.setting("steps", DEFAULT_SETTINGS["steps"])),
             int(t.setting("replicates", DEFAULT_SETTINGS["replicates"])), policies))
    best = None
    for backend, cells in per_backend.items():
        seconds = 0.0
        b = None
        for steps, replicates, policies in cells:
            b = drive_budget(backend, steps, replicates, policies, "", 1,
                             rows=policies * replicates)
            if b.seconds is None:
                break
            seconds += b.seconds
        else:
            if b is not None:
                total = replace(b, what=f"{len(cells)} task(s) of about {cells[0][2]} policies x "
                                     f"{cells[0][1]} replicates",
                                seconds=seconds / max(1, args.workers))
                if best is None or (total.seconds or 0) > (best.seconds or 0):
                    best = total
    return best


def run(args: argparse.Namespace) -> int:
    suite = load_suite(args.suite)
    for road in suite.roads:  # the size guard, before anything is written
        check_size(load_road(road), limit=args.max_memory)
    specs = _drive_specs(suite, args) if suite.batch is not None else []
    # the run-directory rule (lanegame.runio): the batch runs in DIR.incomplete (its ledger
    # there, so that --resume finishes an interrupted run) and is moved to DIR when done
    with run_directory(args.out, "batch", overwrite=args.overwrite, resume=args.resume,
                       unfinished=_unfinished(suite, args.quick) if suite.batch else None
                       ) as rd:
        budget = _budget(suite, specs, args)  # the speeds may be measured first
        if budget is not None:
            announce(budget)
        config = BatchConfig(args.suite, str(rd.staging), args.workers, args.executor,
                             args.scheduler, rd.resumed, args.quick, args.retries)
        result = run_batch(config)
    print(f"{result.done} task(s) done, {result.failed} failed; {len(result.table)} row(s) in "
          f"{rd.path / 'metrics.csv'} and metrics.parquet")
    if result.failed:
        print(f"failed tasks and their errors: {rd.path / LEDGER} (table tasks)",
              file=sys.stderr)
        return 1
    print(f"next: lanegame report {rd.path}  (the verdict, figures and tables: "
          f"{rd.path / 'report.html'})")
    return 0
