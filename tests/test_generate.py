"""The random-road generator: the shape a user would draw (5 lanes, 20-40 rows in regions of
5, a paved cell in every row), smooth corridors, diagonals and islands among the roads,
determinism by seed, and road files that load back to the same road."""

from __future__ import annotations

import numpy as np
import pytest

from lanegame.scenarios import PAVED, UNPAVED, road_from_toml_text
from lanegame.scenarios.generate import GeneratorConfig, random_road, random_roads, road_to_toml


def test_shape_and_pavement():
    roads = random_roads(40, seed=5)
    for r in roads:
        assert r.lanes == 5 and r.region_length == 5
        assert 20 <= r.rows <= 40 and r.rows % 5 == 0
        assert set(np.unique(r.terrain)) <= {PAVED, UNPAVED}
        assert (r.terrain > 0).any(axis=1).all(), r.name  # never a row without pavement
    assert len({r.rows for r in roads}) >= 3
    # the drawn features occur, and not on every road
    diag = sum("diagonal" in r.source for r in roads)
    island = sum("island" in r.source for r in roads)
    assert 5 <= diag <= 35 and 5 <= island <= 35
    assert len({r.terrain.tobytes() for r in roads}) == 40


def test_corridor_drifts_smoothly():
    # without diagonals and islands the paved cells form one corridor per row whose centre
    # moves by at most about a lane per row
    cfg = GeneratorConfig(diagonal_prob=0.0, island_prob=0.0)
    for seed in range(10):
        r = random_road(np.random.default_rng(seed), cfg)
        paved = r.terrain > 0
        centre = np.array([np.flatnonzero(row).mean() for row in paved])
        assert np.abs(np.diff(centre)).max() <= 2.0
        for row in paved:  # contiguous
            idx = np.flatnonzero(row)
            assert idx[-1] - idx[0] + 1 == idx.size


def test_islands_split_the_corridor():
    cfg = GeneratorConfig(diagonal_prob=0.0, island_prob=1.0)
    r = random_road(np.random.default_rng(3), cfg)
    first, last = (int(x) for x in r.source.split("island rows ")[1].rstrip(">").split("-"))
    for n in range(first - 1, last):
        idx = np.flatnonzero(r.terrain[n] > 0)
        assert idx[-1] - idx[0] + 1 > idx.size  # a gap inside the paved part


def test_deterministic_by_seed():
    a = random_roads(6, seed=11)
    b = random_roads(6, seed=11)
    assert a == b
    # road i does not depend on how many are drawn
    assert random_roads(3, seed=11) == a[:3]
    assert random_roads(6, seed=12) != a
    assert [r.name for r in a] == [f"gen11-{i}" for i in range(1, 7)]


def test_road_file_round_trip():
    for r in random_roads(5, seed=2):
        text = road_to_toml(r)
        assert road_from_toml_text(text, "<gen>") == r


def test_bad_config():
    with pytest.raises(ValueError, match="regions"):
        GeneratorConfig(min_regions=5, max_regions=4)
    with pytest.raises(ValueError, match="width"):
        GeneratorConfig(min_width=0.0)
