"""The native vectorised GridRoad-v0: built by make_vec's vector_entry_point, the simulator's N
episodes draw for draw, gymnasium's autoreset modes, and SyncVectorEnv's info layout."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import lanegame  # noqa: F401  (registers the ids)
from lanegame.envs import GRID_ROAD_ID
from lanegame.envs.vector import GridRoadVectorEnv
from lanegame.grid import car_space, expert_policy, mix_policies, simulate_road, uniform_policy
from lanegame.scenarios import load_road


def make(n, **kw):
    return gym.make_vec(GRID_ROAD_ID, num_envs=n, vectorization_mode="vector_entry_point",
                        **kw)


def test_make_vec_builds_the_native_env():
    envs = make(8, road="road6")
    assert isinstance(envs, GridRoadVectorEnv)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert envs.max_episode_steps == 1000  # the registered limit reaches the vector env
    assert envs.observation_space.shape == (8, 8) and envs.action_space.shape == (8,)
    # without a mode, make_vec picks the vector entry point too
    assert isinstance(gym.make_vec(GRID_ROAD_ID, num_envs=2, road="R1"), GridRoadVectorEnv)


def test_n_roads_are_the_simulators_n_episodes():
    road = load_road("road6")
    expert = expert_policy(road.terrain, road.region_length)
    rand = uniform_policy(road.lanes, road.rows, expert.table.shape[0])
    policy = mix_policies([expert, rand], np.array([0.5, 0.5]), road.rows)
    E, T, seed = 64, 120, 77
    drive = simulate_road(road, policy, E, T, np.random.default_rng(seed), record=True)
    rec = drive.records
    envs = make(E, road="road6", max_episode_steps=T)
    space = car_space(road.lanes, road.region_length)
    obs, _ = envs.reset(seed=seed)
    rng = envs.np_random
    mu = np.zeros((E, road.lanes + 1))
    g = 1.0
    names = envs.feature_names
    for t in range(T):
        config = space.index(obs[:, 3:])
        row = obs[:, 1] * road.region_length + obs[:, 2]
        np.testing.assert_array_equal(obs[:, 0], rec.prev_lane[t])
        np.testing.assert_array_equal(config, rec.config[t])
        np.testing.assert_array_equal(row, rec.row[t])
        p = policy.table[config, obs[:, 0], row % policy.period]  # (E, 3)
        u = rng.random(E)
        actions = (u >= p[:, 0]).astype(np.int64) + (u >= p[:, 0] + p[:, 1])
        np.testing.assert_array_equal(actions, rec.action[t])
        obs, reward, terminated, truncated, info = envs.step(actions)
        np.testing.assert_array_equal(info["collision"], rec.collision[t])
        phi = np.stack([info["features"][n] for n in names], axis=1)
        np.testing.assert_allclose(reward, phi.sum(axis=1))
        mu += g * phi
        g *= drive.gamma
        assert not terminated.any() and truncated.all() == (t == T - 1)
    np.testing.assert_allclose(mu, drive.features, rtol=1e-12, atol=1e-12)


def test_next_step_autoreset_as_sync_vector_env():
    kw = {"road": "road6", "max_episode_steps": 3}
    native = make(4, **kw)
    sync = gym.make_vec(GRID_ROAD_ID, num_envs=4, vectorization_mode="sync", **kw)
    assert sync.metadata["autoreset_mode"] is native.metadata["autoreset_mode"]
    results = {}
    for name, envs in (("native", native), ("sync", sync)):
        envs.reset(seed=0)
        results[name] = [envs.step(np.array([1, 1, 2, 0])) for _ in range(5)]
    for (o_n, _r_n, te_n, tr_n, i_n), (o_s, _r_s, te_s, tr_s, i_s) in zip(
            results["native"], results["sync"], strict=True):
        np.testing.assert_array_equal(tr_n, tr_s)
        np.testing.assert_array_equal(te_n, te_s)
        np.testing.assert_array_equal(i_n["_features"], i_s.get("_features",
                                                                 np.zeros(4, bool)))
        np.testing.assert_array_equal(o_n[:, 1:3], o_s[:, 1:3])  # region, row: same clock
        assert sorted(i_n["features"]) == sorted(i_s.get("features", i_n["features"]))
    _o, _r, _te, tr3, _i = results["native"][2]
    o4, r4, te4, tr4, i4 = results["native"][3]
    assert tr3.all() and not tr4.any() and not te4.any()
    assert (r4 == 0).all() and not i4["_features"].any() and (o4[:, 1:3] == 0).all()
    assert set(results["native"][0][4]) == set(results["sync"][0][4])  # same info keys


def test_same_step_autoreset_returns_final_observations():
    envs = make(3, road="road6", max_episode_steps=2, autoreset_mode="same_step")
    assert envs.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    envs.reset(seed=1)
    envs.step(np.ones(3, dtype=np.int64))
    obs, _r, _te, truncated, info = envs.step(np.ones(3, dtype=np.int64))
    assert truncated.all() and info["_final_obs"].all()
    assert all(f[2] == 2 for f in info["final_obs"])  # the final observation is on row 2
    assert (obs[:, 1:3] == 0).all()  # the returned one starts again on row 0
    assert "collision" in info["final_info"][0]
    obs, _r, _te, truncated, info = envs.step(np.ones(3, dtype=np.int64))
    assert not truncated.any() and "final_obs" not in info and (obs[:, 2] == 1).all()


def test_disabled_autoreset_needs_a_masked_reset():
    envs = make(3, road="R1", max_episode_steps=1, autoreset_mode=AutoresetMode.DISABLED)
    envs.reset(seed=2)
    _o, _r, _te, truncated, _i = envs.step(np.ones(3, dtype=np.int64))
    assert truncated.all()
    with pytest.raises(RuntimeError, match="reset_mask"):
        envs.step(np.ones(3, dtype=np.int64))
    lanes_before = envs.unwrapped._lane.copy()
    obs, _ = envs.reset(options={"reset_mask": np.array([True, False, True])})
    assert list(obs[:, 2]) == [0, 1, 0]  # the masked roads start again on row 0
    assert obs[1, 0] == lanes_before[1]  # the unmasked road kept its lane
    with pytest.raises(RuntimeError, match="reset_mask"):  # road 1 has ended and waits
        envs.step(np.ones(3, dtype=np.int64))
    envs.reset(options={"reset_mask": np.array([False, True, False])})
    assert envs.step(np.ones(3, dtype=np.int64))[3].all()  # each ran its one step


def test_vector_errors_and_render():
    envs = make(2, road="R1", render_mode="rgb_array")
    with pytest.raises(RuntimeError, match="reset"):
        envs.step(np.ones(2, dtype=np.int64))
    envs.reset(seed=0)
    frames = envs.render()
    assert len(frames) == 2 and frames[0].shape == (5 * 32, 5 * 32, 3)
    with pytest.raises(ValueError, match=r"expected shape \(2,\)"):
        envs.step(np.ones(3, dtype=np.int64))
    with pytest.raises(ValueError, match="integers in"):
        envs.step(np.array([0, 3]))
    with pytest.raises(ValueError, match="autoreset_mode"):
        make(2, road="R1", autoreset_mode="sometimes")
