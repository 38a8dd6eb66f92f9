"""SUMO backend (libsumo): networks, lane order, discretiser with hand-placed vehicles,
collision latching, grid-consistent drives, determinism, arrivals and bad networks.

SUMO runs in this process: libsumo holds one simulation per process and every session reset
reloads it (``simulation.load``), so no state leaks between tests; ``drive_many`` starts its
own spawn workers.
"""

from __future__ import annotations

import os
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from lanegame import cli
from lanegame.adapters import sumo as S
from lanegame.adapters.geometry import grid_to_sumo_lane, sumo_to_grid_lane
from lanegame.adapters.sumo_common import POOL, sumo_home
from lanegame.errors import UserError
from lanegame.grid.simulator import expert_policy
from lanegame.grid.space import Policy, car_space, uniform_policy
from lanegame.pipeline.calibrate import estimate
from lanegame.scenarios import Road, load_road

pytestmark = pytest.mark.sumo

G = S.sumo_geometry()
D = 5


def empty_road(lanes: int = 5) -> Road:
    """A paved road without traffic (p = 0): only hand-placed cars."""
    return Road("empty", np.full((D, lanes), 0.5), D, 0.0)


def stay_policy(lanes: int = 5) -> Policy:
    t = np.zeros((car_space(lanes, D).size, lanes, D, 3))
    t[..., 1] = 1.0
    return Policy(t, "stay")


@pytest.fixture(scope="module")
def road6_net(tmp_path_factory):
    out = tmp_path_factory.mktemp("net")
    return S.write_road_net(load_road("road6"), out)


# --------------------------------------------------------------------------- lane order
def test_lane_mapping_is_mirror():
    # SUMO lane 0 is the rightmost lane, grid lane 0 (thesis lane 1) the leftmost
    assert [grid_to_sumo_lane(k, 5) for k in range(5)] == [4, 3, 2, 1, 0]
    assert [sumo_to_grid_lane(i, 5) for i in range(5)] == [4, 3, 2, 1, 0]
    assert [grid_to_sumo_lane(k, 2) for k in range(2)] == [1, 0]
    with pytest.raises(ValueError):
        grid_to_sumo_lane(5, 5)


def test_network_lane_params_follow_sumo_order(tmp_path):
    # R7's 4th row is "..###": grid lanes 1-2 paved, so SUMO lanes 3-4 (the left ones) are paved
    net = S.write_road_net(load_road("R7"), tmp_path)
    edge = next(e for e in ET.parse(net).getroot().findall("edge") if e.get("id") == "row4")
    values = {int(lane.get("index")): float(lane.find("param[@key='terrain']").get("value"))
              for lane in edge.findall("lane")}
    assert values == {0: -1.0, 1: -1.0, 2: -1.0, 3: 0.5, 4: 0.5}


# --------------------------------------------------------------------------- networks
def test_network_build_and_round_trip(road6_net):
    root = ET.parse(road6_net).getroot()
    edges = root.findall("edge")
    # netconvert sorts edges by id as text; discretise_net follows the from/to chain instead
    assert sorted(e.get("id") for e in edges) == sorted(f"row{i}" for i in range(1, 16))
    assert not [e for e in edges if e.get("function") == "internal"]  # --no-internal-links
    for e in edges:
        lanes = e.findall("lane")
        assert len(lanes) == 5
        assert all(float(lane.get("length")) == pytest.approx(G.row_length) for lane in lanes)
        assert all(lane.find("param[@key='terrain']") is not None for lane in lanes)
    road = load_road("road6")
    back = S.discretise_net(road6_net)
    np.testing.assert_array_equal(back.terrain, road.terrain)
    assert back.region_length == 5 and back.name == "road6"


def test_sumo_net_command(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.sumo_net",))
    assert cli.main(["sumo-net", "R3", "--out", str(tmp_path)]) == 0
    assert {p.name for p in tmp_path.iterdir()} == {"R3.nod.xml", "R3.edg.xml", "R3.net.xml",
                                                    "manifest.json", ".lanegame-run"}
    before = (tmp_path / "R3.net.xml").read_bytes()
    capsys.readouterr()
    assert cli.main(["sumo-net", "R3", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds a previous run" in err[0]
    assert (tmp_path / "R3.net.xml").read_bytes() == before


def _edit(net, tmp_path, old, new, count=1):
    text = net.read_text()
    assert old in text
    bad = tmp_path / "bad.net.xml"
    bad.write_text(text.replace(old, new, count))
    return bad


@pytest.mark.parametrize("old,new,needles", [
    ('<param key="terrain" value="0.5"/>', "", ["no <param", "lane row"]),
    ('<param key="terrain" value="0.5"/>', '<param key="terrain" value="paved"/>',
     ["is not a number", "edge row"]),
    ('<param key="terrain" value="0.5"/>', '<param key="terrain" value="2"/>',
     ["outside [-1, 1]"]),
])
def test_bad_net_lane_params(road6_net, tmp_path, old, new, needles):
    bad = _edit(road6_net, tmp_path, old, new)
    with pytest.raises(UserError) as exc:
        S.discretise_net(bad)
    msg = str(exc.value)
    assert msg.startswith(str(bad)) and "\n" not in msg
    for n in needles:
        assert n in msg


def test_bad_net_ragged_lanes(road6_net, tmp_path):
    root = ET.parse(road6_net).getroot()
    edge = next(e for e in root.findall("edge") if e.get("id") == "row3")
    edge.remove(edge.findall("lane")[-1])
    bad = tmp_path / "ragged.net.xml"
    ET.ElementTree(root).write(bad)
    with pytest.raises(UserError, match=r"ragged\.net\.xml: edge row3: 4 lanes, but edge row1 "
                                        r"has 5"):
        S.discretise_net(bad)


def test_bad_net_files(tmp_path, road6_net):
    with pytest.raises(UserError, match="no such file"):
        S.discretise_net(tmp_path / "missing.net.xml")
    (tmp_path / "junk.net.xml").write_text("<net><edge")
    with pytest.raises(UserError, match="not valid XML"):
        S.discretise_net(tmp_path / "junk.net.xml")
    (tmp_path / "x.net.xml").write_text("<routes/>")
    with pytest.raises(UserError, match="not a SUMO network"):
        S.discretise_net(tmp_path / "x.net.xml")
    # two edges leaving one node: not a single road
    bad = _edit(road6_net, tmp_path, 'from="n1"', 'from="n0"')
    with pytest.raises(UserError, match="one chain"):
        S.discretise_net(bad)
    # without the region_length parameter: the thesis's D = 5, or the caller's
    text = road6_net.read_text().replace('<param key="region_length" value="5"/>', "")
    (tmp_path / "nod.net.xml").write_text(text)
    assert S.discretise_net(tmp_path / "nod.net.xml").region_length == 5
    assert S.discretise_net(tmp_path / "nod.net.xml", region_length=3).region_length == 3


# --------------------------------------------------------------------------- simulation
def place(session, cars):
    """Queue hand-placed cars ``[(grid lane, dx)]`` so that they are at ``dx`` [m] ahead of the
    ego after one step, and take that step (the ego stays)."""
    x_next = session.ego_x + G.row_length
    ids = [session.add_car(lane, x_next + dx) for lane, dx in cars]
    session.advance(1)
    return ids


def row_dx(row: int, phase: float = 0.5) -> float:
    """dx [m] of a car in window row ``row`` (1 = farthest, D = the ego's own row)."""
    return G.window_offset + (D - row + phase) * G.cell_length


def test_discretiser_with_hand_placed_vehicles():
    s = S.SumoSession(empty_road(), S.SumoOptions())
    obs = s.reset(seed=3, start_lane=2)
    assert obs.lane == 2 and obs.row == 0 and not obs.cars.any()
    ids = place(s, [(0, row_dx(5)), (1, row_dx(1)), (4, row_dx(3)), (4, row_dx(2))])
    traci = S.libsumo_module()
    # SUMO numbers lanes from the right: grid lane 0 is SUMO lane 4
    assert traci.vehicle.getLaneIndex(ids[0]) == 4 and traci.vehicle.getLaneIndex(ids[2]) == 0
    obs = s.observation()
    # lane 4 shows only its nearest car (row 3 hides row 2), lanes 2-3 are empty
    np.testing.assert_array_equal(obs.cars, [5, 1, 0, 0, 3])
    assert obs.row == 1 and obs.lane == 2
    # one step later every car is one row nearer; the row-5 car has left the window
    s.advance(1)
    np.testing.assert_array_equal(s.observation().cars, [0, 2, 0, 0, 4])
    # parked on the pool edge once past the window (it waits there for a later arrival)
    assert traci.vehicle.getRoadID(ids[0]) == POOL and ids[0] not in s.window
    # moveTo a car to a cell boundary: dx exactly at a row's near edge belongs to that row
    traci.vehicle.moveTo(ids[1], traci.vehicle.getLaneID(ids[1]),
                         s.ego_x + G.window_offset + 1 * G.cell_length)
    s._read()
    np.testing.assert_array_equal(s.observation().cars, [0, 4, 0, 0, 4])


def test_collision_latches_until_consumed():
    s = S.SumoSession(empty_road(), S.SumoOptions())
    s.reset(seed=1, start_lane=2)
    place(s, [(2, row_dx(5))])
    assert s.observation().cars[2] == 5 and not s.collided
    traci = S.libsumo_module()
    s.advance(1)  # stay: the ego runs into the car
    assert S.EGO in traci.simulation.getCollidingVehiclesIDList()
    assert s.collided
    s.advance(1)
    assert S.EGO not in traci.simulation.getCollidingVehiclesIDList()  # SUMO forgot it
    assert s.collided  # the latch did not
    assert s.consume_collision() is True
    assert s.consume_collision() is False and not s.collided


@pytest.mark.parametrize("car_lane,action,collides", [
    (2, 0, False),  # dodge left
    (2, 2, False),  # dodge right
    (1, 0, True),  # change into the car's lane
    (3, 1, False),  # stay beside it
])
def test_collision_depends_on_the_lane_the_step_ends_in(car_lane, action, collides):
    s = S.SumoSession(empty_road(), S.SumoOptions())
    s.reset(seed=2, start_lane=2)
    place(s, [(car_lane, row_dx(5))])
    obs, collided, done = s.step(action)
    assert collided is collides and not done
    assert obs.lane == 2 + action - 1


def test_drive_matches_grid_collision_rule():
    # a random policy on R1: a step collides exactly when the observed row-D car is in the
    # lane the step ends in (the grid's rule, docs/model.md section 1, step 4)
    road = load_road("R1")
    space = car_space(5, D)
    rec = S.drive_records(road, uniform_policy(5, D, space.size), 400, seed=5)
    cfg = space.configs[rec.config[:, 0]]
    predicted = cfg[np.arange(400), rec.lane[:, 0]] == D
    np.testing.assert_array_equal(rec.collision[:, 0], predicted)
    assert 10 < predicted.sum() < 100
    assert rec.lane.shape == (400, 1)
    np.testing.assert_array_equal(rec.row[:, 0], np.arange(400) % 5)


def test_determinism():
    road = load_road("road6")
    pol = expert_policy(road.terrain, road.region_length)
    a = S.drive_records(road, pol, 150, seed=11)
    b = S.drive_records(road, pol, 150, seed=11)
    c = S.drive_records(road, pol, 150, seed=12)
    for f in a.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert not np.array_equal(a.config, c.config)


def test_demo_features_and_drive_many():
    road = load_road("R3")
    pol = expert_policy(road.terrain, road.region_length)
    mu = S.demo_features(road, pol, 2, 60, seed=0)
    assert mu.shape == (2, 6)
    seeds = [4, 9]
    many = S.drive_many(road, pol, 60, seeds, workers=2)
    for s, rec in zip(seeds, many, strict=True):
        np.testing.assert_array_equal(rec.config, S.drive_records(road, pol, 60, s).config)
        np.testing.assert_array_equal(rec.collision, S.drive_records(road, pol, 60, s).collision)


@pytest.mark.parametrize("sigma,lane_changes", [(0.0, False), (0.9, True)])
def test_traffic_options_reach_sumo(sigma, lane_changes):
    s = S.SumoSession(load_road("R1"), S.SumoOptions(sigma=sigma,
                                                     traffic_lane_changes=lane_changes))
    s.reset(seed=5)
    traci = S.libsumo_module()
    speeds, modes = [], set()
    for _ in range(30):
        s.advance(1)
        for vid in s.window:
            speeds.append(traci.vehicle.getSpeed(vid))
            modes.add(traci.vehicle.getLaneChangeMode(vid))
    assert traci.vehicle.getLaneChangeMode(S.EGO) == 0
    assert traci.vehicle.getSpeedMode(S.EGO) == S.EGO_SPEED_MODE
    if sigma == 0:  # perfect drivers keep the traffic speed exactly
        assert np.allclose(speeds, G.traffic_speed) and modes == {0}
    else:  # Krauss dawdling slows some cars; SUMO's default lane-change mode is kept
        assert min(speeds) < G.traffic_speed - 0.5 and 0 not in modes


def test_traffic_options_run():
    # driver imperfection and traffic lane changes (SUMO's own models) still give a drive
    road = load_road("R1")
    opts = S.SumoOptions(sigma=0.5, traffic_lane_changes=True)
    rec = S.drive_records(road, expert_policy(road.terrain, D), 100, seed=1, options=opts)
    assert rec.collision.shape == (100, 1)
    with pytest.raises(UserError, match="sigma"):
        S.SumoOptions(sigma=2.0)


def test_calibration_recovers_spawn_probability():
    # traffic generated with p = 0.3 and skewed lane weights; the MLE's 95% intervals cover them
    w = np.array([0.4, 0.3, 0.1, 0.1, 0.1])
    road = load_road("R1").with_traffic(0.3, w)
    arrived, lanes = S.observed_arrivals(road, 800, seed=7)
    assert arrived.shape == (800,) and lanes.size == arrived.sum()
    est = estimate(arrived, lanes, 5)
    lo, hi = est["spawn_ci95"]
    assert lo <= 0.3 <= hi and hi - lo < 0.08
    for wl, (lo, hi) in zip(w, est["lane_weights_ci95"], strict=True):
        assert lo <= wl <= hi
    assert est["lane_weights"][0] > est["lane_weights"][2]  # the skew is seen


# --------------------------------------------------------------------------- recycled cars
def _window_log(s, steps: int) -> list:
    """Per step, the window's cars as SUMO has them: sorted (grid lane, dx, speed, accel)."""
    v = s.traci.vehicle
    out = []
    for _ in range(steps):
        s.act(1)
        out.append(sorted((s.lanes - 1 - v.getLaneIndex(vid), v.getLanePosition(vid) - s.ego_x,
                           v.getSpeed(vid), v.getAcceleration(vid)) for vid in s.window))
    return out


def test_recycling_changes_nothing_on_thesis_traffic():
    # the same drive with every arrival a new vehicle (no parking slots: passed cars are
    # removed, as before the pool) and with passed cars recycled: the same cars, bit for bit
    road = load_road("road6")
    s = S.SumoSession(road, S.SumoOptions())
    s.reset(seed=8)
    recycled = _window_log(s, 300)
    assert len(s._slot) < 12 < s._arrival  # the pool was used: few vehicles, many arrivals
    s.reset(seed=8)
    s._pool_slots = 0  # every arrival is added, every passed car removed
    added = _window_log(s, 300)
    assert not s._slot and not s._pool
    assert recycled == added


@pytest.mark.parametrize("mode", ["thesis", "krauss"])
def test_a_recycled_car_is_a_new_car(mode):
    # each arrival, the step it appears: at the spawn point of the window's far edge, at its
    # own desired speed, no acceleration, in its lane on the road -- whether SUMO inserted it
    # (vehicle.add) or a parked car was moved there
    from lanegame.traffic import parse_traffic

    s = S.SumoSession(load_road("R1"), S.SumoOptions.from_traffic(parse_traffic(mode)))
    s.reset(seed=2)
    v = s.traci.vehicle
    seen, kinds = set(), {True: 0, False: 0}
    for _ in range(300):
        parked = set(s._pool)
        s.act(1)
        for vid, (lane, dx) in s.window.items():
            if s._active[vid] in seen:
                continue
            seen.add(s._active[vid])
            if len(seen) == 1:  # the reset's arrival is first seen a step after it entered
                continue
            kinds[vid in parked] += 1
            assert v.getRoadID(vid) == S.EDGE and s.lanes - 1 - v.getLaneIndex(vid) == lane
            assert v.getLanePosition(vid) - s.ego_x == pytest.approx(s._spawn_dx, abs=1e-9)
            assert dx == v.getLanePosition(vid) - s.ego_x  # the session sees what SUMO has
            assert v.getSpeed(vid) == v.getMaxSpeed(vid) and v.getAcceleration(vid) == 0.0
            if mode == "thesis":
                assert v.getSpeed(vid) == G.traffic_speed
    assert kinds[True] > 50 and kinds[False] >= 3


def test_arrivals_under_recycling_are_the_grids():
    # the grid's arrival process (docs/model.md section 1.2, step 2): one Bernoulli(p) draw
    # per step, the lane from w, independent across steps. An observer at the window's far
    # edge, 4,000 steps of recycled cars, against those exact laws (fixed seed)
    from scipy import stats

    w = np.array([0.4, 0.3, 0.1, 0.1, 0.1])
    road = load_road("R1").with_traffic(0.5, w)
    n = 4000
    arrived, lanes = S.observed_arrivals(road, n, seed=13)
    s = S.session(road)
    assert len(s._slot) < 15 and lanes.size > 1500  # a handful of vehicles did it all
    assert stats.binomtest(int(arrived.sum()), n, 0.5).pvalue > 1e-3
    counts = np.bincount(lanes, minlength=5)
    assert stats.chisquare(counts, w * counts.sum()).pvalue > 1e-3
    # independence of consecutive steps (2 x 2 table of arrival at t and at t + 1), and of
    # the lanes of consecutive arrivals (5 x 5)
    a = arrived.astype(int)
    table = np.zeros((2, 2))
    np.add.at(table, (a[:-1], a[1:]), 1)
    assert stats.chi2_contingency(table).pvalue > 1e-3
    pairs = np.zeros((5, 5))
    np.add.at(pairs, (lanes[:-1], lanes[1:]), 1)
    assert stats.chi2_contingency(pairs).pvalue > 1e-3
    # and they are the very draws of ArrivalProcess on the session's stream (reset: the SUMO
    # seed and the start lane, then two uniforms per step): no arrival lost, added or moved
    from lanegame.adapters.geometry import ArrivalProcess
    from lanegame.seeds import draw_seed, generator

    rng = generator(13)
    draw_seed(rng)
    rng.integers(5)
    process = ArrivalProcess.from_road(road)
    drawn = [process.draw(rng) for _ in range(n + 1)]  # the reset's arrival, then each step's
    np.testing.assert_array_equal(lanes, [k for k in drawn if k >= 0])


def test_a_restart_continues_the_arrivals_stream():
    # the arrivals draw their uniforms ahead in blocks; a restart (reset without a seed)
    # still continues the session's stream right after the ones used, as if each step had
    # drawn its own two: the restart's SUMO seed and start lane are the next draws
    from lanegame.seeds import draw_seed, generator

    s = S.SumoSession(load_road("R1"), S.SumoOptions())
    s.reset(seed=5)
    for _ in range(37):
        s.act(1)
    obs = s.reset()
    rng = generator(5)
    draw_seed(rng)
    rng.integers(5)
    rng.random(2 * 38)  # the reset's arrival and 37 steps'
    draw_seed(rng)
    assert obs.lane == int(rng.integers(5))
    rng.random(2)  # the restart's own first arrival
    s._sync_rng()  # back from the block drawn ahead to the uniforms used
    assert s.rng.random() == rng.random()


@pytest.mark.parametrize("mode", ["thesis", "krauss-lc"])
def test_the_one_pass_read_is_the_window_recomputed(mode, monkeypatch):
    # _read's one pass over the cars keeps the observation and the next arrival's blocked
    # lanes; at every decision they must be what the window gives when recomputed from
    # scratch (window_state; _spawn's test over every car in the window), recycled cars,
    # shifts back to the edge's start, lane-changing traffic and SUMO's own insertion test
    # included
    from lanegame.adapters.sumo_common import window_state
    from lanegame.traffic import parse_traffic

    s = S.SumoSession(load_road("road6"), S.SumoOptions.from_traffic(parse_traffic(mode)))
    monkeypatch.setattr(s, "_wrap_at", s.ego_x + 40 * G.row_length)  # a shift back within
    s.reset(seed=3)
    blocked_steps = shifts = 0
    cell = G.cell_length - 1e-9
    for t in range(400):
        lane, row, cars, dx = s.decision_state()
        assert (cars, dx) == window_state(s) and (lane, row) == (s.ego_lane, s.row)
        x_new = s.ego_x + G.row_length + s._spawn_dx
        fresh = sorted(k for k, d in s.window.values()
                       if abs(s.ego_x + d + s._traffic_step - x_new) < cell)
        assert x_new == s._spawn_at and sorted(s._blocked) == fresh
        blocked_steps += bool(fresh)
        before = s.ego_x
        if t % 7 == 0:  # a car on the entry spot of the step after next: a lane blocked
            s.insert(t % 5, 2 * G.row_length + s._spawn_dx - s._traffic_step)
        s.act([0, 1, 2][t % 3])
        shifts += s.ego_x < before
    assert shifts >= 1 and s._arrival > 100 and blocked_steps > 20


def test_blocked_insertion_is_dropped_not_queried():
    # two cars on one spot: SUMO keeps the second pending; the session removes it without
    # ever querying it (querying a pending vehicle returns garbage or crashes libsumo)
    s = S.SumoSession(empty_road(), S.SumoOptions())
    s.reset(seed=4, start_lane=1)
    ids = place(s, [(3, row_dx(2)), (3, row_dx(2))])
    traci = S.libsumo_module()
    present = traci.vehicle.getIDList()
    assert ids[0] in present and ids[1] not in present
    assert ids[1] not in traci.simulation.getPendingVehicles()
    assert list(s.window) == [ids[0]]
    np.testing.assert_array_equal(s.observation().cars, [0, 0, 0, 2, 0])


def test_user_net_with_internal_links(road6_net, tmp_path):
    # a user's own network built with netconvert's defaults (internal junction lanes kept)
    import sumolib

    stem = road6_net.parent / "road6"
    out = tmp_path / "user.net.xml"
    subprocess.run([sumolib.checkBinary("netconvert"), "-n", f"{stem}.nod.xml", "-e",
                    f"{stem}.edg.xml", "-o", str(out)], check=True, capture_output=True,
                   env={**os.environ, "SUMO_HOME": sumo_home()})
    assert 'function="internal"' in out.read_text()
    road = S.discretise_net(out, spawn_probability=0.25)
    np.testing.assert_array_equal(road.terrain, load_road("road6").terrain)
    assert road.name == "user" and road.spawn_probability == 0.25


def test_roads_by_name_or_net_and_policy_checks(road6_net):
    # a road name and the road's own SUMO network drive identically
    pol = expert_policy(load_road("road6").terrain, D)
    a = S.drive_records("road6", pol, 40, seed=3)
    b = S.drive_records(str(road6_net), pol, 40, seed=3)
    np.testing.assert_array_equal(a.config, b.config)
    np.testing.assert_array_equal(a.terrain, b.terrain)
    with pytest.raises(UserError, match="does not fit road"):
        S.drive_records("R1", pol, 10, seed=0)  # a 15-row policy cannot drive a 5-row road
    with pytest.raises(UserError, match="does not fit road"):
        S.drive_records("R1", uniform_policy(4, D, car_space(4, D).size), 10, seed=0)


def test_a_net_file_is_a_road_everywhere(road6_net, tmp_path, capsys, monkeypatch):
    """A ``.net.xml`` is accepted wherever a road is: ``load_road``, ``resolve_roads`` (so every
    command's road arguments) and ``lanegame roads``; a broken one is a one-line error."""
    from lanegame.scenarios import resolve_roads

    road = load_road("road6")
    for got in (load_road(str(road6_net)), resolve_roads([str(road6_net)])[0]):
        np.testing.assert_array_equal(got.terrain, road.terrain)
        assert (got.region_length, got.spawn_probability) == (5, 0.5)
        assert got.source == str(road6_net)
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.roads",))
    assert cli.main(["roads", str(road6_net)]) == 0
    assert "road6" in capsys.readouterr().out
    bad = tmp_path / "bad.net.xml"
    bad.write_text('name = "toml, not xml"\n')
    assert cli.main(["roads", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and "not valid XML" in err[0]
