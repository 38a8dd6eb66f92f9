"""The demonstrations format: discounted sums as the simulator sums them, the Minari dataset
and Parquet table round trip, Minari's own reader, and the checks against a road."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from lanegame.demos import Demonstrations, load
from lanegame.demos import store as S
from lanegame.demos.drive import DriveConfig, drive_demos, episode_seeds
from lanegame.errors import UserError
from lanegame.evaluation.files import write_demonstrations as write
from lanegame.grid import expert_policy
from lanegame.grid.simulator import simulate_road
from lanegame.pipeline.basis import BasisConfig, demonstrations
from lanegame.scenarios import load_road, road_from_toml_text

minari = pytest.importorskip("minari")

TINY = ('name = "tiny"\nlanes = 3\nregion_length = 3\nspawn_probability = 0.5\n'
        'terrain = """\n#..\n.#.\n..#\n"""\n')
FIELDS = ("episode", "step", "lane", "row", "cars", "action", "features", "collision",
          "final_lane", "final_row", "final_cars")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    path = tmp_path_factory.mktemp("roads") / "tiny.toml"
    path.write_text(TINY)
    return load_road(str(path))


@pytest.fixture(scope="module")
def tiny_set(tiny):
    return drive_demos(tiny, DriveConfig(episodes=6, steps=40, seed=3))


def test_feature_sums_are_the_simulators_bit_for_bit(tiny):
    # the same generator basis's demonstrations use; sums in the simulator's order
    demos = drive_demos(tiny, DriveConfig(episodes=7, steps=60, seed=5))
    rng = np.random.default_rng(np.random.SeedSequence(5).spawn(1)[0])
    ref = simulate_road(tiny, expert_policy(tiny.terrain, 3), 7, 60, rng).features
    assert np.array_equal(demos.feature_sums(0.99), ref)
    feats, _ = demonstrations(tiny, expert_policy(tiny.terrain, 3),
                              BasisConfig(demos=7, demo_steps=60, seed=5),
                              np.random.default_rng(np.random.SeedSequence(5).spawn(1)[0]))
    assert np.array_equal(demos.mu(0.99), feats.mean(axis=0))


def test_feature_sums_of_a_hand_made_episode(tiny):
    # one episode of two steps: phi_0 = (terrain in lane 1 at row 0, +0.5), phi_1 collides
    eps = [{"lane": [1, 1, 2], "row": [0, 1, 2], "cars": [[0, 0, 0], [0, 3, 0], [0, 0, 0]],
            "action": [1, 2], "collision": [False, True]}]
    d = Demonstrations.from_episodes(tiny, eps, {"kind": "test"}, None)
    t = tiny.terrain
    phi = np.array([[0, t[0, 1], 0, 0.5], [0, 0, t[1, 2], -1.0]])
    assert np.allclose(d.features, phi)
    assert np.allclose(d.feature_sums(0.9), phi[0] + 0.9 * phi[1])
    assert d.next_lane.tolist() == [1, 2]


def test_write_load_round_trip_and_parquet(tiny_set, tmp_path):
    dataset_id = write(tiny_set, tmp_path)
    assert dataset_id == "lanegame/tiny/expert-v0"
    back = load(tmp_path)
    for f in FIELDS:
        assert np.array_equal(getattr(back, f), getattr(tiny_set, f)), f
    assert back.source == tiny_set.source and back.seed == 3
    assert (back.road, back.lanes, back.rows, back.region_length) == ("tiny", 3, 3, 3)
    assert np.array_equal(back.terrain, tiny_set.terrain)
    table = pd.read_parquet(tmp_path / S.PARQUET)
    assert len(table) == tiny_set.n_steps
    assert list(table.columns[:7]) == ["episode", "step", "lane", "row", "c_1", "c_2", "c_3"]
    assert np.array_equal(table[["lane_1", "lane_2", "lane_3", "no_collision"]].to_numpy(),
                          tiny_set.features)


def test_minari_load_dataset_gets_the_episodes(tiny_set, tmp_path, monkeypatch):
    dataset_id = write(tiny_set, tmp_path)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / S.MINARI_DIR))
    ds = minari.load_dataset(dataset_id)
    assert ds.total_episodes == 6 and ds.total_steps == 6 * 40
    assert dataset_id in minari.list_local_datasets()
    for e, ep in enumerate(ds.iterate_episodes()):
        assert ep.observations.shape == (41, 6)
        assert np.array_equal(ep.observations, tiny_set.episode_observations(e))
        assert np.array_equal(ep.actions, tiny_set.action[tiny_set.episode_slice(e)])
        assert np.allclose(ep.rewards, tiny_set.features[tiny_set.episode_slice(e)].sum(1))
        assert ep.truncations[-1] and not ep.terminations.any()
    assert ds.observation_space.contains(ds[0].observations[0])
    env = ds.recover_environment()  # the env spec names the road's file
    assert env.unwrapped.road.name == "tiny"
    # the id also resolves through lanegame.demos.load
    assert load(dataset_id).n_steps == tiny_set.n_steps


def test_column_reader_equals_minaris_reader(tiny_set, tmp_path):
    import json

    write(tiny_set, tmp_path)
    data = S.find_dataset(tmp_path)
    ds = minari.MinariDataset(data)
    raw = json.loads((data / "metadata.json").read_text())
    ours = list(S._arrow_episodes(data, raw, ds.total_episodes))
    theirs = list(S._minari_episodes(ds, data))
    assert len(ours) == len(theirs) == 6
    for a, b in zip(ours, theirs, strict=True):
        assert a[0] == b[0]
        for x, y in zip(a[1:], b[1:], strict=True):
            assert np.array_equal(x, y)


def test_check_road_refuses_what_a_learner_cannot_use(tiny_set, tiny):
    tiny_set.check_road(tiny, "set")  # its own road: fine
    with pytest.raises(UserError, match="lanes: the set has 3, road R3 has 5"):
        tiny_set.check_road(load_road("R3"), "set")
    six_rows = TINY.replace('..#\n"""', '..#\n#..\n.#.\n..#\n"""')
    d2 = road_from_toml_text(six_rows.replace("region_length = 3", "region_length = 2"), "x")
    with pytest.raises(UserError, match="region_length: the set has 3, road tiny has 2"):
        tiny_set.check_road(d2, "set")
    six = road_from_toml_text(six_rows, "six")
    with pytest.raises(UserError, match=r"observation space MultiDiscrete\(\[3, 1, 3"):
        tiny_set.check_road(six, "set")
    empty = Demonstrations.from_episodes(tiny, [], {"kind": "test"}, None)
    with pytest.raises(UserError, match="empty set"):
        empty.check_road(tiny, "set")
    bad = replace(tiny_set, action=np.where(np.arange(tiny_set.n_steps) == 7, 5,
                                            tiny_set.action))
    with pytest.raises(UserError, match=r"episode 0, step 7: action 5 outside \{0, 1, 2\}"):
        bad.check_road(tiny, "set")


def test_find_dataset_errors(tmp_path):
    with pytest.raises(UserError, match="not a demonstration set"):
        S.find_dataset(tmp_path)
    with pytest.raises(UserError, match="not a Minari dataset id"):
        S.find_dataset(tmp_path / "missing")
    with pytest.raises(UserError, match="no Minari dataset of that id"):
        S.find_dataset("lanegame/nowhere/none-v0")


def test_episode_seeds_are_the_adapters(tiny):
    # lanegame basis --demos-from draws one integer from the road's generator and hands it to
    # the adapter, whose episode_features expands it
    rng = np.random.default_rng(np.random.SeedSequence(9).spawn(1)[0])
    seed = int(rng.integers(2**31))
    want = np.random.default_rng(seed).integers(0, 2**31 - 1, size=4)
    assert np.array_equal(episode_seeds(9, 4), want)
