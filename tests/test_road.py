"""lanegame.road: the Road type's checks are the road files' checks; off_paved; natural_key."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lanegame.errors import UserError
from lanegame.road import PAVED, UNPAVED, Road, natural_key, off_paved
from lanegame.scenarios import road_from_toml_text

TOML = ('name = "x"\nlanes = {lanes}\nregion_length = {d}\nspawn_probability = 0.5\n'
        'terrain = """\n{rows}\n"""\n')


@pytest.mark.parametrize("lanes, d, rows, message", [
    (1, 2, ".\n.", "lanes: 1 lanes, need at least 2"),
    (2, 1, "..\n..", "region_length: 1, need at least 2"),
    (2, 2, "..\n..\n..", "terrain: 3 rows is not a multiple of region_length 2"),
])
def test_file_and_memory_roads_are_refused_alike(lanes, d, rows, message):
    """The TOML reader calls Road's own checks, so both say the same thing."""
    with pytest.raises(UserError, match=f"^f.toml: {message}$"):
        road_from_toml_text(TOML.format(lanes=lanes, d=d, rows=rows), "f.toml")
    grid = np.array([[PAVED if c == "." else UNPAVED for c in r] for r in rows.split()])
    with pytest.raises(UserError, match=f"^mem: {message}$"):
        Road("x", grid, d, 0.5, source="mem")


def test_off_paved_is_terrain_at_most_zero():
    assert off_paved(np.array([-1.0, -0.0, 0.0, 1e-9, 0.5])).tolist() == [True, True, True,
                                                                          False, False]
    assert bool(off_paved(UNPAVED)) and not bool(off_paved(PAVED))
    road = Road("r", np.array([[0.5, 0.0], [0.5, -1.0]]), 2, 0.5)
    np.testing.assert_array_equal(road.paved_fraction(), [1.0, 0.0])


def test_natural_key_orders_digit_runs_by_value():
    names = ["road10", "R2", "road2", "R10", "road1", "R1"]
    assert sorted(names, key=natural_key) == ["R1", "R2", "R10", "road1", "road2", "road10"]
    assert sorted(["a", "10", "9"], key=natural_key) == ["9", "10", "a"]


def test_a_road_knows_its_kind():
    """What a road was read from is a field (RoadKind), kept by its regions and its traffic
    variants, and part of its identity: the shipped SUMO scenario is a SCENARIO, its network
    a NETWORK, a road file GRID."""
    from pathlib import Path

    import lanegame.scenarios as sc
    from lanegame.road import RoadKind

    sumo = Path(sc.__file__).parent / "sumo"
    scenario = sc.load_road(str(sumo / "five_lane.sumocfg"))
    network = sc.load_road(str(sumo / "five_lane.net.xml"))
    grid = sc.load_road("road6")
    assert (scenario.kind, network.kind, grid.kind) == (RoadKind.SCENARIO, RoadKind.NETWORK,
                                                        RoadKind.GRID)
    assert scenario.region(0).kind is RoadKind.SCENARIO
    assert scenario.with_traffic(0.25).kind is RoadKind.SCENARIO
    same_grid = dataclasses.replace(scenario, kind=RoadKind.GRID)
    assert same_grid != scenario and same_grid.kind is RoadKind.GRID
    with pytest.raises(TypeError, match="kind"):
        dataclasses.replace(grid, kind="scenario")
