"""``lanegame demo``: the per-lane table, Monte Carlo beside exact values, --out files, and
one-line errors (exit 2, nothing written)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from lanegame import cli
from lanegame.grid.model import RoadModel
from lanegame.grid.simulator import expert_policy
from lanegame.pipeline import demo
from lanegame.scenarios import load_road

ROAD_FILE = 'name = "mine"\nlanes = 3\nregion_length = 2\nspawn_probability = 0.5\n' \
            'terrain = """\n#..\n.#.\n"""\n'


@pytest.fixture(autouse=True)
def only_demo_command(monkeypatch):
    """The parser with this command alone: other commands under construction cannot break it."""
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.demo",))


def run(capsys, *argv):
    code = cli.main(["demo", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_prints_the_per_lane_table(capsys):
    code, out, err = run(capsys, "R3", "--episodes", "20", "--steps", "30")
    assert code == 0, err
    lines = out.splitlines()
    assert "road R3" in lines[0] and "policy expert" in lines[0] and "20 episodes" in lines[0]
    body = [line.split()[0] for line in lines[2:9]]
    assert body == ["lane_1", "lane_2", "lane_3", "lane_4", "lane_5", "total", "no_collision"]
    assert "±" in lines[2] and "exact" in lines[1]
    assert "gamma^T = 0.74" in out  # 0.99^30: the truncation is pointed out


def test_csv_matches_the_exact_model_and_the_simulation(capsys, tmp_path):
    out_dir = tmp_path / "run"
    code, out, _ = run(capsys, "R3", "--episodes", "200", "--steps", "50", "--seed", "3",
                       "--out", str(out_dir))
    assert code == 0
    frame = pd.read_csv(out_dir / "demo.csv")
    assert list(frame["row"]) == [f"lane_{j}" for j in range(1, 6)] + ["total", "no_collision"]
    road = load_road("R3")
    model = RoadModel.from_road(road)
    pol = expert_policy(road.terrain, 5)
    fh = model.finite_horizon(pol, 50)
    lanes = frame.iloc[:5]
    np.testing.assert_allclose(lanes["feature_exact"], fh["features"][:5], rtol=1e-9)
    np.testing.assert_allclose(frame["feature_exact"].iloc[6], fh["features"][5], rtol=1e-9)
    np.testing.assert_allclose(lanes["share_exact"], fh["lane_share"], rtol=1e-9)
    np.testing.assert_allclose(lanes["off_paved_exact"], fh["lane_off_paved"], rtol=1e-9)
    np.testing.assert_allclose(frame["feature_exact_inf"].iloc[:5],
                               model.feature_expectations(pol)[:5], rtol=1e-9)
    tot = frame.iloc[5]
    assert tot["share_mc"] == pytest.approx(1.0) and tot["share_exact"] == pytest.approx(1.0)
    assert tot["off_paved_exact"] == pytest.approx(fh["off_paved"])
    assert tot["collisions_mc"] == 0.0 and tot["collisions_exact"] == 0.0  # the expert
    # Monte Carlo and exact agree within a generous 5 half-widths (no flaky 95% claim here)
    for key in ("share", "off_paved", "feature"):
        mc, hw, ex = lanes[f"{key}_mc"], lanes[f"{key}_ci95"], lanes[f"{key}_exact"]
        assert (np.abs(mc - ex) <= 5 * hw + 1e-9).all(), key
    manifest = json.loads((out_dir / "manifest.json").read_text())
    assert manifest["command"] == "demo" and manifest["seed"] == 3
    assert manifest["config"]["policy"] == "expert" and manifest["config"]["steps"] == 50
    assert "wrote" in out


def test_random_policy_collides_and_runs_are_reproducible(capsys, tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for d, seed in ((a, "1"), (b, "1"), (c, "2")):
        code, _, _ = run(capsys, "R1", "--policy", "random", "--episodes", "50", "--steps",
                         "40", "--seed", seed, "--out", str(d))
        assert code == 0
    fa, fb, fc = (pd.read_csv(d / "demo.csv") for d in (a, b, c))
    pd.testing.assert_frame_equal(fa, fb)
    assert not np.allclose(fa["feature_mc"], fc["feature_mc"])
    tot = fa.iloc[5]
    assert tot["collisions_mc"] > 0
    assert tot["collisions_exact"] == pytest.approx(
        RoadModel.from_road(load_road("R1")).finite_horizon(
            demo.make_policy(load_road("R1"), "random"), 40)["collisions"])


def test_chunked_simulation_gives_one_row_per_episode(monkeypatch):
    monkeypatch.setattr(demo, "_CHUNK_CELLS", 70)  # chunks of 3 episodes of 20 steps
    road = load_road("R2")
    pol = demo.make_policy(road, "expert")
    stats = demo.simulate_stats(road, pol, 10, 20, np.random.default_rng(0), progress=False)
    assert stats["share"].shape == (10, 5) and stats["features"].shape == (10, 6)
    np.testing.assert_allclose(stats["share"].sum(axis=1), 1.0)


def test_road_file(capsys, tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(ROAD_FILE)
    code, out, _ = run(capsys, str(path), "--episodes", "5", "--steps", "4")
    assert code == 0
    assert [line.split()[0] for line in out.splitlines()[2:7]] == [
        "lane_1", "lane_2", "lane_3", "total", "no_collision"]


def test_help_explains_the_horizon(capsys):
    assert cli.main(["demo", "--help"]) == 0
    out = capsys.readouterr().out
    assert "gamma^T" in out and "T = 100" in out and "--episodes" in out


@pytest.mark.parametrize("argv,needles", [
    (["nowhere"], ["nowhere", "unknown road"]),
    (["R1", "--episodes", "1"], ["--episodes", "at least 2"]),
    (["R1", "--steps", "0"], ["--steps", "at least 1"]),
])
def test_bad_input_is_one_line(capsys, argv, needles, one_line_error):
    code, out, err = run(capsys, *argv)
    one_line_error(code, err, *needles)
    assert "Traceback" not in err and out == ""


def test_bad_road_file_and_existing_out_file(capsys, tmp_path, one_line_error):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nlanes = [\n')
    code, _, err = run(capsys, str(bad), "--episodes", "5", "--steps", "4")
    one_line_error(code, err, str(bad))
    target = tmp_path / "taken"
    target.write_text("mine")
    code, _, err = run(capsys, "R1", "--episodes", "5", "--steps", "4", "--out", str(target))
    one_line_error(code, err, str(target), "--out", "existing file")
    assert target.read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "taken"]


def test_demo_computes_then_the_writer_writes_and_loads_it_back(tmp_path, monkeypatch):
    from lanegame.evaluation.basis_runs import load_demo_result, write_demo

    monkeypatch.chdir(tmp_path)
    config = demo.check_config(demo.DemoConfig("R2", episodes=4, steps=25, seed=5))
    result = demo.demo(load_road("R2"), config, progress=False)
    assert list(tmp_path.iterdir()) == []  # computing wrote nothing
    assert result.stats["features"].shape == (4, 6) and result.gamma_T == 0.99 ** 25
    write_demo(result, tmp_path / "run", 0.0)
    back = load_demo_result(tmp_path / "run")
    assert back.config == config and back.road == result.road and back.stats is None
    pd.testing.assert_frame_equal(back.table, result.table, check_exact=False, rtol=1e-15)
