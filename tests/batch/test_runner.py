"""lanegame batch runner: the local runner, retries, resume after kill -9, --quick, the Dask
LocalCluster executor, baseline on SUMO with a calibrated grid, and kind evaluate end to end."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from batch_helpers import EXPERT, PY, ledger_rows, write_suite

from lanegame.batch import METRIC_COLUMNS, BatchConfig, run_batch
from lanegame.cli import main
from lanegame.errors import UserError
from lanegame.grid import RoadModel
from lanegame.scenarios import load_road


def test_local_runner(tmp_path):
    path = write_suite(tmp_path, EXPERT)
    res = run_batch(BatchConfig(str(path), str(tmp_path / "out"), workers=2), progress=False)
    assert (res.done, res.failed) == (4, 0)
    table = pd.read_csv(tmp_path / "out" / "metrics.csv", keep_default_na=False)
    assert list(table.columns[:len(METRIC_COLUMNS)]) == list(METRIC_COLUMNS)
    assert {"task", "learner", "seed", "calibrated_on"} <= set(table.columns)
    assert len(table) == 8  # 2 roads x 2 seeds x (expert, random)
    assert not table.duplicated(["road", "policy", "seed"]).any()
    parquet = pd.read_parquet(tmp_path / "out" / "metrics.parquet")
    pd.testing.assert_frame_equal(parquet.reset_index(drop=True), res.table, check_dtype=False)
    # the expert never leaves the pavement of R1; the random policy collides about 1 in 10
    r1 = table[table.road == "R1"].set_index(["policy", "seed"])
    assert (r1.loc["expert", "off_paved_rate"] == 0).all()
    assert r1.loc["random", "exact_collision_rate"].iloc[0] == pytest.approx(0.1, abs=0.01)
    assert all(r[1] == "done" and r[2] == 1 for r in ledger_rows(tmp_path / "out"))
    # a second run without --resume is refused and changes nothing
    before = (tmp_path / "out" / "metrics.csv").read_bytes()
    with pytest.raises(UserError, match=r"out: holds a previous run"):
        run_batch(BatchConfig(str(path), str(tmp_path / "out")), progress=False)
    assert (tmp_path / "out" / "metrics.csv").read_bytes() == before


def test_retries_and_failures(tmp_path):
    roads = '["R1", "R2"]'
    flaky = write_suite(tmp_path, EXPERT.replace("grid-expert", "flaky"), roads, "flaky.toml")
    res = run_batch(BatchConfig(str(flaky), str(tmp_path / "f"), workers=2, retries=1),
                    progress=False)
    rows = ledger_rows(tmp_path / "f")
    assert res.failed == 0 and all(r[1] == "done" and r[2] == 2 for r in rows)
    assert len(res.table) == 8

    # tasks that always fail are recorded failed after 1 + retries attempts
    fail = write_suite(tmp_path, EXPERT.replace("grid-expert", "fail"), roads, "fail.toml")
    res = run_batch(BatchConfig(str(fail), str(tmp_path / "x"), workers=1, retries=2),
                    progress=False)
    rows = ledger_rows(tmp_path / "x")
    assert res.failed == 4 and all(r[1] == "failed" and r[2] == 3 for r in rows)
    assert all("always fails on purpose" in r[3] for r in rows)
    assert len(res.table) == 0 and (tmp_path / "x" / "metrics.parquet").is_file()


def test_failed_task_does_not_stop_the_others(tmp_path, capsys):
    batch = EXPERT.replace("grid-expert", "fail").replace("replicates = 3",
                                                          "replicates = 3\nfail_road = 'R1'")
    path = write_suite(tmp_path, batch)
    out = tmp_path / "out"
    assert main(["batch", str(path), "--out", str(out), "--retries", "1"]) == 1
    states = {(r[0].split("-")[1], r[1], r[2]) for r in ledger_rows(out)}
    assert states == {("R1", "failed", 2), ("R2", "done", 1)}
    table = pd.read_csv(out / "metrics.csv")
    assert set(table.road) == {"R2"} and len(table) == 4 and set(table.fail_road) == {"R1"}
    assert "2 task(s) done, 2 failed" in capsys.readouterr().out
    # --resume gives failed tasks a new set of attempts (they fail again here)
    assert main(["batch", str(path), "--out", str(out), "--resume", "--retries", "0"]) == 1
    assert {r[2] for r in ledger_rows(out) if r[1] == "failed"} == {1}


def _cli(*args: str) -> list[str]:
    return [PY, "-m", "lanegame.cli", *args]


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(_cli(*args), capture_output=True, text=True, check=False)


def test_kill_and_resume(tmp_path):
    """kill -9 the coordinator (and its workers) once the ledger shows finished tasks, resume,
    and compare with an uninterrupted run: same rows, no duplicates."""
    batch = EXPERT.replace("seeds = [0, 1]", "seeds = [0, 1, 2, 3]").replace(
        "steps = 120", "steps = 300")
    path = write_suite(tmp_path, batch, '["R2", "road6"]')
    ref, out = tmp_path / "ref", tmp_path / "out"
    staging = tmp_path / "out.incomplete"  # where the run lives until it completes
    proc = subprocess.Popen(_cli("batch", str(path), "--out", str(out), "--workers", "1"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.time() + 60
    done = 0
    try:
        while time.time() < deadline and proc.poll() is None:
            if (staging / "ledger.sqlite").exists():
                try:
                    done = sum(r[1] == "done" for r in ledger_rows(staging))
                except sqlite3.OperationalError:
                    done = 0
                if done >= 2:
                    break
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert 2 <= done < 8, "the run must be killed mid-way"
    states = [r[1] for r in ledger_rows(staging)]
    assert "pending" in states or "running" in states
    assert not out.exists() and not (staging / "metrics.csv").exists()
    # without --resume the interrupted run is refused
    r = _run_cli("batch", str(path), "--out", str(out))
    assert r.returncode == 2 and "--resume" in r.stderr
    r = _run_cli("batch", str(path), "--out", str(out), "--resume", "--workers", "2")
    assert r.returncode == 0, r.stderr
    run_batch(BatchConfig(str(path), str(ref), workers=2), progress=False)
    a = pd.read_csv(out / "metrics.csv")
    b = pd.read_csv(ref / "metrics.csv")
    assert len(a) == 16 and not a.duplicated(["road", "policy", "seed"]).any()
    pd.testing.assert_frame_equal(a, b)
    assert all(r[1] == "done" for r in ledger_rows(out)) and not staging.exists()


def test_quick_cli(tmp_path, capsys):
    path = write_suite(tmp_path, EXPERT)
    assert main(["batch", str(path), "--quick", "--out", str(tmp_path / "q")]) == 0
    table = pd.read_parquet(tmp_path / "q" / "metrics.parquet")
    assert set(table.steps) == {20} and set(table.replicates) == {2}
    out = capsys.readouterr().out
    assert "4 task(s) done, 0 failed" in out
    # the next step named: the report of the finished run
    assert out.splitlines()[-1].startswith(f"next: lanegame report {tmp_path / 'q'}")
    # resuming with another budget is refused
    assert main(["batch", str(path), "--resume", "--out", str(tmp_path / "q")]) == 2
    assert "another suite or budget" in capsys.readouterr().err


@pytest.mark.dask
def test_dask_local_cluster(tmp_path):
    """The same tasks on a LocalCluster of 2 worker processes on loopback, with a retry: the
    flaky tasks fail once each, then give exactly the local runner's numbers."""
    flaky = write_suite(tmp_path, EXPERT.replace("grid-expert", "flaky"))
    res = run_batch(BatchConfig(str(flaky), str(tmp_path / "d"), workers=2, executor="dask",
                                retries=1), progress=False)
    assert (res.done, res.failed) == (4, 0)
    assert all(r[1] == "done" and r[2] == 2 for r in ledger_rows(tmp_path / "d"))
    ref = run_batch(BatchConfig(str(write_suite(tmp_path, EXPERT, name="e.toml")),
                                str(tmp_path / "l"), workers=1), progress=False)
    cols = list(METRIC_COLUMNS) + ["seed"]
    pd.testing.assert_frame_equal(res.table[cols], ref.table[cols])


@pytest.mark.sumo
def test_baseline_on_sumo_with_calibrated_grid(tmp_path):
    """kind baseline on grid, SUMO and the grid with SUMO-calibrated traffic: the calibrate
    task runs once and the calibrated rows use its spawn probability and lane weights."""
    import json

    from lanegame.grid import uniform_policy
    from lanegame.grid.space import car_space

    batch = """
    [batch]
    kind = "baseline"
    backends = ["grid", "sumo", "grid-calibrated"]
    calibrate = ["sumo"]
    [batch.settings]
    steps = 40
    replicates = 2
    calibration_steps = 300
    """
    path = write_suite(tmp_path, batch, '["R2"]')
    res = run_batch(BatchConfig(str(path), str(tmp_path / "o"), workers=2), progress=False)
    assert (res.done, res.failed) == (4, 0)  # calibrate + 3 backends
    t = res.table.set_index(["backend", "policy"])
    assert set(t.index.get_level_values(0)) == {"grid", "sumo", "grid-calibrated"}
    assert t.loc[("grid-calibrated", "random"), "calibrated_on"] == "sumo"
    assert np.isnan(t.loc[("sumo", "expert"), "exact_collision_rate"])
    (cal_file,) = (tmp_path / "o" / "calibration").glob("sumo-s0-*/calibration.json")
    cal = json.loads(cal_file.read_text())
    road = load_road("R2").with_traffic(cal["spawn_probability"], cal["lane_weights"])
    C = car_space(road.lanes, road.region_length).size
    exact = RoadModel.from_road(road).long_run_rates(uniform_policy(road.lanes, road.rows, C))
    assert t.loc[("grid-calibrated", "random"), "exact_collision_rate"] == pytest.approx(
        exact["collisions"])
    # with the thesis traffic (p = 0.5, uniform) the random policy collides 0.5 / 5 = 0.1
    assert t.loc[("grid", "random"), "exact_collision_rate"] == pytest.approx(0.1, abs=1e-9)


def test_evaluate_kind_end_to_end(tmp_path):
    """kind evaluate on the grid: one basis task per basis road (the same primitives as
    lanegame basis with the same seed), one composition per road, then evaluate's rows."""
    from lanegame.grid import Policy
    from lanegame.pipeline import basis as basis_mod

    batch = """
    [batch]
    kind = "evaluate"
    backends = ["grid"]
    learners = ["mwal"]
    [batch.settings]
    steps = 40
    replicates = 2
    iterations = 10
    basis_iterations = 5
    demos = 20
    demo_steps = 100
    """
    path = tmp_path / "ev.toml"
    path.write_text('name = "ev"\nbasis = ["R7", "R8"]\nroads = ["road1"]\n'
                    + textwrap.dedent(batch))
    res = run_batch(BatchConfig(str(path), str(tmp_path / "o"), workers=2), progress=False)
    assert (res.done, res.failed) == (4, 0)  # 2 basis + 1 compose + 1 evaluate
    policies = list(res.table.policy)
    assert policies[:8] == ["composite-assigned", "composite-gpi", "composite-gated",
                            "composite", "composite-purified", "optimal", "expert", "R7"]
    assert policies[-2:] == ["R7", "R8"]
    # the demonstrator is driven beside them, and every policy is set against it; on the
    # grid by the exact difference of the long-run rates
    ex = pd.read_csv(tmp_path / "o" / "expert.csv")
    assert set(ex.metric) == {"off_paved_rate", "collision_rate", "reward_per_step"}
    assert "expert" not in set(ex.policy) and set(ex.method) == {"exact"}
    t = res.table.set_index("policy")
    gpi = ex[(ex.policy == "composite-gpi") & (ex.metric == "collision_rate")].iloc[0]
    assert gpi["diff"] == pytest.approx(t.at["composite-gpi", "exact_collision_rate"]
                                        - t.at["expert", "exact_collision_rate"], abs=1e-12)
    comp = pd.read_csv(tmp_path / "o" / "comparisons.csv")
    assert set(comp.method) == {"exact"} and (comp.diff_low == comp.diff_high).all()
    assert set(res.table.road) == {"road1"} and set(res.table.steps) == {40}
    # the composite is composed once and reused by the evaluation
    (work,) = (tmp_path / "o" / "work").iterdir()
    assert [p.name for p in (work / "compositions").iterdir()] == ["road1"]
    # the primitives are those of `lanegame basis --seed 0` on the same roads
    cfg = basis_mod.BasisConfig(learners=("mwal",), iterations=5, demos=20, demo_steps=100,
                                seed=0, figures=False)
    roads = [load_road(r) for r in ("R7", "R8")]
    ref = basis_mod.run_basis(roads, cfg, progress=False).results
    (bdir,) = (tmp_path / "o" / "basis").iterdir()
    # evaluate's reuse check accepts the composite the compose task left (no recomposition)
    from lanegame.evaluation.basis_runs import load_basis
    from lanegame.evaluation.runs import reusable_composition
    from lanegame.learning.composition import CompositionConfig
    from lanegame.pipeline import evaluate as ev

    cfg_ev = ev.EvaluateConfig(composition=CompositionConfig(iterations=10))
    assert reusable_composition(work, load_road("road1"), load_basis(bdir), cfg_ev) is not None
    for road, r in zip(roads, ref, strict=True):
        ours = Policy.load(bdir / "policies" / f"{road.name}.npz")
        # equal up to rounding (BLAS summation order may differ between processes)
        np.testing.assert_allclose(ours.table, r.policies["mwal"].table, rtol=1e-9, atol=1e-12)


def _blas_threads() -> int:
    """How many threads BLAS would use now in this process."""
    from threadpoolctl import threadpool_info

    return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")


def _blas_threads_seen(spec, out_dir):
    """A task function that writes how many threads BLAS would use while it runs."""
    path = Path(out_dir) / "threads.txt"
    path.write_text(str(_blas_threads()))
    return path


def test_tasks_run_with_one_blas_thread(tmp_path):
    """Every executor runs a task with BLAS single-threaded (a Dask nanny does so on its own),
    and the caller's limit is back afterwards: local and Dask runs then agree to the bit."""
    from threadpoolctl import threadpool_limits

    from lanegame.batch.executors import execute

    with threadpool_limits(2, user_api="blas"):
        assert _blas_threads() == 2
        path, seconds = execute(_blas_threads_seen, None, str(tmp_path))
        assert Path(path).read_text() == "1"
        assert seconds >= 0
        assert _blas_threads() == 2
