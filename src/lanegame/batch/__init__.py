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

Every setting must be one the kind reads (``steps``, ``replicates``; for ``evaluate`` also the
basis settings ``basis_iterations``, ``demos``, ``demo_steps``, ``solver``, ``demos_from``, the
composition settings ``iterations``, ``values``, ``nature``, ``compose_solver``,
``refresh_every``, ``collision_weight`` (a number >= 1) and ``collision_budget`` (a number
>= 0 or ``"off"``; docs/model.md section 4.9), and the calibration settings
``calibration_steps``, ``calibration_episodes`` and ``traffic``, which ``baseline`` reads
too), so a typo is refused before anything runs.

``traffic`` is the simulators' traffic mode (``MODE[:sigma=S,spread=F]``:
``thesis``, ``idm``, ``mobil``, ``krauss``, ``krauss-lc``; :mod:`lanegame.traffic`).
A list sweeps the modes: each mode runs on the backends it belongs to only (``idm`` on
highway-env, ``krauss`` on SUMO, ``thesis`` everywhere), and ``grid-calibrated`` is calibrated
on each simulator mode's own arrivals; the rows' ``traffic`` column names the mode (suite
``robustness``; ``lanegame report`` then adds its robustness sections).

The batch is the product roads x backends x learners x seeds x settings: one *task* per cell
(:class:`TaskSpec`, a frozen, picklable dataclass), run by the module-level
:func:`run_task` ``(spec, out_dir) -> path of its result file``. Work shared by many cells is a
dependency task run once and cached on disk: the primitives of one learner (one ``basis`` task
per basis road, ``DIR/basis/<learner>-s<seed>[-<hash>]/policies/<road>.npz``) and the traffic
calibration on one simulator (``calibrate`` tasks,
``DIR/calibration/<backend>-s<seed>[-<hash>]/calibration.json``), which feeds the
``grid-calibrated`` rows (column ``calibrated_on``). ``<hash>`` names the basis (calibration)
settings when the suite sets any, so a sweep over them keeps each version apart.

Task kinds: ``evaluate`` (basis -> composition -> drives on a backend; thesis 4.5,
docs/model.md section 5), ``baseline`` (the expert, random and keep-lane policies on any
backend: no learning), ``grid-expert`` (the thesis expert and the random baseline, thesis 4.3,
driven on the grid: no learning, fast). Backends: those of the registry
(:mod:`lanegame.adapters.registry`: ``grid``, ``highway``, ``sumo``) and ``grid-calibrated``.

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

Modules: :mod:`~lanegame.batch.tasks` (task specs and kinds; the calls into the pipeline),
:mod:`~lanegame.batch.plan` (suite -> tasks), :mod:`~lanegame.batch.ledger`,
:mod:`~lanegame.batch.executors` (local pool, Dask), :mod:`~lanegame.batch.runner`
(:func:`run_batch`) and :mod:`~lanegame.cli.batch` (the ``lanegame batch`` command).
"""

from __future__ import annotations

from .ledger import LEDGER, Ledger
from .plan import batch_settings, plan_tasks
from .runner import TASK_COLUMNS, BatchConfig, BatchResult, combine, run_batch
from .tasks import (
    METRIC_COLUMNS,
    TASK_KINDS,
    TaskKind,
    TaskSpec,
    drive_metrics,
    register_task_kind,
    run_task,
    unregister_task_kind,
)

__all__ = [
    "LEDGER",
    "METRIC_COLUMNS",
    "TASK_COLUMNS",
    "TASK_KINDS",
    "BatchConfig",
    "BatchResult",
    "Ledger",
    "TaskKind",
    "TaskSpec",
    "batch_settings",
    "combine",
    "drive_metrics",
    "plan_tasks",
    "register_task_kind",
    "run_batch",
    "run_task",
    "unregister_task_kind",
]
