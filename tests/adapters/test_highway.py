"""highway-env backend: env checker, discretiser on hand-placed vehicles, collisions,
determinism, features named like the grid."""

import warnings

import numpy as np
import pytest

from lanegame.adapters.base import records_features
from lanegame.adapters.geometry import Geometry
from lanegame.grid import (
    RoadModel,
    car_space,
    expert_policy,
    feature_names,
    uniform_policy,
)
from lanegame.scenarios import load_road

pytestmark = [pytest.mark.highway,
              pytest.mark.filterwarnings("ignore::DeprecationWarning"),
              pytest.mark.filterwarnings("ignore::UserWarning")]

LEFT, STAY, RIGHT = 0, 1, 2

#: lanegame.adapters.highway, bound when the module's first test runs: the adapter imports
#: highway-env, and a plain install (no simulator extras) collects this module and deselects
#: its tests with -m "not highway"; a selected test without highway-env fails, never skips
hw = None


@pytest.fixture(autouse=True, scope="module")
def _highway_adapter():
    global hw
    from lanegame.adapters import highway

    hw = highway


@pytest.fixture(scope="module")
def empty_road():
    return load_road("R1").with_traffic(0.0, None)


def place(env, lane, row, phase=None):
    """Put a constant-speed car in grid ``lane`` at window ``row`` (D+1 = just passed)."""
    g = env.geometry
    phase = g.spawn_phase if phase is None else phase
    dx = g.window_offset + (env.depth - row + phase) * g.cell_length
    hw_lane = env.road.network.get_lane(("0", "1", lane))
    car = hw._ConstantCar(env.road, hw_lane.position(env.vehicle.position[0] + dx, 0.0), 0.0,
                          g.traffic_speed)
    car.check_collisions = False
    env.road.vehicles.append(car)
    return car


def fresh(road, lane, options=None):
    env = hw.make_env(road, options)
    env.reset(seed=0, options={"start_lane": lane})
    return env


def test_check_env():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    env = gym.make(hw.ENV_ID, road="R3")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    obs, r, _, _, info = env.step(STAY)
    assert tuple(info["features"]) == feature_names(5)
    assert {"lane", "paved", "crashed", "features"} <= set(info)
    assert r == pytest.approx(sum(info["features"].values()))


def test_discretiser_cell_boundary(empty_road):
    env = fresh(empty_road, 2)
    g = env.geometry
    # exactly on the boundary between rows 4 and 5 -> the farther cell (row 4)
    place(env, 0, 5, phase=0.999)  # just inside row 5's far edge -> row 5
    place(env, 1, 4, phase=0.0)    # exactly on the row 4/5 boundary -> the farther cell, 4
    place(env, 3, 5, phase=0.0)    # exactly on the window's near edge -> row 5
    place(env, 4, 1, phase=1.0)    # exactly on the window's far edge -> outside
    assert env.grid_observation().cars.tolist() == [5, 4, 0, 5, 0]
    assert g.cell_length == pytest.approx(20.0)


def test_discretiser_two_cars_one_lane(empty_road):
    env = fresh(empty_road, 2)
    place(env, 1, 2)
    place(env, 1, 4)
    assert env.grid_observation().cars.tolist() == [0, 4, 0, 0, 0]


def test_car_in_lane_changed_into(empty_road):
    # row D in the target lane: a collision in this step, as on the grid
    env = fresh(empty_road, 2)
    place(env, 1, 5)
    _, _, term, _, info = env.step(LEFT)
    assert info["crashed"] and term and info["features"]["no_collision"] == -1.0
    # row D-1 in the target lane: safe now, a collision next step if the ego stays
    env = fresh(empty_road, 2)
    place(env, 1, 4)
    _, _, _, _, info = env.step(LEFT)
    assert not info["crashed"] and info["lane"] == 1
    _, _, _, _, info = env.step(STAY)
    assert info["crashed"]
    # a car that has just left the window (was row D a step ago): no collision
    env = fresh(empty_road, 2)
    place(env, 1, 6)
    _, _, _, _, info = env.step(LEFT)
    assert not info["crashed"]


def test_dodge_and_return(empty_road):
    env = fresh(empty_road, 2)
    place(env, 2, 5)
    _, _, _, _, info = env.step(RIGHT)  # dodge the impending car
    assert not info["crashed"] and info["lane"] == 3
    _, _, _, _, info = env.step(LEFT)  # come straight back behind it
    assert not info["crashed"] and info["lane"] == 2


@pytest.mark.parametrize("lane,action,expected", [(0, LEFT, 0), (4, RIGHT, 4), (0, RIGHT, 1),
                                                  (4, LEFT, 3)])
def test_edge_lanes(empty_road, lane, action, expected):
    env = fresh(empty_road, lane)
    _, _, _, _, info = env.step(action)
    env.step(STAY)
    assert info["lane"] == expected
    assert env.grid_observation().lane == expected
    assert round(env.vehicle.position[1] / env.geometry.lane_width) == expected


def test_terrain_rows_and_paved():
    road = load_road("R3").with_traffic(0.0, None)
    env = fresh(road, 0)
    rows, paved = [], []
    for _ in range(7):
        _, _, _, _, info = env.step(STAY)
        rows.append(info["row"])
        paved.append(info["paved"])
    assert rows == [0, 1, 2, 3, 4, 0, 1]
    assert not any(paved)  # lane 1 of R3 is unpaved
    _, _, _, _, info = env.step(RIGHT)
    assert info["paved"] and info["features"]["lane_2"] == 0.5


def test_collisions_counted_and_steps_spent():
    road = load_road("R1")
    pol = uniform_policy(5, 5, car_space(5, 5).size)
    rec = hw.drive_records(road, pol, 400, seed=2)
    assert rec.collision.shape == (400, 1)
    n = int(rec.collision.sum())
    # the random policy collides about 0.1 per step on the grid: many restarts happened
    assert 15 <= n <= 80
    rates = RoadModel.from_road(road).long_run_rates(pol)
    assert abs(rec.collision.mean() - rates["collisions"]) < 0.06


def test_rows_stay_aligned_over_lane_changes_and_crashes():
    # the random policy changes lanes 2/3 of the time and crashes ~0.1 per step; the ego still
    # crosses exactly one terrain row per decision (restarts continue at the next row)
    road = load_road("road6")
    pol = uniform_policy(5, 5, car_space(5, 5).size)
    rec = hw.drive_records(road, pol, 300, seed=8)
    assert rec.collision.sum() > 5
    np.testing.assert_array_equal(rec.row[:, 0], np.arange(300) % road.rows)
    np.testing.assert_array_equal(rec.terrain[:, 0],
                                  road.terrain[rec.row[:, 0], rec.lane[:, 0]].astype(np.float32))


def test_determinism_and_expert_safe():
    road = load_road("R3")
    ex = expert_policy(road.terrain, road.region_length)
    r1 = hw.drive_records(road, ex, 150, seed=4)
    r2 = hw.drive_records(road, ex, 150, seed=4)
    for f in r1.__dataclass_fields__:
        assert np.array_equal(getattr(r1, f), getattr(r2, f)), f
    r3 = hw.drive_records(road, ex, 150, seed=5)
    assert not np.array_equal(r1.config, r3.config)
    # the grid expert never collides on R3; the transferred one should not either
    assert r1.collision.sum() == 0
    assert np.mean(r1.terrain <= 0) < 0.2


def test_demo_features_shape_and_names():
    road = load_road("R1")
    ex = expert_policy(road.terrain, road.region_length)
    mu = hw.demo_features(road, ex, episodes=2, steps=60, seed=0)
    assert mu.shape == (2, len(feature_names(5)))
    # all paved and no collisions: terrain features sum to 0.5 * sum gamma^t, as does the last
    total = 0.5 * (1 - 0.99**60) / (1 - 0.99)
    np.testing.assert_allclose(mu[:, :5].sum(axis=1), total, rtol=1e-9)
    np.testing.assert_allclose(mu[:, 5], total, rtol=1e-9)


def test_mobil_option_runs_and_resolves_conflicts():
    road = load_road("R1")
    opts = hw.HighwayOptions(mobil=True, geometry=Geometry())
    pol = uniform_policy(5, 5, car_space(5, 5).size)
    rec = hw.drive_records(road, pol, 60, seed=1, options=opts)
    assert (rec.config >= 0).all() and (rec.config < car_space(5, 5).size).all()
    assert records_features(rec, road.terrain).shape == (1, 6)


def test_drive_frames_headless(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from lanegame.evaluation.files import write_frames

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    road = load_road("R3")
    ex = expert_policy(road.terrain, road.region_length)
    frames = hw.drive_frames(road, ex, 6, seed=0, frames=2)
    assert [t for t, _ in frames] == [0, 5]
    assert all(img.ndim == 3 and img.shape[-1] == 3 for _, img in frames)
    paths = write_frames(tmp_path / "frames", frames)
    assert [p.name for p in paths] == ["frame_00000.png", "frame_00005.png"]
    img = plt.imread(paths[-1])[..., :3]
    # unpaved lanes of R3 are drawn brown (red > green), paved ones green
    brown = (img[..., 0] > img[..., 1] + 0.05).mean()
    green = (img[..., 1] > img[..., 0] + 0.05).mean()
    assert brown > 0.1 and green > 0.05


def test_drive_many_matches_serial():
    road = load_road("R3")
    ex = expert_policy(road.terrain, road.region_length)
    par = hw.drive_many(road, ex, 40, seeds=[3, 4], workers=2)
    ser = [hw.drive_records(road, ex, 40, seed=s) for s in (3, 4)]
    for a, b in zip(par, ser, strict=True):
        assert np.array_equal(a.config, b.config) and np.array_equal(a.lane, b.lane)


def test_observed_arrivals_contract():
    # every step spawns when p = 1 (constant traffic keeps every entry spot free): one car
    # per step, seen in the step it enters; p = 0: nothing. A short episode limit is lifted so
    # the observation runs through all steps
    short = hw.HighwayOptions(max_episode_steps=50)
    arrived, lanes = hw.observed_arrivals(load_road("R1").with_traffic(1.0, None), 120, 3,
                                          short)
    assert arrived.shape == (120,) and arrived.dtype == bool and arrived.all()
    assert lanes.shape == (120,) and lanes.dtype == np.int64
    assert lanes.min() >= 0 and lanes.max() < 5 and len(set(lanes.tolist())) == 5
    arrived, lanes = hw.observed_arrivals(load_road("R1").with_traffic(0.0, None), 60, 3)
    assert not arrived.any() and lanes.size == 0
    a1, l1 = hw.observed_arrivals("R1", 150, 7)
    a2, l2 = hw.observed_arrivals("R1", 150, 7)
    a3, _ = hw.observed_arrivals("R1", 150, 8)
    assert np.array_equal(a1, a2) and np.array_equal(l1, l2) and not np.array_equal(a1, a3)
    assert l1.size == a1.sum()  # at most one arrival per step with constant traffic
    # MOBIL cars may change lanes inside the window: still counted once, at entry
    a, ln = hw.observed_arrivals("R1", 100, 1, hw.HighwayOptions(mobil=True))
    assert ln.size == a.sum() and 0 < a.sum() < 100


def test_calibration_recovers_spawn_probability_and_lane_weights():
    from scipy import stats

    from lanegame.pipeline.calibrate import CalibrateConfig, calibrate

    w = np.array([0.0, 1.0, 2.0, 3.0, 4.0]) / 10.0  # lane 1 empty; a mirror would show
    road = load_road("R1").with_traffic(0.3, w)
    res = calibrate([road], CalibrateConfig("highway", (road.name,), steps=2000, seed=0),
                    progress=False)
    lo, hi = res.spawn_ci95
    assert lo <= 0.3 <= hi and hi - lo < 0.05
    assert res.configured_spawn_probability == 0.3
    counts = np.array(res.lane_counts)
    assert counts.sum() == res.arrivals > 450 and counts[0] == 0
    # the lane counts follow w (goodness of fit over the lanes with weight)
    fit = stats.chisquare(counts[1:], counts.sum() * w[1:])
    assert fit.pvalue > 1e-3
    np.testing.assert_allclose(res.lane_weights, w, atol=0.05)
    assert np.all(np.diff(res.lane_weights) > 0)


def test_calibrate_cli_highway(tmp_path):
    import json

    from lanegame.cli import main

    out = tmp_path / "cal"
    assert main(["calibrate", "--backend", "highway", "R1", "--steps", "500", "--seed", "0",
                 "--out", str(out)]) == 0
    res = json.loads((out / "calibration.json").read_text())
    assert res["backend"] == "highway" and res["steps"] == 500
    lo, hi = res["spawn_ci95"]
    assert lo <= 0.5 <= hi
    assert (out / "manifest.json").exists()
    # a second run refuses to overwrite
    assert main(["calibrate", "--backend", "highway", "R1", "--steps", "10",
                 "--out", str(out)]) == 2


def test_policy_that_misses_car_configurations_is_refused():
    """The same policy check as SUMO's: a table with too few car configurations is a one-line
    UserError before any environment is made (it used to reach the drive loop)."""
    from lanegame.errors import UserError
    from lanegame.grid import Policy

    road = load_road("R2")
    C = car_space(road.lanes, road.region_length).size
    short = Policy(np.full((C - 1, road.lanes, road.rows, 3), 1 / 3), "short", {})
    for call in (lambda: hw.drive_records(road, short, 10, 0),
                 lambda: hw.demo_features(road, short, 2, 10, 0),
                 lambda: hw.drive_many(road, short, 10, [0, 1], 2)):
        with pytest.raises(UserError, match=r"policy 'short': table .* does not fit road 'R2'"):
            call()
