"""Where a batch's tasks run: a local process pool or a Dask distributed cluster.

Both executors submit :func:`execute` with the task kind's function (module-level, pickled by
name) and the task's spec, so a worker needs no registry of its own: a kind registered in the
coordinating process (:func:`lanegame.batch.tasks.register_task_kind`) runs on every worker
that can import its module. Interface: ``submit(spec, out_dir, attempt) -> future``,
``wait_any(futures) -> done futures``, ``broken(exc) -> bool`` (the pool died and was
replaced: rerun what was in flight), ``close(wait)``.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import SettingError
from ..workers import new_pool, pool_size, stop_pool
from .tasks import TaskSpec, get_kind

__all__ = ["DaskExecutor", "LocalExecutor", "execute"]


def execute(run: Callable[[TaskSpec, Path], Path], spec: TaskSpec,
            out_dir: str) -> tuple[str, float]:
    """What a worker runs: the task's function on its spec, and its wall time in seconds.

    BLAS runs single-threaded in the task (:func:`lanegame.grid.operators.limit_blas_threads`),
    on every executor: a pool of one process per core already fills the cores, a threaded BLAS
    only spins against the other worker, and a Dask nanny starts its workers with one BLAS
    thread anyway, so the same limit makes a local and a Dask run agree to the bit."""
    from ..grid.operators import limit_blas_threads

    t0 = time.perf_counter()
    with limit_blas_threads():
        path = Path(run(spec, Path(out_dir)))
    return str(path), time.perf_counter() - t0


def _watch_parent(parent: int) -> None:
    """Worker initializer: exit when the coordinator dies (e.g. ``kill -9``), instead of
    lingering as an orphan that keeps a core busy."""
    def watch():
        while True:
            if os.getppid() != parent:
                os._exit(1)
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True).start()


class LocalExecutor:
    """A process pool (spawned processes: no state shared with the coordinator; one
    simulation per process, as libsumo needs) of ``workers`` processes, at most one per task
    (``tasks``: the batch's tasks left to run)."""

    def __init__(self, workers: int, tasks: int | None = None):
        self.workers = workers if tasks is None else pool_size(workers, tasks)
        self._new_pool()

    def _new_pool(self) -> None:
        # workers leave Ctrl-C to the coordinator, which stops them (close(wait=False))
        self.pool = new_pool(self.workers, self.workers, "spawn", initializer=_watch_parent,
                             initargs=(os.getpid(),))

    def submit(self, spec: TaskSpec, out_dir: str, attempt: int):
        return self.pool.submit(execute, get_kind(spec.kind).run, spec, out_dir)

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
        """Shut the pool down: after its tasks (``wait``), or at once, the running tasks'
        workers terminated (an interrupted or failed batch; a second call does nothing)."""
        if wait:
            self.pool.shutdown(wait=True, cancel_futures=True)
        else:
            stop_pool(self.pool)


class DaskExecutor:
    """The same tasks on a Dask distributed cluster (``scheduler`` address, or a LocalCluster of
    ``workers`` single-threaded processes on loopback)."""

    def __init__(self, workers: int, scheduler: str | None):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise SettingError("executor", "dask: needs dask[distributed] "
                                           "(pip install 'lanegame[dask]')") from None
        self.cluster: Any = None
        self.client: Any = None
        try:
            if scheduler:
                self.client = Client(scheduler, timeout="20s")
            else:
                self.cluster = LocalCluster(processes=True, n_workers=workers,
                                            threads_per_worker=1, host="127.0.0.1",
                                            dashboard_address=None)
                self.client = Client(self.cluster)
        except (OSError, TimeoutError) as exc:
            raise SettingError("scheduler", f"cannot reach {scheduler}: {exc}") from None

    def submit(self, spec: TaskSpec, out_dir: str, attempt: int):
        # retries are the ledger's business, not Dask's; a unique key per attempt
        return self.client.submit(execute, get_kind(spec.kind).run, spec, out_dir,
                                  key=f"{spec.id}-a{attempt}", pure=False, retries=0)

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
