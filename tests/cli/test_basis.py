"""``lanegame basis``: end to end on a tiny road with a tiny budget (files, columns, policies,
determinism) and one-line errors that write nothing."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from lanegame import cli
from lanegame.grid import Policy
from lanegame.pipeline.basis import COLUMNS

TINY = ('name = "tiny"\nlanes = 3\nregion_length = 3\nspawn_probability = 0.5\n'
        'terrain = """\n#..\n.#.\n..#\n"""\n')
LONG = ('name = "long"\nlanes = 2\nregion_length = 2\nspawn_probability = 0.5\n'
        'terrain = """\n..\n..\n.#\n.#\n"""\n')


@pytest.fixture(autouse=True)
def only_basis_command(monkeypatch):
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.basis",))


@pytest.fixture
def tiny_file(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p


def run(capsys, *argv):
    code = cli.main(["basis", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_end_to_end_tiny_budget(tmp_path, tiny_file, capsys):
    out = tmp_path / "run"
    code, stdout, _ = run(capsys, str(tiny_file), "--iterations", "5", "--demos", "20",
                          "--demo-steps", "300", "--learner", "mwal,lpal",
                          "--learner", "projection", "--learner", "bc", "--compare-steps",
                          "--out", str(out))
    assert code == 0, stdout
    table = pd.read_csv(out / "basis.csv")
    assert tuple(table.columns) == COLUMNS
    assert list(table.learner) == ["mwal", "lpal", "projection", "bc"]
    assert (table.road == "tiny").all() and (table.demos == 20).all()
    pd.testing.assert_frame_equal(pd.read_parquet(out / "basis.parquet"), table)
    # no learner beats the LP's max-min value; LPAL attains it
    assert (table.game_value <= table.lpal_value + 1e-6).all()
    lp = table[table.learner == "lpal"].iloc[0]
    assert lp.game_value == pytest.approx(lp.lpal_value, abs=1e-6)
    assert (table.lpal_value >= table.expert_game_value - 1e-9).all()
    # the random baseline (4.3.2) is worse than the expert on the equal-weights reward
    assert (table.random_reward < table.expert_reward).all()
    # policies: the first learner's at policies/<road>.npz, all under policies/<learner>/
    pol = Policy.load(out / "policies" / "tiny.npz")
    assert pol.table.shape == (34, 3, 3, 3)
    assert pol.meta["learner"] == "mwal" and pol.meta["iterations"] == 5
    assert len(pol.meta["game_values"]) == 5 and len(pol.meta["mu_E"]) == 4
    assert len(pol.meta["game_values_thesis"]) == 5  # --compare-steps (default: tuned)
    assert pol.meta["step_size"] == "tuned"
    # the share of states filled from the learner's own iterates (never reached on the road)
    assert table.filled_share.between(0.0, 1.0).all()
    bc = Policy.load(out / "policies" / "bc" / "tiny.npz")
    assert bc.meta["filled_share"] == pytest.approx(
        table[table.learner == "bc"].filled_share.iloc[0])
    for learner in ("mwal", "lpal", "projection", "bc"):
        assert (out / "policies" / learner / "tiny.npz").is_file()
    assert (out / "figures" / "tiny.png").stat().st_size > 1000
    assert (out / "figures" / "tiny_game_value.png").stat().st_size > 1000
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["command"] == "basis"
    assert manifest["config"]["learners"] == ["mwal", "lpal", "projection", "bc"]
    assert len(manifest["mu_E"]["tiny"]) == 4
    # every apprentice more than 0.01 below the expert's long-run reward is named on stdout
    low = table[table.apprentice_reward < table.expert_reward - 0.01]
    notes = [line for line in stdout.splitlines() if line.startswith("note: ")]
    assert len(notes) == len(low)
    for r in low.itertuples():
        assert any(f"{r.learner} on {r.road} " in line for line in notes)


def test_below_expert_lines():
    from lanegame.evaluation.basis_runs import below_expert

    table = pd.DataFrame({"road": ["R6", "R6", "R3"], "learner": ["mwal", "lpal", "lpal"],
                          "apprentice_reward": [0.85, 0.835, 0.885],
                          "expert_reward": [0.85, 0.85, 0.857]})
    lines = below_expert(table)
    assert lines == [("note: lpal on R6 scores 0.8350 per step in the long run, more than 0.01 "
                      "below the expert's 0.8500")]
    assert below_expert(table, margin=0.02) == []


def test_same_seed_same_numbers_and_mc_solver(tmp_path, tiny_file, capsys):
    tables = []
    for name in ("a", "b"):
        code, _, err = run(capsys, str(tiny_file), "--iterations", "3", "--demos", "10",
                           "--demo-steps", "200", "--solver", "mc", "--mc-episodes", "5",
                           "--mc-steps", "30", "--seed", "4", "--no-figures",
                           "--out", str(tmp_path / name))
        assert code == 0, err
        tables.append(pd.read_csv(tmp_path / name / "basis.csv").drop(columns="seconds"))
    pd.testing.assert_frame_equal(*tables)
    assert tables[0].solver[0] == "mc"
    assert not (tmp_path / "a" / "figures").exists()


@pytest.mark.parametrize("argv,needles", [
    (["--learner", "mwal,foo"], ["--learner", "'foo'"]),
    (["--solver", "dp"], ["--solver", "'dp'"]),
    (["--step-size", "huge"], ["--step-size"]),
    (["--iterations", "0"], ["--iterations", "positive"]),
    (["--demos", "1"], ["--demos"]),
    (["--mc-epsilon", "1.5"], ["--mc-epsilon"]),
    (["--demos-from", "carla"], ["--demos-from", "'carla'"]),
    (["--demos-from", "sumo", "--learner", "bc"], ["--learner", "bc"]),
    (["nosuchroad"], ["nosuchroad"]),
])
def test_bad_input_one_line_error_nothing_written(tmp_path, tiny_file, capsys, argv, needles):
    out = tmp_path / "run"
    items = [] if argv and not argv[0].startswith("-") else [str(tiny_file)]
    code, _, err = run(capsys, *items, *argv, "--out", str(out))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lanegame: error: "), err
    for needle in needles:
        assert needle in lines[0]
    assert not out.exists()


def test_multi_region_road_refused(tmp_path, capsys):
    p = tmp_path / "long.toml"
    p.write_text(LONG)
    code, _, err = run(capsys, str(p), "--out", str(tmp_path / "run"))
    assert code == 2 and "2 regions" in err and "long" in err
    assert not (tmp_path / "run").exists()


def test_out_is_existing_file(tmp_path, tiny_file, capsys):
    f = tmp_path / "taken"
    f.write_text("keep me")
    code, _, err = run(capsys, str(tiny_file), "--iterations", "2", "--demos", "5",
                       "--out", str(f))
    assert code == 2 and "--out" in err
    assert f.read_text() == "keep me"


def test_missing_adapter_is_a_user_error(tmp_path, tiny_file, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "lanegame.adapters.highway", None)  # not importable
    code, _, err = run(capsys, str(tiny_file), "--iterations", "2", "--demos", "5",
                       "--demos-from", "highway", "--out", str(tmp_path / "run"))
    assert code == 2 and "--demos-from: highway" in err


def test_adapter_demo_features_are_used(tmp_path, tiny_file, capsys, monkeypatch):
    import sys
    import types

    calls = {}

    def demo_features(road, policy, episodes, steps, seed, gamma):
        calls["args"] = (road.name, episodes, steps)
        return np.tile([0.0, 10.0, 5.0, 40.0], (episodes, 1))

    monkeypatch.setitem(sys.modules, "lanegame.adapters.sumo",
                        types.SimpleNamespace(demo_features=demo_features))
    out = tmp_path / "run"
    code, _, err = run(capsys, str(tiny_file), "--iterations", "2", "--demos", "6",
                       "--demo-steps", "50", "--demos-from", "sumo", "--no-figures",
                       "--out", str(out))
    assert code == 0, err
    assert calls["args"] == ("tiny", 6, 50)
    pol = Policy.load(out / "policies" / "tiny.npz")
    assert pol.meta["mu_E"] == [0.0, 10.0, 5.0, 40.0]


@pytest.fixture
def uniform_learner():
    """docs/development.md "Adding a learner", as written: one registration of a learner that
    plays every action with probability 1/3 and asks for the demonstrations' records (so the
    pipeline must record them for it); unregistered afterwards."""
    import math

    from lanegame.grid.space import uniform_policy
    from lanegame.learning import (
        FunctionLearner,
        LearnerResult,
        Trace,
        register,
        unregister,
    )

    seen = []

    def learn_uniform(model, demonstrations, config, rng):
        seen.append(demonstrations)
        policy = uniform_policy(model.lanes, model.rows, model.n_configs,
                                name=config.name("uniform"))
        return LearnerResult("uniform", policy, math.nan, Trace.empty(model.n_features))

    register(FunctionLearner("uniform", learn_uniform, solver="uniform", needs_records=True))
    try:
        yield seen
    finally:
        unregister("uniform")


def test_a_registered_learner_runs_through_basis(tmp_path, tiny_file, capsys, uniform_learner):
    from lanegame.learning import learner_names

    assert learner_names()[-1] == "uniform"
    out = tmp_path / "run"
    code, stdout, err = run(capsys, str(tiny_file), "--iterations", "3", "--demos", "10",
                            "--demo-steps", "200", "--learner", "uniform,lpal",
                            "--no-figures", "--out", str(out))
    assert code == 0, err
    table = pd.read_csv(out / "basis.csv")
    assert list(table.learner) == ["uniform", "lpal"]
    row = table.iloc[0]
    assert (row.solver, row.iterations, row.demos) == ("uniform", 0, 10)
    # the uniform policy is the random baseline (thesis 4.3.2): the same exact rates
    for key in ("off_paved", "collisions", "reward"):
        assert row[f"apprentice_{key}"] == pytest.approx(row[f"random_{key}"], abs=1e-12)
    # no policy beats the LP's max-min value v*; the random one is below the expert's
    assert row.game_value <= row.lpal_value + 1e-9
    assert row.apprentice_reward < row.expert_reward
    # it asked for records: the pipeline drove the grid's demonstrations with them
    (demos,) = uniform_learner
    assert demos.state_actions is not None and demos.state_actions.action.size == 10 * 200
    # its policy is the first learner's, downstream
    pol = Policy.load(out / "policies" / "tiny.npz")
    np.testing.assert_allclose(pol.table, 1.0 / 3.0, atol=1e-15)
    # refused where its records cannot come from (the capability, not the name)
    code, _, err = run(capsys, str(tiny_file), "--learner", "uniform", "--demos-from",
                       "highway", "--out", str(tmp_path / "hw"))
    assert code == 2 and "uniform: needs state-action records" in err
    assert not (tmp_path / "hw").exists()


def test_an_unregistered_learner_is_refused(tmp_path, tiny_file, capsys):
    code, _, err = run(capsys, str(tiny_file), "--learner", "uniform", "--out",
                       str(tmp_path / "run"))
    assert code == 2 and "'uniform': unknown learner" in err
