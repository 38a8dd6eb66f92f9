"""lanegame.traffic: traffic modes parsed and checked against the simulator (no simulator
needed); each adapter's options of a mode (reached through the registry)."""

from __future__ import annotations

import numpy as np
import pytest

from lanegame.adapters.geometry import Geometry
from lanegame.adapters.registry import get_backend
from lanegame.errors import SettingError, UserError
from lanegame.traffic import MODES, Traffic, car_speed, parse_traffic


def test_modes_and_their_defaults():
    assert list(MODES) == ["thesis", "idm", "mobil", "krauss", "krauss-lc"]
    assert parse_traffic("thesis") == Traffic("thesis", 0.0, 0.0)
    assert parse_traffic("krauss") == Traffic("krauss", 0.5, 0.2)  # SUMO's own sigma default
    assert parse_traffic("mobil:spread=0.1") == Traffic("mobil", 0.0, 0.1)
    assert parse_traffic(" krauss-lc : sigma=0.9 , spread=0 ") == Traffic("krauss-lc", 0.9, 0.0)
    assert parse_traffic("mobil").lane_changes and parse_traffic("krauss-lc").lane_changes
    assert not parse_traffic("idm").lane_changes


@pytest.mark.parametrize("text", ["thesis", "idm", "mobil:spread=0", "krauss:sigma=0.1",
                                  "krauss-lc:sigma=0,spread=0.3", "thesis:spread=0.2"])
def test_spec_round_trips(text):
    t = parse_traffic(text)
    assert parse_traffic(t.spec()) == t and str(t) == t.spec()
    # the mode's defaults are left out of the spec
    assert parse_traffic("krauss:sigma=0.5").spec() == "krauss"


@pytest.mark.parametrize("text, message", [
    ("carla", r"unknown traffic mode 'carla' \(choose from thesis, idm, mobil"),
    ("idm:sigma=0.5", r"sigma is SUMO's Krauss parameter"),
    ("krauss:sigma=2", r"sigma 2 outside \[0, 1\]"),
    ("krauss:speed=3", r"'speed=3': expected key=value with key sigma or spread"),
    ("krauss:sigma=x", r"sigma: 'x' is not a number"),
    ("mobil:spread=0.9", r"spread 0.9 outside \[0, 0.5\]"),
    ("", r"expected a traffic mode"),
])
def test_bad_modes_are_one_line_errors(text, message):
    with pytest.raises(UserError, match=message) as e:
        parse_traffic(text, "demo_traffic")
    assert "\n" not in str(e.value) and isinstance(e.value, SettingError)
    assert e.value.setting == "demo_traffic" and str(e.value).startswith("demo_traffic: ")


@pytest.mark.parametrize("mode, backend", [("mobil", "sumo"), ("idm", "sumo"),
                                           ("krauss", "highway"), ("krauss-lc", "grid"),
                                           ("idm", "grid")])
def test_a_mode_on_the_wrong_simulator_is_refused(mode, backend):
    with pytest.raises(SettingError, match=rf"^traffic: {mode}: a \w+ traffic mode, not for "
                                           rf"`backend` {backend}") as e:
        parse_traffic(mode).check(backend)
    assert "\n" not in str(e.value)


def test_the_grid_has_no_speed_spread():
    with pytest.raises(SettingError, match="a speed spread needs `backend` highway or sumo"):
        parse_traffic("thesis:spread=0.1").check("grid")
    assert get_backend("grid").options(parse_traffic("thesis")) is None
    with pytest.raises(SettingError, match="not for `backend` grid"):
        get_backend("grid").options(parse_traffic("idm"))


def test_traffic_imports_no_adapter():
    import ast
    from pathlib import Path

    import lanegame.traffic as T

    tree = ast.parse(Path(T.__file__).read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert imported <= {"__future__", "math", "dataclasses", "typing", "errors"}, imported


def test_a_manifest_holds_the_spec(tmp_path):
    import json
    from dataclasses import dataclass, field

    from lanegame.runio import write_manifest

    @dataclass(frozen=True)
    class Cfg:
        traffic: Traffic = field(default_factory=lambda: parse_traffic("krauss:sigma=0.3"))

    config = json.loads(write_manifest(tmp_path, "x", Cfg(), 0, 0.0).read_text())["config"]
    assert config == {"traffic": "krauss:sigma=0.3"}


@pytest.mark.highway
def test_highway_options_of_each_mode():
    from lanegame.adapters.highway import HighwayOptions

    want = {"thesis": ("constant", False), "idm": ("idm", False), "mobil": ("idm", True)}
    for mode, (model, mobil) in want.items():
        o = get_backend("highway").options(parse_traffic(mode))
        assert isinstance(o, HighwayOptions) and o == HighwayOptions.from_traffic(Traffic(mode,
                                                                        0, MODES[mode][1]))
        assert (o.traffic, o.mobil, o.speed_spread) == (model, mobil, MODES[mode][1])


@pytest.mark.sumo
def test_sumo_options_of_each_mode():
    from lanegame.adapters.sumo import SumoOptions

    want = {"thesis": (0.0, False, 0.0), "krauss": (0.5, False, 0.2),
            "krauss-lc": (0.5, True, 0.2)}
    for mode, (sigma, lc, spread) in want.items():
        o = get_backend("sumo").options(parse_traffic(mode))
        assert isinstance(o, SumoOptions)
        assert (o.sigma, o.traffic_lane_changes, o.speed_spread) == (sigma, lc, spread)


def test_car_speed_spread():
    g = Geometry()
    rng = np.random.default_rng(0)
    assert car_speed(g, 0.0, rng) == 10.0
    state = rng.bit_generator.state
    assert car_speed(g, 0.0, rng) == 10.0 and rng.bit_generator.state == state  # no draw
    v = np.array([car_speed(g, 0.2, rng) for _ in range(4000)])
    assert v.min() >= 5.0 and v.max() <= 15.0  # clipped to [0.5, 1.5] x 10 m/s
    assert abs(v.mean() - 10.0) < 0.1 and abs(v.std() / 10.0 - 0.2) < 0.02
    fast = Geometry(ego_speed=12.0, traffic_speed=10.0)
    assert max(car_speed(fast, 0.5, rng) for _ in range(500)) <= 0.95 * 12.0
