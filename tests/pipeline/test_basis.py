"""The Phase 1 pipeline (thesis 4.3, Algorithm 2) called as a library: its config checks and
a basis directory written without the command line, equal to the command's."""

from __future__ import annotations

import ast
import os
import re
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lanegame import cli
from lanegame.errors import SettingError, UserError
from lanegame.evaluation import basis_runs
from lanegame.grid import Policy
from lanegame.pipeline import basis, calibrate, demo
from lanegame.pipeline.basis import BasisConfig, basis_roads, check_config, run_basis

TINY = ('name = "tiny"\nlanes = 3\nregion_length = 3\nspawn_probability = 0.5\n'
        'terrain = """\n#..\n.#.\n..#\n"""\n')


@pytest.mark.parametrize(("cfg", "setting", "problem"), [
    (BasisConfig(demos=1), "demos", "1: at least 2 demonstrations"),
    (BasisConfig(iterations=0), "iterations", "0: must be a positive integer"),
    (BasisConfig(learners=("mwal", "gail")), "learners", "'gail': unknown learner"),
    (BasisConfig(solver="dp"), "solver", "'dp': choose from exact, mc"),
    (BasisConfig(mc_epsilon=1.5), "mc_epsilon", "1.5: must lie in [0, 1]"),
    (BasisConfig(learners=("bc",), demos_from="sumo"), "learners",
     "bc: needs state-action records"),
    (BasisConfig(demo_set="some/set", demos_from="highway"), "demos_from",
     "highway: not with a demonstration set"),
])
def test_check_config_names_the_setting(cfg, setting, problem):
    with pytest.raises(SettingError) as exc:
        check_config(cfg)
    assert exc.value.setting == setting and exc.value.problem.startswith(problem)
    assert "--" not in str(exc.value) and "\n" not in str(exc.value)


def test_check_config_passes_the_defaults():
    assert check_config(BasisConfig()) == BasisConfig()


def test_basis_roads_refuses_a_road_of_two_regions(tmp_path):
    road = tmp_path / "two.toml"
    road.write_text('name = "two"\nlanes = 2\nregion_length = 2\nspawn_probability = 0.5\n'
                    'terrain = """\n..\n..\n.#\n.#\n"""\n')
    with pytest.raises(UserError, match="two has 2 regions; a basis road is one region"):
        basis_roads([str(road)])
    assert [r.name for r in basis_roads(["R1", "R1", "R2"])] == ["R1", "R2"]


def test_run_then_write_equals_the_command(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.basis",))
    tiny = tmp_path / "tiny.toml"
    tiny.write_text(TINY)
    assert cli.main(["basis", str(tiny), "--iterations", "3", "--demos", "10",
                     "--demo-steps", "50", "--no-figures", "--out", str(tmp_path / "cmd")]) == 0
    capsys.readouterr()
    out = tmp_path / "lib"
    out.mkdir()
    cfg = BasisConfig(iterations=3, demos=10, demo_steps=50, figures=False)
    result = run_basis(basis_roads([str(tiny)]), cfg, progress=False)
    assert list(out.iterdir()) == []  # computing wrote nothing
    table = basis_runs.write_basis(result, out, time.time())
    assert list(table.road) == ["tiny"]
    for d in (out, tmp_path / "cmd"):
        assert {p.name for p in d.iterdir()} >= {"basis.csv", "basis.parquet", "policies",
                                                 "manifest.json"}
    ours, theirs = (pd.read_csv(d / "basis.csv").drop(columns="seconds")
                    for d in (out, tmp_path / "cmd"))
    pd.testing.assert_frame_equal(ours, theirs)
    a, b = (Policy.load(d / "policies" / "tiny.npz") for d in (out, tmp_path / "cmd"))
    np.testing.assert_array_equal(a.table, b.table)
    assert not (out / ".finished-roads").exists()


def _same_policy(a: Policy, b: Policy) -> None:
    assert a.name == b.name and a.meta == b.meta
    np.testing.assert_array_equal(a.table, b.table)


def test_write_then_load_gives_the_result_back(tmp_path):
    tiny = tmp_path / "tiny.toml"
    tiny.write_text(TINY)
    roads = basis_roads(["R2", str(tiny)])
    cfg = BasisConfig(learners=("mwal", "lpal", "bc"), iterations=4, demos=6, demo_steps=60)
    result = run_basis(roads, cfg, progress=False)
    basis_runs.write_basis(result, tmp_path / "run")
    with pytest.raises(UserError, match="tiny"):  # a road file: its road must be handed in
        basis_runs.load_basis_result(tmp_path / "run")
    back = basis_runs.load_basis_result(tmp_path / "run", roads=roads)
    assert back.config == cfg and back.roads == result.roads
    pd.testing.assert_frame_equal(back.table(), result.table())
    for ours, theirs in zip(back.results, result.results, strict=True):
        assert ours.road == theirs.road and ours.plot is None and theirs.plot is not None
        np.testing.assert_array_equal(ours.mu_E, theirs.mu_E)
        np.testing.assert_array_equal(ours.mu_E_true, theirs.mu_E_true)
        assert list(ours.policies) == list(theirs.policies) == list(cfg.learners)
        for learner in cfg.learners:
            _same_policy(ours.policies[learner], theirs.policies[learner])
        # the learner's trace: MWAL's game value per iteration, none for the LP
        np.testing.assert_array_equal(ours.game_values("mwal"), theirs.game_values("mwal"))
        assert ours.game_values("mwal").shape == (4,) and ours.game_values("lpal").size == 0
    # written again from what was read: the same policies and table
    again = basis.BasisResult(back.roads, replace(back.config, figures=False), back.results)
    basis_runs.write_basis(again, tmp_path / "again")
    for name in ("R2", "tiny"):
        for learner in ("", "mwal/", "lpal/", "bc/"):
            _same_policy(Policy.load(tmp_path / "run" / "policies" / f"{learner}{name}.npz"),
                         Policy.load(tmp_path / "again" / "policies" / f"{learner}{name}.npz"))
    assert ((tmp_path / "run" / "basis.csv").read_bytes()
            == (tmp_path / "again" / "basis.csv").read_bytes())


def test_finished_roads_are_handed_to_the_caller_and_not_learned_again(tmp_path, monkeypatch):
    roads = basis_roads(["R1", "R2"])
    cfg = BasisConfig(iterations=2, demos=4, demo_steps=40, figures=False)
    saved = []
    first = run_basis(roads, cfg, progress=False,
                      finished=lambda road, res: saved.append(road.name))
    assert saved == ["R1", "R2"]
    learned = []
    real = basis.learn_road
    monkeypatch.setattr(basis, "learn_road",
                        lambda road, *a, **k: learned.append(road.name) or real(road, *a, **k))
    again = run_basis(roads, cfg, progress=False, done={"R1": first.results[0]})
    assert learned == ["R2"] and again.results[0] is first.results[0]
    pd.testing.assert_frame_equal(again.table().drop(columns="seconds"),
                                  first.table().drop(columns="seconds"))


# -- the pipeline computes, the evaluation layer writes -------------------------------------------
_WRITERS = {"atomic_write_bytes", "atomic_write_text", "write_manifest", "save", "to_csv",
            "to_parquet", "write_text", "write_bytes", "mkdir", "open", "savez",
            "savez_compressed", "rmtree", "prepare_output_dir", "run_directory", "dump"}


@pytest.mark.parametrize("module", [basis, calibrate, demo], ids=lambda m: m.__name__)
def test_the_pipeline_step_calls_no_writing_function(module):
    tree = ast.parse(Path(module.__file__).read_text())
    called = {n.func.attr if isinstance(n.func, ast.Attribute) else getattr(n.func, "id", "")
              for n in ast.walk(tree) if isinstance(n, ast.Call)}
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
                and (n.module or "").endswith("runio") for a in n.names}
    assert not called & _WRITERS and not imported
    text = Path(module.__file__).read_text()
    assert not re.search(r"--[a-z]", text) and "option=" not in text  # settings, not options


def test_computing_leaves_the_working_directory_empty(tmp_path, monkeypatch):
    from lanegame.scenarios import load_road

    monkeypatch.chdir(tmp_path)
    run_basis(basis_roads(["R1"]), BasisConfig(iterations=2, demos=4, demo_steps=30,
                                               learners=("mwal", "bc")), progress=False)
    demo.demo(load_road("R1"), demo.DemoConfig("R1", episodes=3, steps=10), progress=False)
    assert os.listdir(tmp_path) == []
