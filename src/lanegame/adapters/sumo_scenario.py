"""A user's SUMO scenario (``.sumocfg``) driven as it is: :class:`ScenarioSession`
(docs/model.md section 8), the session :func:`lanegame.adapters.sumo.session` makes for a road
read from a scenario.
"""

from __future__ import annotations

from ..errors import UserError
from ..road import Road
from ..scenarios.net import grid_to_sumo_lane, sumo_to_grid_lane
from ..seeds import draw_seed, generator
from .base import GridObservation
from .sumo_common import (
    ACTIVE,
    EGO,
    EGO_LANE_CHANGE_MODE,
    EGO_SPEED_MODE,
    EGO_TYPE,
    ROUTE,
    SumoOptions,
    add_ego_type,
    libsumo_module,
    window_observation,
    window_state,
)

__all__ = ["ScenarioSession"]


class ScenarioSession:
    """A user's SUMO scenario (``.sumocfg``) driven as it is: a
    :class:`lanegame.adapters.base.Session` on the user's network and demand.

    The scenario (:mod:`lanegame.scenarios.sumocfg`) is loaded with SUMO's own ``-c`` and the
    options of :meth:`SumoOptions.sumo_args` on top; its traffic (routes, flows, vehicle types)
    runs ``options.warmup`` seconds before the ego enters, so the road is not empty. The ego
    (the same vehicle type as :class:`SumoSession`'s: fixed speed, no safety checks, lane
    changes by ``moveTo``) drives the chain of edges; its distance ``s`` along the chain is the
    edge's start offset plus its lane position, its terrain row ``floor(s / row_length)``.
    The grid's road is cyclic: when a step would carry the ego past the last row
    (``N * row_length``), a new ego vehicle (``ego<lap>``) is inserted at the chain's start in
    the same step (the old one leaves), so drives of any length run on a short network. The
    traffic is never touched: no arrivals are added, no car is removed. A traffic car's ``dx``
    is its chain distance minus the ego's, taken cyclically (a car near the chain's start is
    ahead of an ego about to wrap), and cars on internal (junction) lanes are not seen.
    """

    def __init__(self, road: Road, options: SumoOptions):
        from ..scenarios.sumocfg import load_scenario

        if options.scenario is None:
            raise ValueError("ScenarioSession needs SumoOptions.scenario")
        g = options.geometry
        self.scenario = load_scenario(options.scenario, g.row_length)
        if road.terrain.shape != self.scenario.road.terrain.shape:
            raise UserError(f"{options.scenario}: road {road.name!r} has "
                            f"{road.rows} x {road.lanes} cells, the scenario "
                            f"{self.scenario.road.rows} x {self.scenario.road.lanes}")
        self.road = road
        self.options = options
        self.geometry = g
        self.depth = road.region_length
        self.lanes = road.lanes
        self._row_length = g.row_length
        self._cell, self._offset = g.cell_length, g.window_offset  # window_state reads them
        self._wrap = road.rows * g.row_length  # [m] the ego drives [0, wrap) cyclically
        self._offsets = self.scenario.offsets
        self.traci = libsumo_module()
        self.rng = generator(0)
        self._collided = False
        self.ego = EGO
        self._lap = 0
        self.row = 0
        self.ego_x = 0.0
        self.ego_lane = 0
        self.window: dict[str, tuple[int, float]] = {}
        ACTIVE["session"] = self

    # -- low level
    def _load(self, seed: int) -> None:
        t = self.traci
        args = self.options.sumo_args(self.scenario.config, seed, config=True)
        if ACTIVE["started"] and t.isLoaded():
            t.load(args)
        else:
            t.start(["sumo", *args])
            ACTIVE["started"] = True
        edges = list(self.scenario.edges)
        for i in range(len(edges)):  # one route per start edge (departPos is per edge)
            t.route.add(f"{ROUTE}_{i}", edges[i:])
        add_ego_type(t, self.geometry.ego_speed, self.options.car_length)

    def _edge_at(self, s: float) -> tuple[int, float]:
        """(chain index of the edge under distance ``s``, position on it)."""
        x = 0.0
        for i, length in enumerate(self.scenario.lengths):
            if s < x + length or i == len(self.scenario.lengths) - 1:
                return i, s - x
            x += length
        return 0, s  # pragma: no cover - the loop always returns

    def _queue_ego(self, vid: str, s: float, grid_lane: int) -> None:
        """Queue ego ``vid`` at chain distance ``s`` in ``grid_lane``; SUMO inserts it in a
        later step (:meth:`_enter` waits for it while the scenario's traffic blocks the
        spot)."""
        i, pos = self._edge_at(s)
        self.traci.vehicle.add(vid, f"{ROUTE}_{i}", typeID=EGO_TYPE,
                               departLane=str(grid_to_sumo_lane(grid_lane, self.lanes)),
                               departPos=repr(float(max(pos, 0.0))),
                               departSpeed=repr(float(self.geometry.ego_speed)))

    def _enter(self, vid: str) -> None:
        """Step until SUMO inserted ``vid`` (at most 50 s of the scenario's time)."""
        t = self.traci
        for _ in range(50):
            if vid in t.vehicle.getIDList():
                break
            t.simulationStep()
        else:
            raise UserError(f"{self.scenario.config}: the scenario's traffic blocked the ego's "
                            f"entry for 50 s")
        t.vehicle.setSpeedMode(vid, EGO_SPEED_MODE)
        t.vehicle.setLaneChangeMode(vid, EGO_LANE_CHANGE_MODE)
        t.vehicle.setSpeed(vid, self.geometry.ego_speed)

    def _along(self, vid: str) -> float | None:
        v = self.traci.vehicle
        off = self._offsets.get(v.getRoadID(vid))
        return None if off is None else off + v.getLanePosition(vid)

    def _read(self) -> None:
        v = self.traci.vehicle
        ego = self.ego
        x = self._along(ego)
        if x is not None:  # on an internal lane: keep the constant-speed prediction
            self.ego_x = x
            self.ego_lane = sumo_to_grid_lane(v.getLaneIndex(ego), self.lanes)
        L, wrap, half = self.lanes, self._wrap, self._wrap / 2
        window = {}
        for vid in v.getIDList():
            if vid == ego:
                continue
            xc = self._along(vid)
            if xc is None:
                continue
            dx = xc - self.ego_x
            if dx < -half:  # the chain is the grid's cyclic road
                dx += wrap
            index = v.getLaneIndex(vid)
            if 0 <= index < L:
                window[vid] = (L - 1 - index, dx)
        self.window = window

    def observation(self) -> GridObservation:
        return window_observation(self)

    def decision_state(self) -> tuple[int, int, list[int], list[float]]:
        """:meth:`observe` as plain lists (:class:`lanegame.adapters.base.Session`)."""
        cars, dx = window_state(self)
        return self.ego_lane, self.row, cars, dx

    # -- the Session interface
    def reset(self, seed: int | None = None, start_row: int = 0,
              start_lane: int | None = None) -> GridObservation:
        """Reload the scenario, run its traffic ``warmup`` seconds, then insert the ego at
        terrain row ``start_row`` (chain distance ``start_row * row_length``) in grid lane
        ``start_lane`` (None: drawn)."""
        if seed is not None:
            self.rng = generator(seed)
        sumo_seed = draw_seed(self.rng)
        if start_lane is None:
            start_lane = int(self.rng.integers(self.lanes))
        self._load(sumo_seed)
        t = self.traci
        for _ in range(int(round(self.options.warmup / self.geometry.decision_period))):
            t.simulationStep()
        self._lap = 0
        self.ego = f"{EGO}{self._lap}"
        self.row = int(start_row) % self.road.rows
        self._queue_ego(self.ego, self.row * self._row_length, int(start_lane))
        self._enter(self.ego)
        self.ego_x = self.row * self._row_length
        self._read()
        self._collided = False
        return self.observation()

    def act(self, action: int) -> tuple[bool, bool]:
        """One decision period (the scenario never ends a drive: the second value is
        False)."""
        t = self.traci
        v = t.vehicle
        ego = self.ego
        target = min(max(self.ego_lane + int(action) - 1, 0), self.lanes - 1)
        road = v.getRoadID(ego)
        if target != self.ego_lane and road in self._offsets:
            v.moveTo(ego, f"{road}_{grid_to_sumo_lane(target, self.lanes)}",
                     v.getLanePosition(ego))
        wrap = self.ego_x + self._row_length >= self._wrap - 1e-6
        nxt = f"{EGO}{self._lap + 1}"
        if wrap:  # the next lap's ego enters at the chain's start during this step
            self._queue_ego(nxt, self.ego_x + self._row_length - self._wrap, target)
        t.simulationStep()
        collided = ego in t.simulation.getCollidingVehiclesIDList()
        if wrap:
            if ego in v.getIDList():
                v.remove(ego)
            self._enter(nxt)
            self.ego, self._lap = nxt, self._lap + 1
            self.ego_x = self.ego_x + self._row_length - self._wrap
        else:
            self.ego_x += self._row_length
        self._read()
        self.row = (self.row + 1) % self.road.rows
        return bool(collided), False

    def observe(self) -> GridObservation:
        return self.observation()

    def traffic(self) -> list[tuple[tuple[str, int], int, float]]:
        """The cars on the chain as ``((id, lap), grid lane, dx)``: a car met again on a
        later lap is a new arrival for the observer."""
        return [((vid, self._lap), lane, dx) for vid, (lane, dx) in self.window.items()]

    def insert(self, lane: int, dx: float) -> None:
        raise UserError(f"{self.scenario.config}: a scenario's traffic is its own demand; "
                        f"no car is inserted")
