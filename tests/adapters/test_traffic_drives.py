"""Each traffic mode on each simulator it belongs to: a short drive with a sanity check of what
the mode is for (car following, speed spread, lane changes), and the wrong-simulator error of
the commands. SUMO runs in this process (one libsumo simulation per process)."""

from __future__ import annotations

import numpy as np
import pytest

from lanegame import cli
from lanegame.grid.space import Policy, car_space
from lanegame.scenarios import Road
from lanegame.traffic import parse_traffic

D = 5


def busy_road(p: float = 0.8) -> Road:
    return Road("busy", np.full((D, 5), 0.5), D, p)


def stay(lanes: int = 5) -> Policy:
    t = np.zeros((car_space(lanes, D).size, lanes, D, 3))
    t[..., 1] = 1.0
    return Policy(t, "stay")


# --------------------------------------------------------------------------- highway-env
def _highway_cars(mode: str, steps: int = 500):
    """Per step, {car: (lane, speed)} of a stay-policy drive's traffic in highway-env."""
    from highway_env.vehicle.behavior import IDMVehicle

    from lanegame.adapters.highway import HighwayOptions, HighwaySession, make_env

    env = make_env(busy_road(), HighwayOptions.from_traffic(parse_traffic(mode)))
    s = HighwaySession(env, observer=True)
    s.reset(seed=4)
    seen = []
    for _ in range(steps):
        s.act(1)
        # keyed by the car itself: holding it keeps its id from being reused
        seen.append({v: (env._lane_of(v), float(v.speed),
                         "IDMVehicle" if isinstance(v, IDMVehicle) else type(v).__name__)
                     for v in env.road.vehicles if v is not env.vehicle})
    env.close()
    return seen


def _lane_changes(seen) -> int:
    last: dict = {}
    n = 0
    for step in seen:
        for car, (lane, *_rest) in step.items():
            n += car in last and last[car] != lane
            last[car] = lane
    return n


@pytest.mark.highway
def test_highway_thesis_cars_keep_lane_and_speed():
    seen = _highway_cars("thesis", 200)
    speeds = {v[1] for step in seen for v in step.values()}
    assert speeds == {10.0} and _lane_changes(seen) == 0
    assert {v[2] for step in seen for v in step.values()} == {"_ConstantCar"}


@pytest.mark.highway
def test_highway_idm_cars_follow_and_spread():
    seen = _highway_cars("idm", 300)
    assert {v[2] for step in seen for v in step.values()} == {"IDMVehicle"}
    first = {}
    for step in seen:
        for car, (_, v, _) in step.items():
            first.setdefault(car, v)
    # the speed spread: cars enter at different speeds; IDM: some car brakes for the one ahead
    assert np.std(list(first.values())) > 0.5
    braked = any(v < first[car] - 0.5 for step in seen for car, (_, v, _) in step.items())
    assert braked and _lane_changes(seen) == 0


@pytest.mark.highway
def test_highway_mobil_cars_change_lanes():
    seen = _highway_cars("mobil", 500)
    assert _lane_changes(seen) >= 1


# --------------------------------------------------------------------------- SUMO
def _sumo_cars(mode: str, steps: int = 500):
    from lanegame.adapters.sumo import SumoOptions, SumoSession

    s = SumoSession(busy_road(), SumoOptions.from_traffic(parse_traffic(mode)))
    s.reset(seed=4)
    v = s.traci.vehicle
    seen = []
    for _ in range(steps):
        s.act(1)
        # keyed by the arrival (a parked car is reused for a later one); the lane as SUMO has
        # it, not the session's record of it
        seen.append({s._active[vid]: (4 - v.getLaneIndex(vid), v.getSpeed(vid),
                                      v.getMaxSpeed(vid))
                     for vid in s.window})
    return seen


@pytest.mark.sumo
def test_sumo_thesis_cars_keep_lane_and_speed():
    seen = _sumo_cars("thesis", 200)
    speeds = np.array([v[1] for step in seen for v in step.values()])
    assert np.allclose(speeds, 10.0) and _lane_changes(seen) == 0


@pytest.mark.sumo
def test_sumo_krauss_dawdles_with_a_speed_spread():
    seen = _sumo_cars("krauss", 300)
    top = {car: m for step in seen for car, (_, _, m) in step.items()}
    assert np.std(list(top.values())) > 0.5  # each car its own desired speed
    # sigma 0.5: drivers dawdle below their desired speed now and then
    dawdle = [s < m - 0.5 for step in seen for (_, s, m) in step.values()]
    assert np.mean(dawdle) > 0.05 and _lane_changes(seen) == 0


@pytest.mark.sumo
def test_sumo_krauss_lc_cars_change_lanes():
    seen = _sumo_cars("krauss-lc", 500)
    assert _lane_changes(seen) >= 1


@pytest.mark.sumo
@pytest.mark.parametrize("mode", ["krauss", "krauss-lc"])
def test_sumo_modes_drive_and_calibrate(mode):
    from lanegame.adapters import sumo

    opts = sumo.SumoOptions.from_traffic(parse_traffic(mode))
    rec = sumo.drive_records(busy_road(0.5), stay(), 200, 1, opts)
    assert rec.lane.shape == (200, 1)
    a, lanes = sumo.observed_arrivals(busy_road(0.5), 300, 2, opts)
    assert 0.3 < a.mean() < 0.7 and lanes.size >= a.sum()


# --------------------------------------------------------------------------- the commands
@pytest.mark.parametrize("argv, message", [
    (["evaluate", "--basis", "B", "--backend", "sumo", "--traffic", "mobil"],
     "--traffic: mobil: a highway traffic mode, not for --backend sumo"),
    (["evaluate", "--basis", "B", "--backend", "highway", "--traffic", "krauss-lc"],
     "--traffic: krauss-lc: a sumo traffic mode, not for --backend highway"),
    (["evaluate", "--basis", "B", "--traffic", "idm"],
     "--traffic: idm: a highway traffic mode, not for --backend grid"),
    (["calibrate", "--backend", "highway", "R1", "--traffic", "krauss"],
     "--traffic: krauss: a sumo traffic mode, not for --backend highway"),
    (["basis", "R1", "--demos-from", "sumo", "--traffic", "idm"],
     "--traffic: idm: a highway traffic mode, not for --backend sumo"),
])
def test_wrong_simulator_is_a_one_line_error(argv, message, tmp_path, capsys):
    code = cli.main([*argv, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
