"""SUMO backend through libsumo: the simulation session of the thesis road and the drives.

**Simulation** (thesis road, docs/model.md section 1, in continuous space;
``geometry.Geometry``).
One libsumo simulation per process (libsumo allows one); episodes are reset with
``simulation.load`` on a private straight ``L``-lane edge (the terrain is read from the road by
row, as on the grid; the edge only carries the traffic dynamics). Options passed to SUMO:
``--seed``, ``--collision.action warn`` (collisions are reported and the drive goes on, as on
the grid; the adapter latches the ego's flag because SUMO reports a collision only in the step
it happens), ``--collision.mingap-factor 0`` (a collision is a physical overlap),
``--time-to-teleport -1`` and ``--step-length = Geometry.decision_period`` (one SUMO step per
decision). The ego: lane-change mode 0, speed mode 32 (every speed check off: no safe-gap
braking, so it runs into a car as the grid agent does) and a fixed speed; both are re-applied
after every load. Traffic: cars drive SUMO's Krauss car following at ``traffic_speed``
(driver imperfection ``sigma`` optional), lane changes off (mode 0) unless asked for, and
arrive by the grid's process (``geometry.ArrivalProcess``) at the far edge of the window; a car
leaves the road once it has passed the window's near edge (the grid's car leaves after row D).

**Recycled cars.** A car that leaves is not removed: it is moved (``moveTo``) onto its slot of
the pool edge behind the driving edge (:func:`~lanegame.adapters.sumo_common.drive_net`: a
crawling speed limit, no lane changes), and a later arrival is a parked car moved back onto
the road at the arrival's spot with the arrival's speed (``setPreviousSpeed``, no acceleration),
right after the step in which ``vehicle.add`` would have inserted a new one; SUMO's own
insertion test decides first unless the traffic is on the cell lattice (thesis traffic, where
the free-lane test is exact). Both moves change edges, so SUMO re-sorts the lanes (a move along
its own lane would not). The arrivals are the same draws as before, a recycled car is where and
as fast as a new one would be, and with thesis traffic every drive is the same to the bit;
``vehicle.add`` runs only while the pool is empty (a move and a speed cost a fraction of a
removal and an addition: ``benchmarks/bench_sumo.py``). ``traffic()`` names a car by its arrival's
number, so an observer sees a recycled car as the new arrival it is. The hot path calls
libsumo's compiled functions directly and reads one getter per car (its position; its lane
too when traffic changes lanes, else the lane it was placed in, which SUMO cannot change).
Geometry: :func:`sumo_geometry` (``geometry.Geometry`` with the window offset that makes a row-D
car level with the ego after the step). Cars are queued with ``vehicle.add`` and inserted by
SUMO at the end of the next step; a vehicle is queried only once ``vehicle.getIDList`` lists
it (querying a vehicle still pending insertion returns garbage or crashes libsumo), and an
insertion SUMO could not make is dropped. Near the end of the driving edge every vehicle is
moved back by the same distance (``moveTo``), so drives of any length fit on one edge.

The ego's lane change is applied with ``vehicle.moveTo`` to the clipped target lane at its
current position, before the step. ``vehicle.changeLane`` is not used because SUMO executes a
requested change after the step's movement phase (``MSNet::simulationStep``: movements, collision
check, then lane changes); a dodge would then still collide in the old lane, which the grid's
step (the collision depends on the lane the step ends in) does not do.

The drives, demonstrations and observed arrivals are the shared driver's
(:class:`lanegame.adapters.base.Adapter`) on the process's :class:`SumoSession`.

The backend is three modules: this one (the session of the thesis road, the session factory
and the adapter), :mod:`lanegame.adapters.sumo_scenario` (a user's own scenario driven as it
is) and :mod:`lanegame.adapters.sumo_common` (what both share: the options, the SUMO tooling,
the road networks, the ego's vehicle type and the window observation). The names a user of the
backend needs are all importable from here.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np

from ..road import Road, RoadKind
from ..scenarios.net import TERRAIN_PARAM, discretise_net, grid_to_sumo_lane
from ..seeds import draw_seed, generator, speed_generator
from ..traffic import car_speed
from .base import Adapter, GridObservation
from .geometry import ArrivalProcess
from .sumo_common import (
    ACTIVE,
    CAR_TYPE,
    EDGE,
    EGO,
    EGO_LANE_CHANGE_MODE,
    EGO_SPEED_MODE,
    EGO_TYPE,
    POOL,
    POOL_SLOT,
    ROUTE,
    SumoOptions,
    add_ego_type,
    drive_net,
    libsumo_module,
    sumo_geometry,
    window_observation,
    write_road_net,
)
from .sumo_scenario import ScenarioSession

__all__ = [
    "ADAPTER",
    "EGO",
    "EGO_LANE_CHANGE_MODE",
    "EGO_SPEED_MODE",
    "TERRAIN_PARAM",
    "ScenarioSession",
    "SumoOptions",
    "SumoSession",
    "demo_features",
    "discretise_net",
    "drive_many",
    "drive_records",
    "observed_arrivals",
    "session",
    "sumo_geometry",
    "traffic_options",
    "write_road_net",
]


class SumoSession:
    """One libsumo simulation of the thesis road (a :class:`lanegame.adapters.base.Session`).

    libsumo holds one simulation per process: the first session starts it, later ones (and
    every :meth:`reset`) reload it. Lanes in and out are grid lanes (0 = leftmost).
    """

    def __init__(self, road: Road, options: SumoOptions | None = None):
        self.road = road
        self.options = options or SumoOptions()
        self.geometry = g = self.options.geometry
        # geometry constants, read every step (Geometry's derived values are properties)
        self._cell = g.cell_length
        self._offset = g.window_offset
        self._row_length = g.row_length
        self._spawn_dx = g.spawn_dx(road.region_length)
        self._traffic_step = g.traffic_speed * g.decision_period
        self._traffic_speed = repr(float(g.traffic_speed))
        self._wrap_at = self.options.edge_length - 3 * g.row_length - self._spawn_dx
        self._sumo_lane = [str(grid_to_sumo_lane(k, road.lanes)) for k in range(road.lanes)]
        self._rows = road.rows
        self.lanes = road.lanes
        self.depth = road.region_length
        self.arrivals = ArrivalProcess.from_road(road)
        self.net = drive_net(self.lanes, self.options)
        self.traci = libsumo_module()
        self.rng = generator(0)
        # traffic speeds from a generator of their own: the arrivals' stream stays the same
        self._speed_rng = generator(0)
        self._speeds: dict[str, float] = {}  # queued car -> its speed (speed spread only)
        # the arrivals keep SUMO's own state free of traffic that has left the grid's world
        # yet cost no vehicle.add/remove: a car that passed the window waits on the pool edge
        # and is moved onto the road for a later arrival (docstring of _recycle)
        self._pool: deque[str] = deque()  # parked cars, first parked first reused
        self._slot: dict[str, tuple[str, float]] = {}  # car -> its parking slot (lane, pos)
        self._pending: tuple[int, float, float] | None = None  # recycled arrival (lane, x, v)
        self._pool_lane = [f"{POOL}_{k}" for k in range(road.lanes)]
        self._pool_slots = int(self.options.edge_length // POOL_SLOT) * road.lanes
        self._road_lane = [f"{EDGE}_{k}" for k in range(road.lanes)]  # by SUMO lane index
        # thesis traffic (perfect drivers, one speed, no lane changes) stays on the cell
        # lattice, where the free-lane test of _spawn is exact; otherwise a recycled arrival
        # also passes SUMO's own insertion test (_insertion_blocked)
        o = self.options
        self._lattice = o.sigma == 0 and o.speed_spread == 0 and not o.traffic_lane_changes
        self._arrival = 0  # arrivals so far: the identity traffic() shows an observer
        # a traffic car's grid lane, kept when lane changes are off (SUMO cannot change it
        # then), so the hot loop reads only its position
        self._lane: dict[str, int] = {}
        # the arrivals' uniforms, drawn ahead in blocks of self.rng's own stream (the same
        # numbers as two rng.random() per step); _sync_rng rewinds to the ones used
        self._uniforms: list[float] = []
        self._used = 0
        self._rng_state: Any = None  # the bit generator's state before the block
        self._bind()
        self._collided = False
        self._counter = 0
        self.row = 0
        self.ego_x = 0.0
        self.ego_lane = 0
        self.window: dict[str, tuple[int, float]] = {}  # id -> (grid lane, dx) in the window
        # what _read computes in its one pass over the cars besides the window: the
        # observation (window_state's lists) and the lanes whose entry spot the next step's
        # arrival would find taken (_spawn's test, for an entry spot at _spawn_at [m])
        self._cars: list[int] = [0] * self.lanes
        self._dx: list[float] = [math.inf] * self.lanes
        self._blocked: list[int] = []
        self._spawn_at = math.nan  # none predicted (NaN equals no entry spot)
        self._queued: list[str] = []  # added, pending insertion (never queried)
        # traffic cars on the road (ordered: determinism) -> their arrival number
        self._active: dict[str, int] = {}
        ACTIVE["session"] = self

    # -- low level
    def _bind(self) -> None:
        """The libsumo calls of the hot path, bound once: the compiled functions themselves
        (``libsumo._libsumo``) where the package has them, so no Python wrapper runs per
        call (libsumo's ``simulationStep`` wrapper also runs the TraCI step listeners, which
        lanegame never registers)."""
        t = self.traci
        c = getattr(t, "_libsumo", None)
        if c is not None and hasattr(c, "simulation_step"):
            self._sim_step = c.simulation_step
            self._position = c.vehicle_getLanePosition
            self._index = c.vehicle_getLaneIndex
            self._colliding = c.simulation_getCollidingVehiclesIDList
            self._move = c.vehicle_moveTo
            self._previous_speed = c.vehicle_setPreviousSpeed
        else:  # pragma: no cover - a libsumo without its compiled module exposed
            self._sim_step = t.simulationStep
            self._position = t.vehicle.getLanePosition
            self._index = t.vehicle.getLaneIndex
            self._colliding = t.simulation.getCollidingVehiclesIDList
            self._move = t.vehicle.moveTo
            self._previous_speed = t.vehicle.setPreviousSpeed

    def _load(self, seed: int) -> None:
        args = self.options.sumo_args(self.net, seed)
        t = self.traci
        if ACTIVE["started"] and t.isLoaded():
            t.load(args)
        else:  # first simulation of this process (or someone closed it)
            t.start(["sumo", *args])
            ACTIVE["started"] = True
        o, g = self.options, self.geometry
        t.route.add(ROUTE, [EDGE, POOL])  # the pool edge is on the route: moveTo needs it
        add_ego_type(t, g.ego_speed, o.car_length)
        t.vehicletype.copy("DEFAULT_VEHTYPE", CAR_TYPE)
        # with a speed spread each car gets its own maximum after insertion; the type's must
        # admit the fastest departure (traffic.car_speed clips at 1.5 x traffic_speed)
        t.vehicletype.setMaxSpeed(CAR_TYPE, g.traffic_speed * (1.5 if o.speed_spread else 1.0))
        t.vehicletype.setLength(CAR_TYPE, o.car_length)
        t.vehicletype.setMinGap(CAR_TYPE, o.traffic_min_gap)
        t.vehicletype.setTau(CAR_TYPE, o.traffic_tau)
        t.vehicletype.setImperfection(CAR_TYPE, o.sigma)
        t.vehicletype.setSpeedFactor(CAR_TYPE, 1.0)
        t.vehicletype.setSpeedDeviation(CAR_TYPE, 0.0)

    def _lane_id(self, grid_lane: int) -> str:
        return f"{EDGE}_{grid_to_sumo_lane(grid_lane, self.lanes)}"

    def add_car(self, grid_lane: int, x: float) -> str:
        """Queue a new traffic car at ``x`` [m] on the driving edge in ``grid_lane``; SUMO
        inserts it at the end of the next simulation step (it is pending until then)."""
        t = self.traci
        vid = f"c{self._counter}"
        self._counter += 1
        speed = self._traffic_speed
        if self.options.speed_spread:
            v = car_speed(self.geometry, self.options.speed_spread, self._speed_rng)
            self._speeds[vid] = v
            speed = repr(v)
        t.vehicle.add(vid, ROUTE, typeID=CAR_TYPE, departLane=self._sumo_lane[grid_lane],
                      departPos=repr(float(x)), departSpeed=speed)
        self._queued.append(vid)
        self._lane[vid] = grid_lane
        n = len(self._slot)
        if n < self._pool_slots:  # its own parking slot (a car beyond them is removed)
            self._slot[vid] = (self._pool_lane[n % self.lanes], (n // self.lanes + 0.5) * POOL_SLOT)
        return vid

    def _simulation_step(self) -> None:
        t = self.traci
        self._sim_step(0.0)
        if EGO in self._colliding():
            self._collided = True  # latched until consume_collision()
        if self._queued:
            present = set(t.vehicle.getIDList())
            for vid in self._queued:
                if vid not in present:  # still pending (blocked insertion): never query it
                    t.vehicle.remove(vid)
                    continue
                if vid != EGO:
                    if not self.options.traffic_lane_changes:
                        t.vehicle.setLaneChangeMode(vid, 0)
                    if vid in self._speeds:  # its own desired speed (the type's is the mean)
                        t.vehicle.setMaxSpeed(vid, self._speeds.pop(vid))
                    self._active[vid] = self._arrival
                    self._arrival += 1
            self._queued = []
            self._speeds.clear()

    def _read(self) -> None:
        """Ego state and the window (grid lane, dx) of every active traffic car; a car that has
        passed the window's near edge is parked on the pool edge, and this step's recycled
        arrival (if any) is placed.

        One pass over the cars also computes what the next decision reads of them: the
        observation (the arithmetic of :func:`~lanegame.adapters.sumo_common.window_state`,
        operation for operation, kept for :meth:`decision_state`) and the lanes whose entry
        spot the next arrival finds taken (:meth:`_spawn`'s test, used when the entry spot is
        the one predicted here)."""
        position = self._position
        ego_x = self.ego_x = position(EGO)
        # the ego's lane is the one moveTo put it in (lane-change mode 0: SUMO never moves it)
        window = {}
        # a car that has passed the window's near edge has left the grid's world (the step
        # in which it could collide is over); taking it off the road now keeps a later lane
        # change of the ego from landing on it. One getter per car (two when traffic changes
        # lanes): under libsumo plain getters cost less than a subscription (measured:
        # subscribing a car costs ~8 getter calls; benchmarks/bench_sumo.py)
        near = self._offset
        active = self._active
        # a car's lane: the one it was placed in when traffic keeps its lanes (SUMO cannot
        # change it then), else read (sumo_to_grid_lane of its lane index, inlined)
        lanes = None if self.options.traffic_lane_changes else self._lane
        index, last = self._index, self.lanes - 1
        L, D, cell = self.lanes, self.depth, self._cell
        top = D * cell
        cars = [0] * L
        nearest = [math.inf] * L
        floor = math.floor
        # the next step's entry spot (advance's ego_x_next + spawn_dx) and _spawn's test
        spawn_at = ego_x + self._row_length + self._spawn_dx
        step, half = self._traffic_step, cell - 1e-9
        blocked = []
        for vid in list(active):
            dx = position(vid) - ego_x
            if dx < near:
                del active[vid]
                self._park(vid)
                continue
            lane = lanes[vid] if lanes is not None else last - index(vid)
            window[vid] = (lane, dx)
            d = dx - near  # window_state: the nearest car per lane and its distance
            if 0.0 <= d < top and 0 <= lane < L:  # NaN fails both comparisons: ignored
                row = D - floor(d / cell)
                if row < 1:  # the far edge: d a hair below top can round to a quotient of D
                    row = 1
                if row > cars[lane]:
                    cars[lane] = row
                if d < nearest[lane]:
                    nearest[lane] = d
            if abs(ego_x + dx + step - spawn_at) < half:  # _spawn: predicted after the step
                blocked.append(lane)
        self.window = window
        self._cars, self._dx, self._blocked, self._spawn_at = cars, nearest, blocked, spawn_at
        pending = self._pending
        if pending is not None:
            self._pending = None
            if self._recycle(*pending):
                self._see(pending[0], pending[1] - ego_x)

    def _see(self, lane: int, dx: float) -> None:
        """Add one car of the window, ``(lane, dx)``, to what :meth:`_read`'s pass computed
        (the same arithmetic as its loop): the car :meth:`_recycle` placed after it."""
        D, cell = self.depth, self._cell
        d = dx - self._offset
        if 0.0 <= d < D * cell and 0 <= lane < self.lanes:
            row = max(D - math.floor(d / cell), 1)
            if row > self._cars[lane]:
                self._cars[lane] = row
            if d < self._dx[lane]:
                self._dx[lane] = d
        if abs(self.ego_x + dx + self._traffic_step - self._spawn_at) < cell - 1e-9:
            self._blocked.append(lane)

    def _park(self, vid: str) -> None:
        """Take a passed car off the road: onto its slot of the pool edge (a different edge,
        so SUMO re-sorts its lanes), or removed when it has none."""
        slot = self._slot.get(vid)
        if slot is None:
            self.traci.vehicle.remove(vid)
            return
        self._move(vid, *slot, 0)  # 0: libsumo's MOVE_AUTOMATIC, moveTo's default
        self._pool.append(vid)

    def _recycle(self, lane: int, x: float, speed: float) -> bool:
        """Place this step's arrival, drawn by :meth:`_spawn` before the step, with a parked
        car: ``moveTo`` its lane at ``x`` [m] and its speed set (``setPreviousSpeed``: the
        speed it drives from, no acceleration; its car following stays SUMO's), which is what
        ``vehicle.add`` would have inserted at the end of the step (a new car's departure
        position and speed). Unless the traffic is on the cell lattice, SUMO's own insertion
        test decides first (:meth:`_insertion_blocked`); a blocked arrival is dropped, as a
        blocked insertion is. Returns whether the car was placed."""
        if not self._lattice and self._insertion_blocked(lane, x, speed):
            return False
        vid = self._pool.popleft()
        self._move(vid, self._road_lane[self.lanes - 1 - lane], x, 0)
        self._previous_speed(vid, speed, 0.0)
        if self.options.speed_spread:
            self.traci.vehicle.setMaxSpeed(vid, speed)
        self._lane[vid] = lane
        self._active[vid] = self._arrival
        self._arrival += 1
        self.window[vid] = (lane, x - self.ego_x)
        return True

    def _insertion_blocked(self, lane: int, x: float, speed: float) -> bool:
        """SUMO's insertion test for a car at ``x`` [m] in grid ``lane`` driving ``speed``:
        the nearest car behind it in that lane needs its secure gap (``getSecureGap``, the
        car-following model's) to the new car's back; a car ahead (none in practice: every
        car approaches the ego) needs a car length and the standstill gap."""
        o = self.options
        behind, gap_behind = None, math.inf
        ego_x = self.ego_x
        for vid, (k, dx) in self.window.items():
            if k != lane:
                continue
            d = x - (ego_x + dx)  # centre to centre, positive: the car is behind
            if d <= 0:
                if -d < o.car_length + o.traffic_min_gap:
                    return True
            elif d < gap_behind:
                behind, gap_behind = vid, d
        if behind is None:
            return False
        v = self.traci.vehicle
        gap = gap_behind - o.car_length - o.traffic_min_gap  # follower's front to new back
        need = v.getSecureGap(behind, v.getSpeed(behind), speed, v.getDecel(behind))
        return gap < need

    def observation(self) -> GridObservation:
        """The grid observation ``(lane, row, c)`` now (:func:`window_observation`)."""
        return window_observation(self)

    def decision_state(self) -> tuple[int, int, list[int], list[float]]:
        """:meth:`observation` as plain lists (:class:`lanegame.adapters.base.Session`), as
        :meth:`_read` computed them after the step."""
        return self.ego_lane, self.row, self._cars, self._dx

    def _spawn(self, ego_x_next: float) -> int:
        """Draw this step's arrival (``ArrivalProcess``) and queue it at the window's far edge
        as seen after the step; returns its grid lane or -1."""
        x_new = ego_x_next + self._spawn_dx
        if x_new == self._spawn_at:  # the entry spot _read predicted: its test is made
            blocked = self._blocked
        else:  # (a reset, a shift back, a recycled car)
            step, cell = self._traffic_step, self._cell - 1e-9
            blocked = [lane for lane, dx in self.window.values()  # positions after the step
                       if abs(self.ego_x + dx + step - x_new) < cell]
        free = None  # all lanes (the common case: skip building a mask)
        if blocked:
            free = np.ones(self.lanes, dtype=bool)
            free[blocked] = False
        u = self._uniforms
        i = self._used
        if i >= len(u):
            u = self._draw_ahead()
            i = 0
        self._used = i + 2
        lane = self.arrivals.draw_uniforms(u[i], u[i + 1], free)  # ArrivalProcess.draw
        if lane < 0:
            return lane
        if self._pool:  # a parked car takes it, placed after the step (_recycle)
            speed = self.geometry.traffic_speed
            if self.options.speed_spread:  # the same draw add_car makes
                speed = car_speed(self.geometry, self.options.speed_spread, self._speed_rng)
            self._pending = (lane, x_new, speed)
        else:
            self.add_car(lane, x_new)
        return lane

    def _draw_ahead(self) -> list[float]:
        """The next block of the arrivals' uniforms (256 steps' worth) from ``self.rng``."""
        self._rng_state = self.rng.bit_generator.state
        self._uniforms = self.rng.random(512).tolist()
        self._used = 0
        return self._uniforms

    def _sync_rng(self) -> None:
        """Leave ``self.rng`` just after the uniforms the arrivals used (as if each step had
        drawn its own two), dropping the rest of the block."""
        if self._rng_state is not None:
            self.rng.bit_generator.state = self._rng_state
            if self._used:
                self.rng.random(self._used)
        self._uniforms, self._used, self._rng_state = [], 0, None

    def _shift_back(self) -> None:
        """Move every vehicle back by the same distance before the ego runs off the edge."""
        v = self.traci.vehicle
        shift = self.ego_x - self.options.start_x
        for vid in [EGO, *self._active]:
            v.moveTo(vid, v.getLaneID(vid), v.getLanePosition(vid) - shift)
        self.ego_x -= shift  # window distances are relative and do not change
        # the parked cars crawl (POOL_SPEED): back to their slots before they drift into the
        # next one (same lane, every car moved back: the lanes' order is kept)
        for vid in self._pool:
            v.moveTo(vid, *self._slot[vid])

    # -- the Session interface (lanegame.adapters.base.Session)
    def reset(self, seed: int | None = None, start_row: int = 0,
              start_lane: int | None = None) -> GridObservation:
        """Reload SUMO (``simulation.load``) and start an episode: empty road, ego at terrain
        row ``start_row`` in grid lane ``start_lane`` (None: drawn), then the grid's first
        arrival (thesis step 2 precedes the first observation)."""
        if seed is not None:
            self.rng = generator(seed)
            self._speed_rng = speed_generator(seed)
            self._uniforms, self._used, self._rng_state = [], 0, None
        else:  # a restart continues the stream where the arrivals left it
            self._sync_rng()
        sumo_seed = draw_seed(self.rng)
        if start_lane is None:
            start_lane = int(self.rng.integers(self.lanes))
        self._load(sumo_seed)
        t = self.traci
        self._queued, self._active, self.window = [], {}, {}
        self._pool, self._slot, self._pending, self._arrival = deque(), {}, None, 0
        self._spawn_at = math.nan
        self._lane = {}
        self._bind()  # again: a benchmark may have wrapped a libsumo call since
        self._collided = False
        x0 = self.options.start_x
        t.vehicle.add(EGO, ROUTE, typeID=EGO_TYPE,
                      departLane=str(grid_to_sumo_lane(start_lane, self.lanes)),
                      departPos=repr(x0), departSpeed=repr(float(self.geometry.ego_speed)))
        self.ego_x = x0
        self._queued.append(EGO)
        self._spawn(x0)  # inserted in the same step as the ego, which does not move in it
        self._simulation_step()
        # an empty road always admits the ego
        if EGO not in self.traci.vehicle.getIDList():  # pragma: no cover
            raise RuntimeError("SUMO did not insert the ego")
        t.vehicle.setSpeedMode(EGO, EGO_SPEED_MODE)
        t.vehicle.setLaneChangeMode(EGO, EGO_LANE_CHANGE_MODE)
        t.vehicle.setSpeed(EGO, self.geometry.ego_speed)
        self.ego_lane = int(start_lane)
        self._read()
        self.row = int(start_row) % self.road.rows
        self._collided = False
        return self.observation()

    def advance(self, action: int) -> None:
        """Apply a grid action (0 left, 1 stay, 2 right) and run one decision period; the
        collision flag latches (see :meth:`consume_collision`)."""
        if self.ego_x > self._wrap_at:
            self._shift_back()
        target = min(max(self.ego_lane + int(action) - 1, 0), self.lanes - 1)
        if target != self.ego_lane:
            self._move(EGO, self._road_lane[self.lanes - 1 - target], self.ego_x, 0)
            self.ego_lane = target
        self._spawn(self.ego_x + self._row_length)
        self._simulation_step()
        self._read()
        self.row = (self.row + 1) % self._rows

    @property
    def collided(self) -> bool:
        """The latched collision flag: set when SUMO reported the ego colliding in some step
        since the last :meth:`consume_collision`."""
        return self._collided

    def consume_collision(self) -> bool:
        flag, self._collided = self._collided, False
        return flag

    def observe(self) -> GridObservation:
        return self.observation()

    def act(self, action: int) -> tuple[bool, bool]:
        """One decision period; SUMO's episode never ends (collisions warn, the drive goes
        on), so the second value is always False."""
        self.advance(action)
        flag, self._collided = self._collided, False  # consume_collision
        return flag, False

    def traffic(self) -> list[tuple[int, int, float]]:
        """The active traffic cars as ``(arrival, grid lane, dx)``; cars that have passed the
        window's near edge are already parked. A car is named by its arrival's number, not its
        SUMO id: a recycled car is a new arrival for an observer."""
        active = self._active
        return [(active[vid], lane, dx) for vid, (lane, dx) in self.window.items()]

    def insert(self, lane: int, dx: float) -> None:
        """Queue a car ``dx`` metres ahead of the ego (SUMO inserts it in the next step)."""
        self.add_car(lane, self.ego_x + dx)

    def step(self, action: int) -> tuple[GridObservation, bool, bool]:
        """:meth:`act`, then the observation: ``(observation, collided, done)``."""
        collided, done = self.act(action)
        return self.observation(), collided, done


def session(road: Road, options: SumoOptions | None = None):
    """The process's SUMO session for ``road`` (reusing the running simulation): a
    :class:`ScenarioSession` when ``options.scenario`` is set or ``road`` was read from a
    ``.sumocfg``, else a :class:`SumoSession` on the private straight edge."""
    options = options or SumoOptions()
    if options.scenario is None and road.kind is RoadKind.SCENARIO:
        options = replace(options, scenario=road.source)
    s = ACTIVE.get("session")
    if s is not None and s.road == road and s.options == options:
        return s
    if options.scenario is not None:
        return ScenarioSession(road, options)
    return SumoSession(road, options)


# --------------------------------------------------------------------------- drives
class SumoAdapter(Adapter):
    """The shared driver (:class:`lanegame.adapters.base.Adapter`) on the process's SUMO
    session (libsumo holds one simulation per process; :func:`session` reuses it)."""

    name = "sumo"

    def session(self, road: Road, options: SumoOptions | None = None):
        return session(road, options)


ADAPTER = SumoAdapter()
#: The adapter contract (:mod:`lanegame.adapters.registry`); signatures as in
#: :class:`lanegame.adapters.base.Adapter`.
drive_records = ADAPTER.drive_records
demo_features = ADAPTER.demo_features
drive_many = ADAPTER.drive_many
observed_arrivals = ADAPTER.observed_arrivals
traffic_options = SumoOptions.from_traffic
