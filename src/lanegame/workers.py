"""Worker processes: how many a run may start, and pools that stop at once on Ctrl-C.

Every process pool of lanegame (the basis, the compositions and drives of ``reproduce``, the
simulator drives, the batch's local executor) is made by :func:`process_pool`:

* **sized to the work.** A pool gets at most one process per task (``min(workers, tasks)``):
  a pool of 100,000 processes for four roads forked 100,000 interpreters. A request past
  :data:`PER_CORE` processes per core (:func:`cores`) is refused before anything starts
  (:func:`check_workers`: the setting ``workers``): a CPU-bound process beyond the cores only
  waits its turn, and each holds its own copy of the models, so a few per core is all that
  can help (waiting on a simulator's I/O, say), and more only exhausts the machine.
* **stopped, not drained, by Ctrl-C.** The workers ignore SIGINT (a terminal sends it to the
  whole process group; a worker that caught it would print its own traceback and then take
  the next task) and take the default action on SIGTERM (a forked worker inherits the
  parent's handler, which raises). When the parent is interrupted (or fails) while the pool
  runs, the queued tasks are cancelled and the workers are terminated (SIGTERM, then SIGKILL
  after :data:`GRACE_SECONDS`) and reaped, instead of ``shutdown(wait=True)`` finishing every
  queued task first (more than a minute of ``reproduce``).

This module imports nothing of lanegame but :mod:`lanegame.errors` (the utilities' layer:
docs/architecture.md).
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from .errors import SettingError

__all__ = ["GRACE_SECONDS", "PER_CORE", "check_workers", "cores", "new_pool", "pool_size",
           "process_pool", "stop_pool"]

#: worker processes allowed per core (:func:`check_workers`)
PER_CORE = 4
#: seconds a terminated worker has to exit before it is killed
GRACE_SECONDS = 1.0


def cores() -> int:
    """The cores this process may run on (its CPU affinity; ``os.cpu_count()`` where that is
    unknown)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def check_workers(workers: int, setting: str = "workers") -> int:
    """``workers`` if it is 1 ..  :data:`PER_CORE` x :func:`cores`, else a one-line
    :class:`~lanegame.errors.SettingError` of ``setting`` (the command line words it as
    ``--workers``)."""
    n, limit = int(workers), PER_CORE * cores()
    if n < 1:
        raise SettingError(setting, f"{n}: need at least 1")
    if n > limit:
        raise SettingError(setting, f"{n}: more than {PER_CORE} processes per core "
                                    f"({limit} on this machine's {cores()} cores); a process "
                                    f"beyond the cores only waits its turn")
    return n


def pool_size(workers: int, tasks: int) -> int:
    """The processes a pool of ``tasks`` tasks gets: ``min(workers, tasks)``, at least 1."""
    return max(1, min(int(workers), int(tasks)))


def _worker_signals(initializer: Callable[..., Any] | None, args: tuple) -> None:
    """Worker initializer: ignore SIGINT (the parent decides), die on SIGTERM, then the
    caller's own initializer."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if initializer is not None:
        initializer(*args)


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel the queued tasks of ``pool`` and terminate its workers now (SIGTERM, SIGKILL
    after :data:`GRACE_SECONDS`), reaping them: nothing is left running."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    deadline = time.monotonic() + GRACE_SECONDS
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        with contextlib.suppress(Exception):
            if p.is_alive():
                p.kill()
                p.join(GRACE_SECONDS)
    # the pool's own management thread joins the same processes when it shuts down: when it
    # reaps one first, this thread's poll can miss the exit status for a moment, and the
    # process still reads as alive. Wait (briefly) until every exit status is known.
    deadline = time.monotonic() + GRACE_SECONDS
    while time.monotonic() < deadline and any(_alive(p) for p in procs):
        time.sleep(0.01)


def _alive(p) -> bool:
    """``p.is_alive()``, a process that cannot be asked counted as gone."""
    try:
        return bool(p.is_alive())
    except Exception:
        return False


def new_pool(workers: int, tasks: int, context: str = "fork",
             initializer: Callable[..., Any] | None = None,
             initargs: tuple = ()) -> ProcessPoolExecutor:
    """The pool of :func:`process_pool`, for a caller that keeps it open across calls (the
    batch's local executor): stop it with :func:`stop_pool` when interrupted."""
    import multiprocessing as mp

    return ProcessPoolExecutor(max_workers=pool_size(workers, tasks),
                               mp_context=mp.get_context(context),
                               initializer=_worker_signals, initargs=(initializer, initargs))


@contextlib.contextmanager
def process_pool(workers: int, tasks: int, context: str = "fork",
                 initializer: Callable[..., Any] | None = None,
                 initargs: tuple = ()) -> Iterator[ProcessPoolExecutor]:
    """A :class:`~concurrent.futures.ProcessPoolExecutor` of :func:`pool_size` processes
    (``context``: the multiprocessing start method) whose workers leave SIGINT to the parent
    (module docstring). On leaving normally the pool is shut down as usual (its tasks are
    done); on an exception, Ctrl-C included, it is stopped at once (:func:`stop_pool`) and
    the exception goes on."""
    pool = new_pool(workers, tasks, context, initializer, initargs)
    try:
        yield pool
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)
