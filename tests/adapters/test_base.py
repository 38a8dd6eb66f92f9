"""adapters.base: the one driver (drive loop, restarts, features, arrivals, policy checks) on
a toy session that replays the grid's own dynamics."""

import numpy as np
import pytest

from lanegame.adapters.base import (
    Adapter,
    GridObservation,
    check_policy,
    drive,
    observe_arrivals,
    records_features,
)
from lanegame.adapters.geometry import Geometry
from lanegame.errors import UserError
from lanegame.grid import Policy, car_space, expert_policy, simulate_road, uniform_policy
from lanegame.scenarios import load_road

L, D = 5, 5


class GridSession:
    """A toy session with the grid's dynamics: a car enters window row 1 with probability 0.5
    in a uniform lane and comes one row nearer per step. ``drive`` through it must match the
    grid simulator's rates (and rates per step are what ``drive`` promises)."""

    geometry = Geometry()
    depth = D

    def __init__(self, road, crash_ends=True):
        self.road, self.crash_ends = road, crash_ends
        self.rng = None
        self.resets = 0
        self.inserted = []

    def reset(self, seed=None, start_row=0, start_lane=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.row = start_row
        self.lane = int(self.rng.integers(L)) if start_lane is None else start_lane
        self.cars_by_row = np.full(D, -1)  # lane of the car in window row r + 1, -1 none
        self.ids = np.full(D, -1)
        self.next_id = getattr(self, "next_id", 0)
        self.resets += 1
        self._arrive()

    def _arrive(self):
        self.cars_by_row[1:] = self.cars_by_row[:-1].copy()
        self.ids[1:] = self.ids[:-1].copy()
        self.cars_by_row[0] = self.ids[0] = -1
        if self.rng.random() < 0.5:
            self.insert(int(self.rng.integers(L)), None)

    def insert(self, lane, dx):
        self.cars_by_row[0], self.ids[0] = lane, self.next_id
        self.next_id += 1
        self.inserted.append(lane)

    def observe(self):
        cars = np.zeros(L, dtype=np.int64)
        for r in range(D):
            if self.cars_by_row[r] >= 0:
                cars[self.cars_by_row[r]] = r + 1
        return GridObservation(self.lane, self.row, cars)

    def act(self, a):
        cars = self.observe().cars
        self.lane = int(np.clip(self.lane + a - 1, 0, L - 1))
        collided = bool(cars[self.lane] == D)
        self.row = (self.row + 1) % self.road.rows
        self._arrive()
        return collided, collided and self.crash_ends

    def traffic(self):
        g = self.geometry
        # window row r (1-based) is at dx = offset + (D - r + 0.5) * cell
        return [(int(self.ids[r]), int(self.cars_by_row[r]),
                 g.window_offset + (D - r - 0.5) * g.cell_length)
                for r in range(D) if self.cars_by_row[r] >= 0]


def test_drive_counts_collisions_and_spends_all_steps():
    road = load_road("R1")
    pol = uniform_policy(L, D, car_space(L, D).size)
    s = GridSession(road)
    rec = drive(s, pol, road.terrain, D, 3000, seed=5)
    assert rec.lane.shape == (3000, 1)
    n_coll = int(rec.collision.sum())
    assert n_coll > 0 and s.resets == 1 + n_coll  # each crash restarts, steps all spent
    # random policy on the grid collides with probability 0.1 per step (p/L * ...)
    grid = simulate_road(road, pol, 1, 3000, np.random.default_rng(0), record=True)
    p_grid = grid.records.collision.mean()
    se = np.sqrt(p_grid * (1 - p_grid) / 3000)
    assert abs(rec.collision.mean() - p_grid) < 5 * se + 0.01
    # lanes follow the actions and the edges clamp
    assert np.array_equal(rec.lane[:, 0], np.clip(rec.prev_lane[:, 0] + rec.action[:, 0] - 1, 0,
                                                  L - 1))


def test_drive_restart_continues_at_next_row_in_target_lane():
    road = load_road("R1")
    pol = uniform_policy(L, D, car_space(L, D).size)
    rec = drive(GridSession(road), pol, road.terrain, D, 500, seed=2)
    crash = np.flatnonzero(rec.collision[:-1, 0])
    assert crash.size > 0
    # after a crash the next decision is at the next row, from the lane the step ended in
    assert np.array_equal(rec.row[crash + 1, 0], (rec.row[crash, 0] + 1) % road.rows)
    assert np.array_equal(rec.prev_lane[crash + 1, 0], rec.lane[crash, 0])


def test_drive_deterministic():
    road = load_road("R3")
    pol = expert_policy(road.terrain, D)
    r1 = drive(GridSession(road), pol, road.terrain, D, 200, seed=9)
    r2 = drive(GridSession(road), pol, road.terrain, D, 200, seed=9)
    for f in r1.__dataclass_fields__:
        assert np.array_equal(getattr(r1, f), getattr(r2, f))


def test_records_features_match_grid_simulator():
    road = load_road("R3")
    pol = expert_policy(road.terrain, D)
    d = simulate_road(road, pol, 3, 300, np.random.default_rng(1), record=True)
    mu = records_features(d.records, road.terrain, 0.99)
    np.testing.assert_allclose(mu, d.features, atol=1e-9)
    np.testing.assert_allclose(records_features(d.records, None, 0.99), d.features, atol=1e-5)


def test_check_policy_refuses_every_misfit():
    road = load_road("road6")  # 15 rows x 5 lanes, D = 5
    ok = expert_policy(road.terrain, road.region_length)
    check_policy(road, ok)
    C = car_space(road.lanes, road.region_length).size
    bad = {
        "configs": Policy(np.full((C - 1, 5, 15, 3), 1 / 3), "configs", {}),  # car space
        "lanes": uniform_policy(4, 5, car_space(4, 5).size),
        "period": Policy(np.full((C, 5, 4, 3), 1 / 3), "period", {}),  # 4 does not divide 15
    }
    for pol in bad.values():
        with pytest.raises(UserError, match=rf"policy '{pol.name}': table .* does not fit road "
                                            r"'road6' \(15 rows x 5 lanes, region length 5\)"):
            check_policy(road, pol)


def test_observe_arrivals_counts_each_car_once_in_its_lane():
    road = load_road("R1")
    s = GridSession(road, crash_ends=False)
    arrived, lanes = observe_arrivals(s, 400, seed=3)
    assert arrived.shape == (400,) and arrived.dtype == bool
    # every car enters the window once, in the lane it was inserted in: the first insert (at
    # reset) is seen in step 0, then one step's arrival per step
    assert lanes.tolist() == s.inserted[:len(lanes)] and len(s.inserted) - len(lanes) <= 1
    assert abs(arrived.mean() - 0.5) < 0.1
    again, lanes2 = observe_arrivals(GridSession(road, crash_ends=False), 400, seed=3)
    assert np.array_equal(arrived, again) and np.array_equal(lanes, lanes2)


class ToyAdapter(Adapter):
    name = "toy"

    def __init__(self):
        self.closed = 0

    def session(self, road, options=None):
        return GridSession(road)

    def close_session(self, session):
        self.closed += 1


def test_adapter_checks_policy_and_seeds_demos_alike():
    a = ToyAdapter()
    road = load_road("R2")
    pol = expert_policy(road.terrain, D)
    feats = a.demo_features("R2", pol, 4, 100, seed=1)
    assert feats.shape == (4, L + 1) and a.closed == 1
    # each episode is drive_records with the episode's seed drawn from the demo seed
    seeds = np.random.default_rng(1).integers(0, 2**31 - 1, size=4)
    one = records_features(a.drive_records(road, pol, 100, int(seeds[2])), road.terrain)
    np.testing.assert_allclose(feats[2], one[0])
    with pytest.raises(UserError, match="does not fit road 'R2'"):
        a.drive_records(road, uniform_policy(4, 5, car_space(4, 5).size), 10, 0)
