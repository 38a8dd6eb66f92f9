"""scenarios.sumocfg and the distance resampling of scenarios.net: a user's SUMO scenario read
as the road the grid sees, with known answers for edges of unequal length (no SUMO needed)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from lanegame.errors import UserError
from lanegame.scenarios import load_road, resolve_roads
from lanegame.scenarios.net import resample_rows
from lanegame.scenarios.sumocfg import load_scenario

EXAMPLE = Path(__file__).resolve().parents[2] / "src/lanegame/scenarios/sumo"
CFG = EXAMPLE / "five_lane.sumocfg"


def test_resample_known_answers():
    # three edges of 45, 15 and 60 m (one lane; the edge's index as its terrain) at 30 m rows:
    # midpoints 15, 45, 75, 105 m; 45 m is the first edge's end, so it belongs to the second
    rows = resample_rows([45.0, 15.0, 60.0], [[0.0], [1.0], [2.0]], 30.0)
    np.testing.assert_array_equal(rows[:, 0], [0.0, 1.0, 2.0, 2.0])
    # the same chain at 20 m rows: midpoints 10, 30, 50, 70, 90, 110
    np.testing.assert_array_equal(resample_rows([45, 15, 60], [[0], [1], [2]], 20.0)[:, 0],
                                  [0, 0, 1, 2, 2, 2])
    # cut down to a multiple of the region length (4 rows -> 3 with D = 3)
    assert resample_rows([45, 15, 60], [[0], [1], [2]], 30.0, region_length=3).shape == (3, 1)
    # equal 30 m edges are one row each: the sumo-net format reads back unchanged
    t = np.arange(10.0).reshape(5, 2)
    np.testing.assert_array_equal(resample_rows([30.0] * 5, t, 30.0, 5), t)
    # a 10 m edge between two 30 m edges is seen by no midpoint (it is shorter than a row)
    np.testing.assert_array_equal(resample_rows([30, 10, 30], [[0], [1], [2]], 30.0)[:, 0],
                                  [0, 2])


def test_resample_refuses_short_chains_and_bad_lengths():
    with pytest.raises(UserError, match="fewer than one region of 5 rows"):
        resample_rows([60.0, 30.0], [[0.5], [0.5]], 30.0, 5, "x.net.xml")
    with pytest.raises(UserError, match="positive length"):
        resample_rows([30.0, 0.0], [[0.5], [0.5]], 30.0)


def test_example_scenario_is_the_road_the_grid_sees():
    sc = load_scenario(CFG)
    assert sc.edges == ("approach", "bend", "works", "exit")
    assert sc.lengths == (90.0, 120.0, 180.0, 210.0) and sc.lanes == 5 and sc.length == 600
    assert sc.offsets == {"approach": 0.0, "bend": 90.0, "works": 210.0, "exit": 390.0}
    road = sc.road
    assert (road.rows, road.lanes, road.region_length) == (20, 5, 5)
    # 3 + 4 + 6 + 7 rows of 30 m; grid lane 1 is the leftmost (SUMO's highest index)
    want = ["#...#"] * 3 + ["...##"] * 4 + ["##..."] * 6 + ["#...#"] * 7
    got = ["".join("." if v > 0 else "#" for v in row) for row in road.terrain]
    assert got == want
    assert road.source == str(CFG.resolve())
    assert load_road(str(CFG)) == road and resolve_roads([str(CFG)]) == [road]
    # the network alone is read the same way (its edges resampled by length)
    np.testing.assert_array_equal(load_road(str(EXAMPLE / "five_lane.net.xml")).terrain,
                                  road.terrain)


def _copy_example(tmp_path: Path) -> Path:
    for f in EXAMPLE.iterdir():
        shutil.copy(f, tmp_path / f.name)
    return tmp_path / "five_lane.sumocfg"


def test_lanes_must_match_along_the_chain(tmp_path):
    cfg = _copy_example(tmp_path)
    net = tmp_path / "five_lane.net.xml"
    text = net.read_text()
    start = text.index('<lane id="works_4"')
    end = text.index("</lane>", start) + len("</lane>")
    net.write_text(text[:start] + text[end:])  # edge works loses its fifth lane
    with pytest.raises(UserError, match=r"edge works: 4 lanes, but edge approach has 5") as e:
        load_scenario(cfg)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("old, new, message", [
    ('<route-files value="five_lane.rou.xml"/>', "", r"input.route-files: none given"),
    ('value="five_lane.rou.xml"', 'value="gone.rou.xml"', r"gone.rou.xml: no such file"),
    ('<net-file value="five_lane.net.xml"/>', "", r"input.net-file: expected one network"),
    ("<configuration>", "<config>", r"not valid XML"),
])
def test_bad_scenarios_are_one_line_errors(tmp_path, old, new, message):
    cfg = _copy_example(tmp_path)
    cfg.write_text(cfg.read_text().replace(old, new))
    with pytest.raises(UserError, match=message) as e:
        load_scenario(cfg)
    assert "\n" not in str(e.value)
    with pytest.raises(UserError):
        load_road(str(tmp_path / "missing.sumocfg"))


def test_describe_network_road():
    from lanegame.scenarios.sumocfg import describe_network_road

    lines = describe_network_road(load_road(str(CFG)))
    assert "works 180 m -> rows 8-13" in lines[0] and "routes/flows" in lines[0]
    assert lines[1:4] == ["    1 #...#", "    2 #...#", "    3 #...#"] and len(lines) == 21
    assert describe_network_road(load_road("R1")) == []
