"""adapters.geometry: the continuous road as the grid (metres -> rows and cells), the
discretiser, conflict mapping, lane maps and the arrival process."""

import numpy as np
import pytest
from scipy import stats

from lanegame.adapters.geometry import (
    ArrivalProcess,
    Geometry,
    discretise,
    grid_to_highway_lane,
    grid_to_sumo_lane,
    highway_to_grid_lane,
    resolve_conflicts,
    sumo_to_grid_lane,
    to_config,
)
from lanegame.grid import car_space

L, D, C = 5, 5, 15.0


def test_geometry_derivation():
    g = Geometry(ego_speed=30.0, traffic_speed=10.0, decision_period=1.0, window_offset=6.0)
    assert g.row_length == 30.0 and g.cell_length == 20.0
    # a new car sits in row 1 at the spawn phase
    dx = g.spawn_dx(D) - g.window_offset
    assert D - np.floor(dx / g.cell_length) == 1
    assert g.road_row(3 * 30.0 - 0.3, 5) == 3 and g.road_row(5 * 30.0, 5) == 0
    with pytest.raises(ValueError, match="exceed"):
        Geometry(ego_speed=10.0, traffic_speed=10.0)


def test_discretise_rows_and_boundaries():
    # dx = 0 -> own row D; exactly on a boundary belongs to the farther cell
    cars = discretise(2, 100.0, np.array([0, 1, 2, 3, 4]),
                      100.0 + np.array([0.0, C, 2 * C - 1e-9, 4 * C, 5 * C]), L, D, C)
    assert cars.tolist() == [5, 4, 4, 1, 0]  # 5*C is outside the window


def test_discretise_two_cars_one_lane_and_behind():
    cars = discretise(0, 0.0, np.array([1, 1, 3, 3]), np.array([50.0, 10.0, -3.0, 200.0]),
                      L, D, C)
    # the nearer car of lane 1 (dx 10 -> row 5) hides the farther one; behind/beyond ignored
    assert cars.tolist() == [0, 5, 0, 0, 0]


def test_discretise_offset_and_foreign_lanes():
    cars = discretise(0, 0.0, np.array([0, 7, -1]), np.array([6.0, 10.0, 10.0]), L, D, C,
                      offset=6.0)
    assert cars.tolist() == [5, 0, 0, 0, 0]


def test_resolve_conflicts_pushes_farther_and_drops():
    space = car_space(L, D)
    # lanes 0 and 1 share row 5, lane 2 holds row 4: lane 1 is pushed to 4, then lane 2 to 3
    out = resolve_conflicts(np.array([5, 5, 4, 0, 0]), D)
    assert out.tolist() == [5, 4, 3, 0, 0]
    # with distances the truly nearer car keeps the row
    out = resolve_conflicts(np.array([5, 5, 0, 0, 0]), D, dx=np.array([3.0, 1.0, 9, 9, 9]))
    assert out.tolist() == [4, 5, 0, 0, 0]
    # pushed beyond row 1 -> dropped
    assert resolve_conflicts(np.array([1, 1, 0, 0, 0]), D).tolist() == [1, 0, 0, 0, 0]
    reachable = np.array([3, 0, 5, 1, 0])
    assert resolve_conflicts(reachable, D).tolist() == reachable.tolist()
    assert to_config(space, reachable) == int(space.index(reachable))
    idx = to_config(space, np.array([2, 2, 2, 2, 2]))
    assert space.configs[idx].tolist() == [2, 1, 0, 0, 0]


def test_lane_maps():
    assert [grid_to_highway_lane(k, 5) for k in range(5)] == [0, 1, 2, 3, 4]
    assert [grid_to_sumo_lane(k, 5) for k in range(5)] == [4, 3, 2, 1, 0]
    for k in range(5):
        assert sumo_to_grid_lane(grid_to_sumo_lane(k, 5), 5) == k
        assert highway_to_grid_lane(grid_to_highway_lane(k, 5), 5) == k
    with pytest.raises(ValueError):
        grid_to_sumo_lane(5, 5)


def test_arrival_process_statistics():
    w = np.array([1.0, 2.0, 3.0, 0.0, 4.0])
    proc = ArrivalProcess(0.5, w)
    rng = np.random.default_rng(3)
    n = 20_000
    draws = np.array([proc.draw(rng) for _ in range(n)])
    spawned = draws >= 0
    # spawn frequency within a 99.9% binomial interval
    half = 3.3 * np.sqrt(0.25 / n)
    assert abs(spawned.mean() - 0.5) < half
    counts = np.bincount(draws[spawned], minlength=5)
    assert counts[3] == 0
    nz = w > 0
    chi2 = stats.chisquare(counts[nz], counts[nz].sum() * w[nz] / w.sum())
    assert chi2.pvalue > 1e-3
    # blocked lanes are never chosen; all blocked -> no car
    free = np.array([True, False, True, True, False])
    d2 = np.array([proc.draw(rng, free) for _ in range(2000)])
    assert set(d2[d2 >= 0].tolist()) <= {0, 2}
    assert all(proc.draw(rng, np.zeros(5, bool)) == -1 for _ in range(50))


def _discretise_numpy(ego_lane, ego_x, veh_lanes, veh_xs, lanes, depth, cell_length,
                      offset=0.0):
    """The former vectorised discretise, kept as the reference of the plain-Python one."""
    del ego_lane
    cars = np.zeros(lanes, dtype=np.int64)
    veh_lanes = np.asarray(veh_lanes, dtype=np.int64).reshape(-1)
    dx = np.asarray(veh_xs, dtype=np.float64).reshape(-1) - float(ego_x) - float(offset)
    inside = (dx >= 0) & (dx < depth * cell_length) & (veh_lanes >= 0) & (veh_lanes < lanes)
    rows = np.clip(depth - np.floor(dx[inside] / cell_length).astype(np.int64), 1, depth)
    np.maximum.at(cars, veh_lanes[inside], rows)
    return cars


def test_discretise_matches_numpy_reference_on_random_inputs():
    rng = np.random.default_rng(11)
    space = car_space(L, D)
    hits = np.zeros(D + 1, dtype=np.int64)  # rows produced, to show the inputs cover them all
    for trial in range(3000):
        n = int(rng.integers(0, 9))
        lanes = rng.integers(-1, L + 1, size=n)  # some lanes outside 0..L-1
        cell = float(rng.choice([C, 20.0, 0.1, rng.uniform(0.5, 40.0)]))
        offset = float(rng.choice([0.0, 6.0, rng.uniform(0.0, 15.0)]))
        ego_x = float(rng.choice([0.0, 100.0, rng.uniform(-1e4, 1e5)]))
        # exact cell boundaries (the window's near and far edges included), a hair either
        # side of them, and anywhere from behind the ego to beyond the window
        k = rng.integers(0, D + 2, size=n).astype(np.float64)
        dx = np.select([rng.random(n) < 0.4, rng.random(n) < 0.5],
                       [k * cell, np.nextafter(k * cell, rng.choice([-np.inf, np.inf], n))],
                       rng.uniform(-2 * cell, (D + 1) * cell, size=n))
        xs = ego_x + offset + dx
        if trial % 3 == 0:  # the offset folded into the ego's position
            ego_x, offset = ego_x + offset, 0.0
        got = discretise(0, ego_x, lanes, xs, L, D, cell, offset)
        want = _discretise_numpy(0, ego_x, lanes, xs, L, D, cell, offset)
        assert got.dtype == np.int64 and got.shape == (L,)
        assert got.tolist() == want.tolist(), (lanes, xs, ego_x, offset, cell)
        # lists in, same answer; the conflict mapping accepts every result
        assert discretise(0, ego_x, lanes.tolist(), xs.tolist(), L, D, cell,
                          offset).tolist() == want.tolist()
        assert np.array_equal(space.configs[to_config(space, got)],
                              resolve_conflicts(want, D))
        hits += np.bincount(got, minlength=D + 1)
    assert (hits > 0).all()


def test_discretise_rejects_length_mismatch_and_keeps_empty():
    with pytest.raises(ValueError, match="same length"):
        discretise(0, 0.0, np.array([0, 1]), np.array([1.0]), L, D, C)
    assert discretise(0, 0.0, np.array([], dtype=np.int64), np.array([]), L, D,
                      C).tolist() == [0] * L
