"""lanegame/GridRoad-v0: gymnasium's checker, the same episodes as the batched simulator for the
same seed, the observation's flat index, rewards, episode ends and rendering."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lanegame
from lanegame.envs import GRID_ROAD_ID
from lanegame.envs.grid_road import GridRoadEnv, state_index
from lanegame.grid import (
    RoadModel,
    car_space,
    expert_policy,
    feature_names,
    mix_policies,
    simulate_road,
    uniform_policy,
)
from lanegame.scenarios import Road, load_road


def test_check_env_passes_without_warnings():
    # made by gymnasium.make, so the checker also finds the spec it tests render modes with
    for kwargs in ({"road": "road6", "render_mode": "rgb_array"},
                   {"road": "R3", "render_mode": "rgb_array", "reward_weights": [1] * 6},
                   {"road": "R1", "terminate_on_collision": True, "max_episode_steps": 5}):
        env = gym.make(GRID_ROAD_ID, **kwargs).unwrapped
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env)
        assert [str(w.message) for w in caught] == []


def noisy_expert(road):
    """The expert mixed with the random policy, so that every step's action draw matters."""
    expert = expert_policy(road.terrain, road.region_length)
    rand = uniform_policy(road.lanes, road.rows, expert.table.shape[0])
    return mix_policies([expert, rand], np.array([0.6, 0.4]), road.rows, "noisy-expert")


def draw_action(policy, space, obs, u: float) -> int:
    """The simulator's action draw (one uniform against the policy's cumulative row)."""
    config = int(space.index(obs[3:]))
    lane, row = int(obs[0]), int(obs[1]) * space.depth + int(obs[2])
    p = policy.table[config, lane, row % policy.period]
    return int(u >= p[0]) + int(u >= p[0] + p[1])


@pytest.mark.parametrize("road_name", ["road6", "R7"])
def test_same_seed_same_episode_as_simulate(road_name):
    road = load_road(road_name)
    if road_name == "R7":  # uneven spawn lanes and a sparser road exercise the lane draw
        road = road.with_traffic(0.7, [0.4, 0.3, 0.1, 0.1, 0.1])
    policy = noisy_expert(road)
    T, seed = 400, 1234
    drive = simulate_road(road, policy, 1, T, np.random.default_rng(seed), record=True)
    rec = drive.records
    env = gym.make(GRID_ROAD_ID, road=road, max_episode_steps=T)
    space = car_space(road.lanes, road.region_length)
    obs, _ = env.reset(seed=seed)
    rng = env.unwrapped.np_random  # the agent draws from the env's generator, as simulate does
    names = feature_names(road.lanes)
    mu = np.zeros(road.lanes + 1)
    g = 1.0
    for t in range(T):
        assert obs[0] == rec.prev_lane[t, 0]
        assert int(space.index(obs[3:])) == rec.config[t, 0]
        assert obs[1] * road.region_length + obs[2] == rec.row[t, 0]
        action = draw_action(policy, space, obs, rng.random())
        assert action == rec.action[t, 0]
        obs, reward, terminated, truncated, info = env.step(action)
        assert info["lane"] == rec.lane[t, 0] and info["collision"] == rec.collision[t, 0]
        assert info["terrain"] == pytest.approx(float(rec.terrain[t, 0]))
        phi = np.array([info["features"][n] for n in names])
        assert reward == pytest.approx(phi.sum())
        mu += g * phi
        g *= drive.gamma
        assert not terminated and truncated == (t == T - 1)
    np.testing.assert_allclose(mu, drive.features[0], rtol=1e-12, atol=1e-12)
    assert rec.collision.any()  # the test saw collisions that did not end the episode


def test_observation_space_and_flat_index_match_the_road_model():
    road = load_road("road6")
    env = GridRoadEnv(road)
    L, D, N = road.lanes, road.region_length, road.rows
    space = env.observation_space
    assert isinstance(space, gym.spaces.MultiDiscrete)
    assert list(space.nvec) == [L, N // D, D] + [D + 1] * L
    model = RoadModel.from_road(road)
    assert env.n_states == model.n_states == 5 * 15 * 1546
    obs, _ = env.reset(seed=3)
    seen = set()
    for _ in range(300):
        s = int(env.state_index(obs))
        # unravel with the model's layout V[config, lane, row]
        c, lane, row = np.unravel_index(s, model.shape)
        assert (lane, row // D, row % D) == tuple(obs[:3])
        np.testing.assert_array_equal(model.space.configs[c], obs[3:])
        seen.add(s)
        obs, *_ = env.step(env.action_space.sample())
    assert len(seen) > 100
    batch = np.stack([env.reset(seed=k)[0] for k in range(4)])
    assert state_index(batch, L, D, N).shape == (4,)


def test_reward_weights_by_name_and_by_vector():
    names = feature_names(5)
    by_name = GridRoadEnv("road6", reward_weights={"no_collision": 2.0, "lane_3": 1.0})
    by_vec = GridRoadEnv("road6", reward_weights=[0, 0, 1.0, 0, 0, 2.0])
    for env in (by_name, by_vec):
        env.reset(seed=5)
        env.action_space.seed(5)
        for _ in range(50):
            _o, r, _te, _tr, info = env.step(env.action_space.sample())
            f = info["features"]
            assert list(f) == list(names)
            assert r == pytest.approx(2.0 * f["no_collision"] + f["lane_3"])
    with pytest.raises(ValueError, match=r"unknown feature\(s\) speed"):
        GridRoadEnv("road6", reward_weights={"speed": 1.0})
    with pytest.raises(ValueError, match="expected 6 weights"):
        GridRoadEnv("road6", reward_weights=[1.0, 2.0])


def test_road_as_name_file_or_road(tmp_path):
    road = load_road("R3")
    path = tmp_path / "mine.toml"
    path.write_text('name = "mine"\nlanes = 3\nregion_length = 2\nspawn_probability = 0.5\n'
                    'terrain = """\n.#.\n..#\n"""\n')
    assert GridRoadEnv("R3").road == road == GridRoadEnv(road).road
    mine = gym.make(GRID_ROAD_ID, road=str(path))
    assert mine.unwrapped.road.name == "mine"
    assert list(mine.observation_space.nvec) == [3, 1, 2, 3, 3, 3]
    check_env(mine.unwrapped)
    with pytest.raises(lanegame.errors.UserError, match="unknown road"):
        GridRoadEnv("no-such-road")


def test_truncation_and_optional_termination():
    env = gym.make(GRID_ROAD_ID, road="R1", max_episode_steps=7)
    env.reset(seed=0)
    ends = [env.step(1)[2:4] for _ in range(7)]
    assert ends[-1] == (False, True) and all(e == (False, False) for e in ends[:-1])
    assert gym.make(GRID_ROAD_ID).spec.max_episode_steps == 1000
    # dense traffic, staying put: collisions come, and end the episode only when asked to
    road = load_road("R1").with_traffic(1.0)
    goes_on = GridRoadEnv(road, max_episode_steps=200)
    stops = GridRoadEnv(road, terminate_on_collision=True)
    for env, stop in ((goes_on, False), (stops, True)):
        env.reset(seed=1)
        collisions = steps = 0
        for _t in range(200):
            steps += 1
            _o, _r, terminated, truncated, info = env.step(1)
            collisions += info["collision"]
            assert terminated == (info["collision"] and stop)
            if terminated:
                break
        assert collisions >= 1
        assert (collisions == 1) == stop
        assert truncated == (not stop) and (steps == 200) == (not stop)


def test_reset_options_and_errors():
    env = GridRoadEnv("road6")
    obs, _ = env.reset(seed=0, options={"start_lane": 4, "start_row": 7})
    assert (obs[0], obs[1], obs[2]) == (4, 1, 2)
    with pytest.raises(ValueError, match="start_lane 9 outside 0..4"):
        env.reset(options={"start_lane": 9})
    with pytest.raises(ValueError, match="unknown key"):
        env.reset(options={"lane": 1})
    with pytest.raises(RuntimeError, match="reset"):
        GridRoadEnv("R1").step(1)


def test_rgb_frame_draws_terrain_cars_and_agent():
    road = Road("half", np.array([[0.5, -1.0]] * 2), 2, 1.0, source="test")
    env = GridRoadEnv(road, render_mode="rgb_array")
    obs, _ = env.reset(seed=0, options={"start_lane": 0})
    frame = env.render()
    assert frame.shape == (2 * 32, 2 * 32, 3) and frame.dtype == np.uint8
    colours = {tuple(c) for c in frame.reshape(-1, 3)}
    assert (30, 90, 210) in colours  # the agent
    assert (200, 30, 30) in colours  # the car that spawned (p = 1)
    paved, unpaved = tuple(frame[16, 16 - 12]), tuple(frame[16, 32 + 2])
    assert paved[0] > unpaved[0] + 50  # paved light, unpaved dark brown
    assert GridRoadEnv("R1").render() is None  # no render_mode
