"""The process pools (lanegame.workers): sized to the tasks, refused past a few per core,
workers that leave SIGINT to the parent, and a stop that leaves no process behind."""

from __future__ import annotations

import os
import signal
import time

import pytest

from lanegame import workers
from lanegame.errors import SettingError
from lanegame.pipeline.reproduce import pool_map


def _pid(_):
    return os.getpid()


def _handlers(_):
    return (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM))


def _sleep(seconds):
    time.sleep(seconds)
    return seconds


def test_a_pool_gets_at_most_one_process_per_task():
    assert workers.pool_size(100_000, 3) == 3 and workers.pool_size(2, 10) == 2
    assert workers.pool_size(4, 0) == 1
    # 64 workers asked for, 3 jobs: 3 processes at most do the work
    pids = pool_map(_pid, [0, 1, 2], 64)
    assert os.getpid() not in pids and 1 <= len(set(pids)) <= 3
    with workers.process_pool(10**5, 2) as pool:
        assert pool._max_workers == 2


def test_workers_past_a_few_per_core_are_refused(monkeypatch):
    monkeypatch.setattr(workers, "cores", lambda: 2)
    assert workers.check_workers(8) == 8
    with pytest.raises(SettingError, match=r"^workers: 9: more than 4 processes per core "
                                           r"\(8 on this machine's 2 cores\)"):
        workers.check_workers(9)
    with pytest.raises(SettingError, match="need at least 1"):
        workers.check_workers(0)


def test_workers_ignore_sigint_and_die_on_sigterm():
    with workers.process_pool(2, 2) as pool:
        got = list(pool.map(_handlers, [0, 1]))
    assert got == [(signal.SIG_IGN, signal.SIG_DFL)] * 2


def test_an_interrupted_pool_is_stopped_at_once_and_leaves_no_process():
    started = time.monotonic()
    procs = []
    with pytest.raises(KeyboardInterrupt), workers.process_pool(2, 6) as pool:
        futures = [pool.submit(_sleep, 30) for _ in range(6)]
        time.sleep(0.5)
        procs = list(pool._processes.values())
        raise KeyboardInterrupt
    # the six 30 s tasks are neither finished nor waited for
    assert time.monotonic() - started < 30
    assert procs and not any(p.is_alive() for p in procs)
    assert all(f.cancelled() or f.done() for f in futures)
