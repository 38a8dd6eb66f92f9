"""adapters.registry: one table of backends, capabilities, lazy and checked adapter imports."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from lanegame.adapters import registry
from lanegame.errors import SettingError
from lanegame.grid import car_space, uniform_policy
from lanegame.scenarios import load_road


def test_names_and_capabilities():
    assert registry.backend_names() == ("grid", "highway", "sumo")
    assert registry.backend_names("arrivals") == ("highway", "sumo")
    assert registry.backend_names("render") == ("highway",)
    assert [b.exact for b in registry.BACKENDS.values()] == [True, False, False]
    with pytest.raises(ValueError, match="unknown capability"):
        registry.backend_names("fly")


def test_unknown_names_name_the_setting():
    with pytest.raises(SettingError, match=r"^values_from: unknown backend 'carla' \(choose from "
                                        r"grid, highway, sumo\)$"):
        registry.get_backend("carla", "values_from")
    with pytest.raises(SettingError, match=r"^backend: unknown backend for arrivals 'grid' "
                                        r"\(choose from highway, sumo\)$"):
        registry.get_backend("grid", capability="arrivals")


def test_missing_simulator_is_a_user_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "lanegame.adapters.sumo", None)  # not importable
    with pytest.raises(SettingError, match=r"^backend: sumo: backend needs "
                                        r"lanegame\.adapters\.sumo, which cannot be imported "
                                        r".*install lanegame\[sumo\]$"):
        registry.get_backend("sumo").load()


def test_grid_drive_batched_and_per_seed():
    road = load_road("R2")
    pol = uniform_policy(road.lanes, road.region_length, car_space(road.lanes, 5).size)
    (batch,) = registry.drive("grid", road, pol, 30, [4, 5, 6])
    assert batch.lane.shape == (30, 3)
    again = registry.get_backend("grid").drive(road, pol, 30, [4, 5, 6])[0]
    assert np.array_equal(batch.lane, again.lane)  # same seeds, same numbers
    per_seed = registry.get_backend("grid").drive(road, pol, 30, [4, 5], batched=False)
    assert [r.lane.shape for r in per_seed] == [(30, 1), (30, 1)]
