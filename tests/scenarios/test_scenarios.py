"""Roads and suites: the built-in files (docs/model.md section 7) and every validation failure."""

from __future__ import annotations

import re

import numpy as np
import pytest

from lanegame.errors import UserError
from lanegame.scenarios import (
    PAVED,
    UNPAVED,
    Road,
    builtin_road_names,
    builtin_suite_names,
    load_road,
    load_suite,
    resolve_roads,
    road_from_toml_text,
)

ROAD_NAMES = [f"R{i}" for i in range(1, 9)] + [f"road{i}" for i in range(1, 12)]
ROWS = {**{f"R{i}": 5 for i in range(1, 9)}, **{f"road{i}": 10 for i in range(1, 6)},
        **{f"road{i}": 15 for i in range(6, 10)}, "road10": 30, "road11": 45}


def grid(rows: str) -> np.ndarray:
    """``"#.. .#."`` -> terrain array (rows separated by spaces)."""
    return np.array([[PAVED if c == "." else UNPAVED for c in r] for r in rows.split()])


def toml(**over) -> str:
    """A valid road file, with keys replaced (value None drops the key)."""
    keys = {"name": '"t"', "lanes": "3", "region_length": "2", "spawn_probability": "0.5",
            "terrain": '"""\n#.#\n...\n"""'}
    keys.update(over)
    return "\n".join(f"{k} = {v}" for k, v in keys.items() if v is not None) + "\n"


def bad(text: str, pattern: str, tmp_path) -> None:
    path = tmp_path / "x.toml"
    path.write_text(text)
    with pytest.raises(UserError, match=re.escape(str(path)) + ": " + pattern) as info:
        load_road(str(path))
    assert "\n" not in str(info.value)


# ---------------------------------------------------------------------------- built-in roads

def test_builtin_names():
    assert builtin_road_names() == ROAD_NAMES
    assert builtin_suite_names() == ["basis", "compare", "robustness", "thesis"]
    assert not set(builtin_road_names()) & set(builtin_suite_names())


@pytest.mark.parametrize("name", ROAD_NAMES)
def test_builtin_road_loads(name):
    road = load_road(name)
    assert road.name == name and road.source == f"builtin:{name}"
    assert road.terrain.shape == (ROWS[name], 5) and road.terrain.dtype == np.float64
    assert road.lanes == 5 and road.rows == ROWS[name] and road.region_length == 5
    assert road.n_regions == ROWS[name] // 5
    assert road.spawn_probability == 0.5
    np.testing.assert_allclose(road.lane_weights, 0.2)
    assert set(np.unique(road.terrain)) <= {PAVED, UNPAVED}


def test_builtin_cells():
    r = {n: load_road(n).terrain for n in ROAD_NAMES}
    np.testing.assert_array_equal(r["R2"], grid("#...# " * 5))
    np.testing.assert_array_equal(r["R7"], grid("##..# #..## #..## ..### ..###"))
    np.testing.assert_array_equal(r["R8"], r["R7"][:, ::-1])  # mirror left-right
    np.testing.assert_array_equal(r["road1"], np.vstack([r["R7"], r["R8"]]))
    np.testing.assert_array_equal(r["road2"][0], grid("####.")[0])
    np.testing.assert_array_equal(r["road3"][9], grid("....#")[0])
    np.testing.assert_array_equal(r["road4"], r["road2"][::-1])
    np.testing.assert_array_equal(r["road5"], r["road3"][::-1])
    np.testing.assert_array_equal(r["road6"][0], r["R3"][0])
    np.testing.assert_array_equal(r["road6"], np.vstack([r["R3"], r["R4"], r["R1"]]))
    np.testing.assert_array_equal(r["road7"][5:10], r["R6"])
    np.testing.assert_array_equal(r["road8"][5:10], grid("#...# ..... ..... ..... #...#"))
    np.testing.assert_array_equal(r["road9"][5:10], grid("##..# ##..# ###.. ###.. ##..#"))
    np.testing.assert_array_equal(r["road10"][15:20], r["road9"][5:10])
    np.testing.assert_array_equal(
        r["road10"], np.vstack([r["R5"], r["road4"], r["road9"][5:10], r["R3"], r["R2"]]))
    np.testing.assert_array_equal(
        r["road11"], np.vstack([r["R1"], r["road5"], r["road8"], r["R4"], r["R7"], r["R6"]]))


def test_road_is_immutable_and_hashable():
    road = load_road("R3")
    with pytest.raises(ValueError):
        road.terrain[0, 0] = 0.0
    with pytest.raises(ValueError):
        road.lane_weights[0] = 1.0
    with pytest.raises(AttributeError):
        road.name = "x"
    assert road == load_road("R3") and hash(road) == hash(load_road("R3"))
    assert road != load_road("R2")
    assert len({road, load_road("R3"), load_road("R4")}) == 2


def test_paved_fraction():
    np.testing.assert_allclose(load_road("R7").paved_fraction(), [0.4, 0.8, 0.6, 0.2, 0.0])
    np.testing.assert_allclose(load_road("road6").paved_fraction(), [1 / 3, 2 / 3, 2 / 3, 1, 1 / 3])


def test_region():
    road = load_road("road6")
    reg = road.region(1)
    assert reg.name == "road6[2]" and reg.rows == 5 and reg.n_regions == 1
    assert reg == Road("road6[2]", load_road("R4").terrain, 5, 0.5)
    np.testing.assert_array_equal(reg.terrain, load_road("R4").terrain)
    with pytest.raises(IndexError):
        road.region(3)


# ---------------------------------------------------------------------------- values and traffic

def test_numeric_cells_and_mixed_tokens():
    road = road_from_toml_text(toml(terrain='"""\n\n0.5 -1 0.2\n. # -0.25\n\n"""'), "mem")
    np.testing.assert_array_equal(road.terrain, [[0.5, -1, 0.2], [0.5, -1, -0.25]])
    np.testing.assert_allclose(road.paved_fraction(), [1, 0, 0.5])


def test_lane_weights_normalised():
    road = road_from_toml_text(toml(lane_weights="[1, 0, 3]"), "mem")
    np.testing.assert_allclose(road.lane_weights, [0.25, 0, 0.75])
    assert road.lane_weights.sum() == pytest.approx(1)


def test_with_traffic():
    road = load_road("R1")
    busy = road.with_traffic(spawn_probability=0.9, lane_weights=[2, 1, 1, 0, 0])
    assert busy.spawn_probability == 0.9 and road.spawn_probability == 0.5
    np.testing.assert_allclose(busy.lane_weights, [0.5, 0.25, 0.25, 0, 0])
    assert busy != road and busy.with_traffic(0.5, [1] * 5) == road
    with pytest.raises(UserError, match=r"builtin:R1: spawn_probability: 1.5 outside \[0, 1\]"):
        road.with_traffic(spawn_probability=1.5)
    with pytest.raises(UserError, match="builtin:R1: lane_weights: 2 weights, expected 5"):
        road.with_traffic(lane_weights=[1, 1])
    with pytest.raises(UserError, match="builtin:R1: lane_weights: weight 2: -1"):
        road.with_traffic(lane_weights=[1, -1, 1, 1, 1])
    with pytest.raises(UserError, match="builtin:R1: lane_weights: all weights are zero"):
        road.with_traffic(lane_weights=[0] * 5)


def test_direct_construction_validates():
    with pytest.raises(UserError, match=r"<memory>: terrain row 2: cell 1: value 2 outside"):
        Road("x", [[0.5, 0.5], [2.0, 0.5]], 2, 0.5)
    with pytest.raises(UserError, match=r"terrain row 1: cell 2: value nan outside"):
        Road("x", [[0.5, np.nan], [0.5, 0.5]], 2, 0.5)


# ---------------------------------------------------------------------------- bad road files

@pytest.mark.parametrize("text, pattern", [
    ("name = \n", r"malformed TOML: .*line 1, column"),
    (toml(name=None), "name: missing key"),
    (toml(terrain=None), "terrain: missing key"),
    (toml(lanes='"3"'), "lanes: expected an integer"),
    (toml(lanes="3.0"), "lanes: expected an integer"),
    (toml(lanes="true"), "lanes: expected an integer"),
    (toml(spawn_probability='"high"'), "spawn_probability: expected a number"),
    (toml(terrain="3"), "terrain: expected a multi-line string"),
    (toml(name="1"), "name: expected a string"),
    (toml(name='"a/b"'), "name: 'a/b' is not a valid name"),
    (toml(description="1"), "description: expected a string"),
    (toml(lane_weight="[1, 1, 1]"), "lane_weight: unknown key in a road file"),
    (toml(terrain='"""\n#.#\n..\n"""'), r"terrain row 2: 2 cells, expected 3 \(lanes = 3\)"),
    (toml(terrain='"""\n#.#\n. . . .\n"""'), "terrain row 2: 4 cells, expected 3"),
    (toml(terrain='"""\n#.x\n...\n"""'),
     r"terrain row 1: unknown cell 'x' \(expected '.', '#' or a number in \[-1, 1\]\)"),
    (toml(terrain='"""\n#.#\n. y #\n"""'), "terrain row 2: unknown cell 'y'"),
    (toml(terrain='"""\n#.#\n. 1.5 #\n"""'), r"terrain row 2: cell 2: value 1.5 outside \[-1, 1\]"),
    (toml(terrain='"""\n#.#\n-2 . #\n"""'), r"terrain row 2: cell 1: value -2 outside"),
    (toml(terrain='"""\n#.#\n. nan #\n"""'), r"terrain row 2: cell 2: value nan outside"),
    (toml(terrain='"""\n#.#\n\n...\n"""'), "terrain row 2: empty row"),
    (toml(terrain='"""\n#.#\n...\n#.#\n"""'),
     "terrain: 3 rows is not a multiple of region_length 2"),
    (toml(terrain='"""\n\n"""'), "terrain: no rows"),
    (toml(lanes="1", terrain='"""\n.\n.\n"""'), "lanes: 1 lanes, need at least 2"),
    (toml(region_length="1"), "region_length: 1, need at least 2"),
    (toml(spawn_probability="1.2"), r"spawn_probability: 1.2 outside \[0, 1\]"),
    (toml(spawn_probability="-0.1"), r"spawn_probability: -0.1 outside \[0, 1\]"),
    (toml(spawn_probability="nan"), r"spawn_probability: nan outside \[0, 1\]"),
    (toml(lane_weights="[1, 1]"), "lane_weights: 2 weights, expected 3"),
    (toml(lane_weights="[1, -1, 1]"), "lane_weights: weight 2: -1 must be finite and non-neg"),
    (toml(lane_weights="[0, 0, 0]"), "lane_weights: all weights are zero"),
    (toml(lane_weights='[1, "a", 1]'), "lane_weights: weight 2: expected a number"),
    (toml(lane_weights="1"), "lane_weights: expected a list of numbers"),
    ('name = "s"\nbasis = ["R1"]\nroads = ["R1"]\n', "is a suite file, not a road file"),
])
def test_bad_road_file(text, pattern, tmp_path):
    bad(text, pattern, tmp_path)


def test_good_file_loads_by_path(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(toml())
    road = load_road(str(path))
    assert road.source == str(path) and road.terrain.shape == (2, 3)


def test_unknown_name_lists_builtins():
    with pytest.raises(UserError, match=r"R9: unknown road \(built-in roads: R1, R2, .*road11"):
        load_road("R9")
    with pytest.raises(UserError, match=r"nothing: unknown road .*suites: basis, compare, rob"):
        resolve_roads(["nothing"])


def test_missing_path(tmp_path):
    path = tmp_path / "none.toml"
    with pytest.raises(UserError, match=re.escape(f"{path}: no such file")):
        load_road(str(path))
    with pytest.raises(UserError, match=re.escape(f"{path}: no such file")):
        resolve_roads([str(path)])
    with pytest.raises(UserError, match="is a directory"):
        load_road(str(tmp_path) + "/")


# ---------------------------------------------------------------------------- suites

def test_builtin_suites():
    thesis = load_suite("thesis")
    assert thesis.name == "thesis" and thesis.source == "builtin:thesis"
    assert thesis.basis == tuple(ROAD_NAMES[:8]) and thesis.roads == tuple(ROAD_NAMES[8:])
    assert thesis.data["name"] == "thesis"
    basis = load_suite("basis")
    assert basis.basis == basis.roads == tuple(ROAD_NAMES[:8])
    assert [r.name for r in resolve_roads(["thesis"])] == ROAD_NAMES[8:]
    assert [r.name for r in resolve_roads(["R2", "basis"])] == ["R2"] + ROAD_NAMES[:8]


def test_suite_file_with_paths(tmp_path):
    (tmp_path / "mine.toml").write_text(toml(name='"mine"'))
    suite_path = tmp_path / "s.toml"
    suite_path.write_text('name = "s"\nbasis = ["R1", "mine.toml"]\nroads = ["mine.toml"]\n')
    suite = load_suite(str(suite_path))
    assert suite.basis[0] == "R1" and suite.basis[1] == str((tmp_path / "mine.toml").resolve())
    assert [r.name for r in resolve_roads([str(suite_path)])] == ["mine"]
    assert load_road(suite.roads[0]).terrain.shape == (2, 3)


@pytest.mark.parametrize("text, pattern", [
    ('name = "s"\nbasis = ["R1"]\nroads = ["road1", "road99"]\n',
     r"roads: entry 2: 'road99' is not a built-in road \(built-in roads: R1,"),
    ('name = "s"\nbasis = ["R1", "Rx"]\nroads = ["road1"]\n', "basis: entry 2: 'Rx'"),
    ('name = "s"\nbasis = ["R1"]\nroads = ["gone.toml"]\n', "roads: entry 1: gone.toml: no such"),
    ('name = "s"\nbasis = ["R1"]\n', "roads: missing key"),
    ('name = "s"\nbasis = "R1"\nroads = ["R1"]\n', "basis: expected a list of road names"),
    ('name = "s"\nbasis = []\nroads = ["R1"]\n', "basis: empty list"),
    ('name = "s"\nbasis = ["R1"]\nroads = [1]\n', "roads: entry 1: expected a road name"),
    ('name = "s"\nbasis = ["R1"]\nroad = ["R1"]\n', "road: unknown key in a suite file"),
    ('name = "s"\nbasis = ["R1"\n', "malformed TOML"),
])
def test_bad_suite_file(text, pattern, tmp_path):
    path = tmp_path / "suite.toml"
    path.write_text(text)
    for call in (load_suite, lambda p: resolve_roads([p])):
        with pytest.raises(UserError, match=re.escape(str(path)) + ": " + pattern):
            call(str(path))


def test_unknown_suite_name():
    with pytest.raises(UserError,
                       match=r"paper: unknown suite \(built-in suites: basis, compare, rob"):
        load_suite("paper")
