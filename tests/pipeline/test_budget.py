"""The drive budget (lanegame.pipeline.budget): the memory arithmetic and its refusal, the
time model, and the measured speed's cache (lanegame.evaluation.speed)."""

from __future__ import annotations

import json

import pytest

from lanegame.errors import UserError
from lanegame.evaluation import speed as machine
from lanegame.evaluation.speed import drive_budget, speed_cache_path
from lanegame.evaluation.speed import machine_speed as speed
from lanegame.pipeline import budget
from lanegame.pipeline.budget import (
    RECORD_BYTES,
    Speed,
    announce,
    check_memory,
)


def test_memory_is_steps_times_replicates_times_the_record_peak():
    assert check_memory(10**7, 20, 10**10) == 10**7 * 20 * RECORD_BYTES == 8 * 10**9
    assert check_memory(10**7, 20, 10**10, held=3) == 10**7 * 3 * RECORD_BYTES
    with pytest.raises(UserError, match=r"^`steps` 10,000,000 x `replicates` 20: the drive "
                                        r"records need about 7\.5 GiB .* over the limit of "
                                        r"4\.0 GiB \(`max_memory`\); lower `steps` or "
                                        r"`replicates`$"):
        check_memory(10**7, 20, 4 * 2**30)
    with pytest.raises(UserError, match=r"^7 steps: .* over the limit of 1\.0 KiB "
                                        r"\(`max_memory`\); fewer$"):
        check_memory(7, 40, 1024, place="{steps} steps", advice="fewer")


def test_the_time_model():
    sp = Speed("grid", per_step=1e-4, per_episode_step=1e-6, measured="now")
    # grid: one batch of replicates per policy
    assert sp.seconds(1000, 20) == pytest.approx(1000 * (1e-4 + 20e-6))
    # a simulator: one episode at a time, shared by the workers
    assert sp.seconds(1000, 20, workers=4, batched=False) == pytest.approx(
        1000 * 20 * (1e-4 + 1e-6) / 4)
    assert sp.seconds(1000, 2, workers=8, batched=False) == pytest.approx(
        1000 * 2 * (1e-4 + 1e-6) / 2)


def test_the_speed_is_measured_once_and_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    calls = []
    real = budget.measure_speed

    def counted(backend):
        calls.append(backend)
        return real(backend)

    monkeypatch.setattr(budget, "measure_speed", counted)
    first = speed("grid")
    assert first is not None and not first.cached and calls == ["grid"]
    assert first.per_step > 0 and first.per_episode_step >= 0
    assert speed_cache_path() == tmp_path / "lanegame" / "speed.json"
    again = speed("grid")
    assert again is not None and again.cached and calls == ["grid"]
    assert (again.per_step, again.per_episode_step) == (first.per_step, first.per_episode_step)
    # a damaged cache is measured again, not an error
    speed_cache_path().write_text("{not json")
    assert speed("grid") is not None and calls == ["grid", "grid"]
    assert json.loads(speed_cache_path().read_text())  # and rewritten


def test_an_unwritable_cache_still_gives_a_speed(tmp_path, monkeypatch):
    (tmp_path / "afile").write_text("x")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "afile"))  # its 'lanegame' can't exist
    sp = speed("grid")
    assert sp is not None and not sp.cached


def test_announced_only_past_a_minute(monkeypatch, capsys):
    monkeypatch.setattr(machine, "machine_speed", lambda backend, measure=True: Speed(
        backend, 1e-3, 0.0, "2026-01-01T00:00:00Z", cached=True, source=str(speed_cache_path())))
    short = drive_budget("grid", 1000, 20, 12, "12 policies x 1 road x 20 replicates")
    assert short.seconds == pytest.approx(12.0) and not announce(short)
    long = drive_budget("grid", 100_000, 20, 12, "12 policies x 1 road x 20 replicates")
    assert long.seconds == pytest.approx(1200.0) and announce(long)
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"lanegame: estimate: driving 12 policies x 1 road x 20 replicates x 100,000 "
                   f"steps on grid: ~20 min, records ~76 MiB at a time (speed cached "
                   f"2026-01-01T00:00:00Z, {speed_cache_path()}; Ctrl-C keeps finished work "
                   f"for --resume where the command has it)"]


def test_a_simulators_start_is_not_read_as_speed(monkeypatch):
    """A simulator's first drive carries its start (imports, the first environment: about a
    second on highway-env). The per-step figure is the slope between two warm drives, not a
    fraction of the long one: a fake simulator costing 1 s to start and 1 ms per step reads
    1 ms per step."""
    costs: list[float] = []

    class Sim:
        module = "fake"

        def drive(self, road, policy, steps, seeds):
            costs.append((1.0 if not costs else 0.0) + 1e-3 * steps + 0.01)

    monkeypatch.setattr(budget, "get_backend", lambda name: Sim())
    monkeypatch.setattr(budget, "_timed", lambda fn: (fn(), costs[-1])[1])
    per_step, per_episode_step = budget._measure("fake")
    assert per_step == 0.0
    assert per_episode_step == pytest.approx(1e-3, rel=1e-9)


def test_the_guard_counts_the_rows_kept_beside_the_records():
    from lanegame.pipeline.budget import REPLICATE_ROW_BYTES, run_bytes

    assert run_bytes(10, 3, 7, 100) == 10 * 3 * RECORD_BYTES + 700
    # many short drives: the rows, not the records, are what a run holds
    assert check_memory(2, 10**6, 10**11, rows=14 * 10**6) == (
        2 * 10**6 * RECORD_BYTES + 14 * 10**6 * REPLICATE_ROW_BYTES)
    with pytest.raises(UserError, match=r"^`steps` 2 x `replicates` 1,000,000: the run needs "
                                        r"about 34 GiB \(drive records 76 MiB at a time, .*; "
                                        r"14,000,000 rows kept until the run is written 34 GiB, "
                                        r"2,600 bytes each\), over the limit of 1\.0 GiB"):
        check_memory(2, 10**6, 2**30, rows=14 * 10**6, row_what="rows")
