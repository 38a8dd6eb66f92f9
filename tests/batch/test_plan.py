"""lanegame batch planning: the suite's [batch] table (structure in scenarios, meaning in
batch.plan), the plan of the shipped suites, sweeps and --quick, task ids."""

from __future__ import annotations

import subprocess
import sys

import pytest
from batch_helpers import EXPERT, write_suite

from lanegame.batch import TaskSpec, plan_tasks
from lanegame.cli import main
from lanegame.errors import UserError
from lanegame.scenarios import load_suite


@pytest.mark.parametrize("batch, message", [
    ("[batch]\nbackends = ['grid']\n", r"batch\.kind: missing key"),
    ("[batch]\nkind = 'grid-expert'\n", r"batch\.backends: missing key"),
    ("[batch]\nkind = 'grid-expert'\nbackends = ['grid']\nworkers = 2\n",
     r"batch\.workers: unknown key"),
    ("[batch]\nkind = 'grid-expert'\nbackends = []\n", r"batch\.backends: expected a non-empty"),
    ("[batch]\nkind = 'grid-expert'\nbackends = ['grid', 'grid']\n",
     r"batch\.backends: repeated"),
    ("[batch]\nkind = 'grid-expert'\nbackends = ['grid']\nseeds = [-1]\n",
     r"batch\.seeds: entry 1: -1 is not a non-negative integer"),
    ("[batch]\nkind = 'grid-expert'\nbackends = ['grid']\nseeds = [1.5]\n",
     r"batch\.seeds: entry 1"),
    ("[batch]\nkind = 'grid-expert'\nbackends = ['grid']\n[batch.settings]\nsteps = {a = 1}\n",
     r"batch\.settings\.steps: expected a string, number or boolean"),
    ("[batch]\nkind = 'grid-expert'\nbackends = ['grid']\n[batch.quick]\nsteps = []\n",
     r"batch\.quick\.steps: empty list"),
    ("batch = 3\n", r"batch: expected a table"),
])
def test_suite_batch_structure_errors(tmp_path, batch, message):
    path = write_suite(tmp_path, batch)
    with pytest.raises(UserError, match=rf"^{path}: {message}"):
        load_suite(str(path))


@pytest.mark.parametrize("batch, message", [
    ("[batch]\nkind = 'train'\nbackends = ['grid']\n", r"batch\.kind: unknown task kind 'train'"),
    ("[batch]\nkind = 'evaluate'\nbackends = ['carla']\nlearners = ['mwal']\n",
     r"batch\.backends: entry 1: unknown backend 'carla'"),
    ("[batch]\nkind = 'evaluate'\nbackends = ['grid']\n", r"batch\.learners: missing key"),
    ("[batch]\nkind = 'evaluate'\nbackends = ['grid-calibrated']\nlearners = ['mwal']\n",
     r"batch\.calibrate: missing key"),
    (("[batch]\nkind = 'evaluate'\nbackends = ['grid']\nlearners = ['mwal']\n"
     "calibrate = ['sumo']\n"), r"batch\.calibrate: given but"),
    (("[batch]\nkind = 'evaluate'\nbackends = ['grid', 'grid-calibrated']\n"
     "learners = ['mwal']\ncalibrate = ['grid']\n"), r"batch\.calibrate: entry 1: unknown"),
    ("[batch]\nkind = 'grid-expert'\nbackends = ['sumo']\n",
     r"batch\.backends: kind grid-expert"),
])
def test_suite_batch_semantic_errors(tmp_path, batch, message):
    path = write_suite(tmp_path, batch)
    with pytest.raises(UserError, match=rf"^{path}: {message}"):
        plan_tasks(load_suite(str(path)))


def test_cli_error_is_one_line_and_writes_nothing(tmp_path, capsys):
    path = write_suite(tmp_path, "[batch]\nkind = 'grid-expert'\nbackends = ['grid']\nx = 1\n")
    out = tmp_path / "out"
    assert main(["batch", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "batch.x: unknown key" in err[0]
    assert not out.exists()


def test_suite_without_batch_is_refused(tmp_path):
    with pytest.raises(UserError, match=r"^builtin:basis: batch: missing table"):
        plan_tasks(load_suite("basis"))


def test_shipped_suites_plan():
    thesis = plan_tasks(load_suite("thesis"))
    basis = [t for t in thesis if t.kind == "basis"]
    # each primitive learned once (one task per basis road), shared by all 11 roads
    assert [t.road for t in basis] == [f"R{i}" for i in range(1, 9)]
    composes = {t.road: t for t in thesis if t.kind == "compose"}
    assert all(t.depends == tuple(b.id for b in basis) for t in composes.values())
    evals = [t for t in thesis if t.kind == "evaluate"]
    # each road composed once; its evaluation on each backend reads that composite
    assert len(evals) == 11 and all(t.depends == (composes[t.road].id,) for t in evals)
    compare = plan_tasks(load_suite("compare"), quick=True)
    cal = [t for t in compare if t.kind == "calibrate"]
    assert sorted(t.backend for t in cal) == ["highway", "sumo"]
    grid_cal = [t for t in compare if t.backend == "grid-calibrated"]
    assert {t.calibrated_on for t in grid_cal} == {"highway", "sumo"} and len(grid_cal) == 22
    for t in grid_cal:  # each calibrated row reads its simulator's calibration
        assert any(d.startswith(f"calibrate-{t.calibrated_on}-") for d in t.depends)
    # dependencies come before the tasks that read them
    seen = set()
    for t in compare:
        assert set(t.depends) <= seen
        seen.add(t.id)
    assert len({t.id for t in compare}) == len(compare)


def test_settings_sweep_and_quick(tmp_path):
    path = write_suite(tmp_path, EXPERT.replace("steps = 120", "steps = [120, 60]"))
    suite = load_suite(str(path))
    tasks = plan_tasks(suite)
    assert len(tasks) == 2 * 2 * 2  # roads x seeds x steps
    assert sorted({t.setting("steps") for t in tasks}) == [60, 120]
    quick = plan_tasks(suite, quick=True)
    assert len(quick) == 4 and {t.setting("steps") for t in quick} == {20}
    assert {t.setting("replicates") for t in quick} == {2}


def test_spec_roundtrip_and_stable_id():
    spec = TaskSpec("grid-expert", "R1", "grid", "expert", 3, (("steps", 10),), depends=("a",))
    again = TaskSpec.from_json(spec.to_json())
    assert again == spec and again.id == spec.id
    assert spec.id != TaskSpec("grid-expert", "R1", "grid", "expert", 4, (("steps", 10),)).id


@pytest.mark.parametrize("table, key", [("settings", "replicats"), ("quick", "stpes")])
def test_unknown_setting_names_the_suite_file_and_key(tmp_path, table, key):
    batch = EXPERT.replace(
        f"[batch.{table}]\n", f"[batch.{table}]\n{key} = 2\n")
    path = write_suite(tmp_path, batch)
    with pytest.raises(UserError, match=rf"^{path}: batch\.{table}\.{key}: not a setting of "
                                        r"kind grid-expert \(its settings: replicates, steps\)$"):
        plan_tasks(load_suite(str(path)))


def test_unknown_setting_is_one_line_on_the_command_line(tmp_path, capsys, one_line_error):
    path = write_suite(tmp_path, EXPERT.replace("steps = 120", "replicats = 2"))
    code = main(["batch", str(path), "--out", str(tmp_path / "o")])
    one_line_error(code, capsys.readouterr().err, str(path), "batch.settings.replicats")
    assert not (tmp_path / "o").exists()


def test_evaluate_accepts_the_basis_composition_and_calibration_settings(tmp_path):
    batch = """
    [batch]
    kind = "evaluate"
    backends = ["grid"]
    learners = ["mwal"]
    [batch.settings]
    basis_iterations = 5
    compose_solver = "exact"
    calibration_steps = 10
    iterations = 3
    """
    tasks = plan_tasks(load_suite(str(write_suite(tmp_path, batch))))
    assert {t.kind for t in tasks} == {"basis", "compose", "evaluate"}
    # the collision weight reaches the composition's config (a TOML integer as a float)
    from lanegame.batch.tasks import _composition_settings

    swept = plan_tasks(load_suite(str(write_suite(
        tmp_path, batch + "collision_weight = [1, 4.5]\n", name="cw.toml"))))
    weights = {_composition_settings(t).get("collision_weight") for t in swept
               if t.kind == "compose"}
    assert weights == {1.0, 4.5} and all(type(w) is float for w in weights)
    with pytest.raises(UserError, match=r"batch\.settings\.fail_road: not a setting of kind "
                                        r"evaluate"):
        bad = write_suite(tmp_path, batch + "fail_road = 'R1'\n", name="b.toml")
        plan_tasks(load_suite(str(bad)))


def test_runner_test_kinds_are_not_shipped():
    """flaky and fail exist only while the tests register them."""
    code = ("from lanegame.batch import TASK_KINDS; "
            "print(' '.join(TASK_KINDS))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["basis", "calibrate", "compose", "evaluate", "baseline", "grid-expert"]


SWEEP = """
[batch]
kind = "evaluate"
backends = ["grid", "highway", "sumo", "grid-calibrated"]
calibrate = ["highway", "sumo"]
learners = ["mwal"]
[batch.settings]
traffic = ["thesis", "mobil", "krauss:sigma=0.3"]
"""


def test_a_traffic_sweep_runs_each_mode_on_its_own_simulators(tmp_path):
    from collections import Counter

    tasks = plan_tasks(load_suite(str(write_suite(tmp_path, SWEEP, roads='["R1"]'))))
    cells = Counter((s.backend, s.calibrated_on, str(s.setting("traffic")))
                    for s in tasks if s.kind == "evaluate")
    assert cells == Counter({
        ("grid", "", "thesis"): 1, ("highway", "", "thesis"): 1, ("sumo", "", "thesis"): 1,
        ("grid-calibrated", "highway", "thesis"): 1, ("grid-calibrated", "sumo", "thesis"): 1,
        ("highway", "", "mobil"): 1, ("grid-calibrated", "highway", "mobil"): 1,
        ("sumo", "", "krauss:sigma=0.3"): 1, ("grid-calibrated", "sumo", "krauss:sigma=0.3"): 1})
    # every simulator mode is calibrated on its own arrivals; basis and composition are shared
    cal = Counter((s.backend, str(s.setting("traffic"))) for s in tasks
                  if s.kind == "calibrate")
    assert cal == Counter({("highway", "thesis"): 1, ("sumo", "thesis"): 1,
                           ("highway", "mobil"): 1, ("sumo", "krauss:sigma=0.3"): 1})
    assert sum(s.kind == "compose" for s in tasks) == 1
    assert sum(s.kind == "basis" for s in tasks) == 2


@pytest.mark.parametrize("value, message", [
    ("'carla'", r"batch\.settings\.traffic: unknown traffic mode 'carla'"),
    ("['thesis', 'idm:sigma=0.5']", r"batch\.settings\.traffic: entry 2: idm: sigma is SUMO"),
])
def test_bad_traffic_settings_name_the_suite(tmp_path, value, message):
    batch = SWEEP.replace("traffic = [\"thesis\", \"mobil\", \"krauss:sigma=0.3\"]",
                          f"traffic = {value}")
    path = write_suite(tmp_path, batch)
    with pytest.raises(UserError, match=rf"^{path}: {message}"):
        plan_tasks(load_suite(str(path)))


def test_robustness_suite_plan():
    from collections import Counter

    tasks = plan_tasks(load_suite("robustness"), quick=True)
    kinds = Counter(s.kind for s in tasks)
    # 11 roads x (grid + 3 highway + 3 SUMO modes + 6 calibrated grids); one calibration per
    # simulator mode
    assert kinds == Counter({"evaluate": 143, "compose": 11, "basis": 8, "calibrate": 6})
