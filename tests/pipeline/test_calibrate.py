"""``lanegame calibrate``: the MLE and its Wilson intervals against known answers, the command's
output and its errors."""

from __future__ import annotations

import importlib
import json
import types

import numpy as np
import pytest

from lanegame import cli
from lanegame.errors import SettingError, UserError
from lanegame.pipeline import calibrate as C


@pytest.fixture(autouse=True)
def only_calibrate_command(monkeypatch):
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.calibrate",))


@pytest.mark.parametrize("k,n,lo,hi", [
    # Wilson score intervals, z = 1.96 (e.g. Brown, Cai & DasGupta 2001; R binom.confint)
    (0, 10, 0.0, 0.2775328),
    (5, 10, 0.2365931, 0.7634069),
    (10, 10, 0.7224672, 1.0),
])
def test_wilson_known_values(k, n, lo, hi):
    got = C.wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=1e-6)


@pytest.mark.parametrize("k,n", [(81, 263), (3, 40), (199, 200)])
def test_wilson_endpoints_solve_the_score_equation(k, n):
    # the Wilson interval is {p : (k/n - p)^2 <= z^2 p (1 - p) / n}; its ends are the roots
    z = C.Z95
    for p in C.wilson_interval(k, n):
        assert (k / n - p) ** 2 == pytest.approx(z * z * p * (1 - p) / n, rel=1e-9, abs=1e-15)


def test_wilson_covers_at_nominal_rate():
    # exact coverage of the Wilson interval for p = 0.3, n = 200 (sum of binomial masses)
    from scipy.stats import binom

    n, p = 200, 0.3
    cover = sum(binom.pmf(k, n, p) for k in range(n + 1)
                if C.wilson_interval(k, n)[0] <= p <= C.wilson_interval(k, n)[1])
    assert 0.93 < cover < 0.97


def test_estimate_is_the_mle():
    arrived = np.array([1, 0, 1, 1, 0, 0, 0, 1, 0, 1], dtype=bool)
    lanes = np.array([0, 2, 2, 1, 2])
    est = C.estimate(arrived, lanes, 3)
    assert est["spawn_probability"] == 0.5
    assert est["lane_weights"] == pytest.approx([0.2, 0.2, 0.6])
    assert est["lane_counts"] == [1, 1, 3] and est["arrivals"] == 5
    # the MLE maximises the Bernoulli log-likelihood
    ps = np.linspace(0.01, 0.99, 99)
    ll = 5 * np.log(ps) + 5 * np.log(1 - ps)
    assert ps[np.argmax(ll)] == pytest.approx(est["spawn_probability"])
    assert est["spawn_ci95"] == pytest.approx(C.wilson_interval(5, 10))
    assert est["lane_weights_ci95"][2] == pytest.approx(C.wilson_interval(3, 5))


def test_estimate_recovers_grid_traffic():
    # arrivals drawn from the grid's own process: the intervals cover the truth
    rng = np.random.default_rng(0)
    p, w = 0.35, np.array([0.5, 0.3, 0.2])
    arrived = rng.random(3000) < p
    lanes = rng.choice(3, size=int(arrived.sum()), p=w)
    est = C.estimate(arrived, lanes, 3)
    assert est["spawn_ci95"][0] <= p <= est["spawn_ci95"][1]
    for wl, (lo, hi) in zip(w, est["lane_weights_ci95"], strict=True):
        assert lo <= wl <= hi


def _fake_backend(monkeypatch, p=0.4):
    def observed_arrivals(road, steps, seed, options=None):
        rng = np.random.default_rng(seed)
        arrived = rng.random(steps) < p
        return arrived, rng.integers(0, road.lanes, size=int(arrived.sum()))

    real = importlib.import_module
    fake = types.SimpleNamespace(observed_arrivals=observed_arrivals,
                                 traffic_options=lambda traffic, base=None: None)
    monkeypatch.setattr(importlib, "import_module", lambda name: fake
                        if name == "lanegame.adapters.highway" else real(name))


def test_command_writes_calibration_json(tmp_path, capsys, monkeypatch):
    _fake_backend(monkeypatch)
    out = tmp_path / "cal"
    assert cli.main(["calibrate", "--backend", "highway", "R1", "--steps", "500", "--seed", "3",
                     "--out", str(out)]) == 0
    data = json.loads((out / "calibration.json").read_text())
    for key in ("backend", "road", "steps", "spawn_probability", "spawn_ci95", "lane_weights",
                "lane_weights_ci95"):
        assert key in data
    assert data["backend"] == "highway" and data["road"] == "R1" and data["steps"] == 500
    assert len(data["lane_weights"]) == 5 and sum(data["lane_weights"]) == pytest.approx(1)
    assert data["spawn_ci95"][0] <= 0.4 <= data["spawn_ci95"][1]
    assert (out / "manifest.json").exists()
    text = capsys.readouterr().out
    assert "spawn p" in text and "lane 5 weight" in text
    # nothing is overwritten
    assert cli.main(["calibrate", "--backend", "highway", "R1", "--out", str(out)]) == 2
    assert "holds a previous run" in capsys.readouterr().err


def test_missing_observer_is_a_user_error(tmp_path, capsys, monkeypatch):
    real = importlib.import_module
    monkeypatch.setattr(importlib, "import_module", lambda name: types.SimpleNamespace()
                        if name == "lanegame.adapters.highway" else real(name))
    code = cli.main(["calibrate", "--backend", "highway", "R1", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "observed_arrivals" in err[0]
    assert not (tmp_path / "x").exists()


def test_bad_options(tmp_path, capsys, monkeypatch):
    _fake_backend(monkeypatch)
    assert cli.main(["calibrate", "--backend", "highway", "R1", "--steps", "0", "--out",
                     str(tmp_path / "a")]) == 2
    assert "--steps" in capsys.readouterr().err
    assert cli.main(["calibrate", "--backend", "carla", "R1", "--out",
                     str(tmp_path / "b")]) == 2
    assert "carla" in capsys.readouterr().err
    road3 = tmp_path / "three.toml"
    road3.write_text('name = "three"\nlanes = 3\nregion_length = 2\nspawn_probability = 0.5\n'
                     'terrain = """\n...\n...\n"""\n')
    assert cli.main(["calibrate", "--backend", "highway", "R1", str(road3), "--out",
                     str(tmp_path / "c")]) == 2
    assert "different lane counts" in capsys.readouterr().err


def test_calibrate_writes_nothing_and_the_result_round_trips(tmp_path, monkeypatch):
    from lanegame.evaluation.basis_runs import (
        load_calibration,
        load_calibration_result,
        write_calibration,
    )
    from lanegame.scenarios import load_road

    _fake_backend(monkeypatch, p=0.2)
    monkeypatch.chdir(tmp_path)
    config = C.CalibrateConfig("highway", ("R1", "R2"), steps=300, episodes=2, seed=1)
    res = C.calibrate([load_road("R1"), load_road("R2")], config, progress=False)
    assert list(tmp_path.iterdir()) == []  # computing wrote nothing
    assert res.roads == ("R1", "R2") and res.observed_steps == 1200 and res.config == config
    assert res.spawn_probability == res.arrival_steps / 1200
    path = write_calibration(res, tmp_path / "cal" / "calibration.json", 0.0)
    data = json.loads(path.read_text())
    assert list(data) == ["backend", "road", "roads", "spawn_probability", "spawn_ci95",
                          "lane_weights", "lane_weights_ci95", "arrival_steps", "arrivals",
                          "lane_counts", "steps", "episodes", "observed_steps", "seed",
                          "traffic", "method", "configured"]
    assert data["roads"] == ["R1", "R2"] and data["configured"]["spawn_probability"] == 0.5
    assert load_calibration_result(path) == res
    # the value evaluate takes: read from the file, or of the result in memory
    assert load_calibration(path) == res.calibration(str(path))


def test_calibrate_names_the_setting():
    from lanegame.scenarios import load_road

    with pytest.raises(SettingError) as exc:
        C.calibrate([load_road("R1")], C.CalibrateConfig("highway", ("R1",), episodes=0))
    assert (exc.value.setting, exc.value.problem) == ("episodes", "0: must be at least 1")
    with pytest.raises(SettingError) as exc:
        C.arrivals_observer("carla")
    assert exc.value.setting == "backend" and "'carla'" in exc.value.problem
    with pytest.raises(SettingError, match="^steps: no steps observed"):
        C.estimate(np.zeros(0, dtype=bool), np.zeros(0), 3)


@pytest.mark.sumo
def test_command_on_sumo(tmp_path, capsys):
    out = tmp_path / "sumo"
    assert cli.main(["calibrate", "--backend", "sumo", "R2", "--steps", "300", "--out",
                     str(out)]) == 0
    data = json.loads((out / "calibration.json").read_text())
    assert data["backend"] == "sumo"
    assert data["spawn_ci95"][0] <= 0.5 <= data["spawn_ci95"][1]


def test_calibrated_road_checks_the_lane_count(tmp_path):
    from lanegame.evaluation.basis_runs import load_calibration
    from lanegame.scenarios import load_road

    path = tmp_path / "calibration.json"
    path.write_text(json.dumps({"spawn_probability": 0.3, "lane_weights": [1, 1, 2, 0, 0]}))
    road = C.calibrated_road(load_road("R1"), load_calibration(path))
    assert road.spawn_probability == 0.3
    np.testing.assert_allclose(road.lane_weights, [0.25, 0.25, 0.5, 0, 0])
    path.write_text(json.dumps({"spawn_probability": 0.3, "lane_weights": [1, 1, 2]}))
    with pytest.raises(UserError, match=r"calibration.json: lane_weights: 3 weights for road R1 "
                                        r"with 5 lanes"):
        C.calibrated_road(load_road("R1"), load_calibration(path))
    with pytest.raises(UserError, match=r"none.json: no such file"):
        load_calibration(tmp_path / "none.json")
