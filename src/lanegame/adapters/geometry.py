"""The continuous road of a simulator seen as the grid: metres, cells, lanes and arrivals.

A simulator backend (highway-env, SUMO) drives the ego through the thesis road (docs/model.md
section 1) in continuous space and shows the grid policy the grid's own observation
``(lane, row, c_1..c_L)``. This module holds the backend-agnostic geometry of that mapping:

- :class:`Geometry`: how metres and seconds map onto terrain rows and traffic cells;
- :func:`discretise` / :func:`to_config`: continuous vehicle positions -> the nearest-car
  vector ``c`` -> a reachable grid configuration index;
- lane maps between grid lanes (0-based, 0 = leftmost = grid lane 1) and simulator lanes
  (SUMO's, which count from the right, are part of the network format,
  :mod:`lanegame.scenarios.net`, and re-exported here);
- :class:`ArrivalProcess`: the grid's spawn process (one car per step with probability p,
  lane drawn from the lane weights), kept in continuous space.

Only numpy and :mod:`lanegame.grid` are imported, so this module works without either
simulator installed. The driver that uses it is :mod:`lanegame.adapters.base`.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..grid.space import CarSpace
from ..scenarios.net import grid_to_sumo_lane, sumo_to_grid_lane

__all__ = [
    "ArrivalProcess",
    "Geometry",
    "discretise",
    "grid_to_highway_lane",
    "grid_to_sumo_lane",
    "highway_to_grid_lane",
    "config_index",
    "resolve_conflicts",
    "sumo_to_grid_lane",
    "to_config",
]


# --------------------------------------------------------------------------- geometry
@dataclass(frozen=True)
class Geometry:
    """Metres and seconds of the continuous road, chosen so one decision = one grid step.

    Derivation (docs/model.md section 1): on the grid the agent crosses one terrain row per step and
    every car comes one window row nearer per step. In continuous space the ego drives at
    ``ego_speed`` and traffic at ``traffic_speed``, decisions are ``decision_period`` apart, so

    - a terrain row is the ego's advance per step: ``row_length = ego_speed * decision_period``
      (defaults: 30 m/s * 1 s = 30 m);
    - a traffic cell is the gap the ego closes on traffic per step:
      ``cell_length = (ego_speed - traffic_speed) * decision_period`` (defaults: 20 m), so a
      car approaches one cell per step, as on the grid.

    The window of ``D`` rows starts ``window_offset`` metres ahead of the ego's centre: window
    row ``r`` (1 = farthest, D = the ego's own row) holds the cars whose centre is
    ``dx = x_car - x_ego`` in ``[offset + (D - r) * cell, offset + (D - r + 1) * cell)``.
    The offset places the row-D car so that, with the simulator's lane-change dynamics, the car
    is passed during the step that follows the decision (a collision then depends on the lane
    the ego ends that step in, as on the grid). Measured in highway-env (5 Hz, 5 m cars, lane
    change time constant 0.6 s): with the defaults the row-D car overlaps the ego
    longitudinally from 0.55 s to 1.05 s after the decision, after a dodging ego has left its
    lane and before a returning one re-enters; offsets 4..8 m give the same outcomes, while
    15 m/s traffic (0.67 s overlap) fails on dodge-and-return at 8 m. Cars are spawned at
    ``spawn_phase`` (a fraction of a cell) into row 1, so with constant-speed traffic every
    car sits at that phase of its cell at every decision.
    """

    ego_speed: float = 30.0  # [m/s] ego speed (constant; the ego only changes lanes)
    traffic_speed: float = 10.0  # [m/s] speed of every traffic car (constant-speed model)
    decision_period: float = 1.0  # [s] time between two decisions (= one grid step)
    window_offset: float = 6.0  # [m] ego centre -> near edge of window row D
    spawn_phase: float = 0.5  # [1] where in its cell a new car's centre is placed (0 = near edge)
    lane_width: float = 4.0  # [m] lateral lane width

    def __post_init__(self):
        if not (self.ego_speed > self.traffic_speed >= 0):
            raise ValueError("Geometry: ego_speed must exceed traffic_speed >= 0 "
                             f"(got {self.ego_speed} and {self.traffic_speed})")
        if not self.decision_period > 0:
            raise ValueError("Geometry: decision_period must be positive")
        if not 0.0 <= self.spawn_phase < 1.0:
            raise ValueError("Geometry: spawn_phase must be in [0, 1)")
        if self.window_offset < 0 or self.lane_width <= 0:
            raise ValueError("Geometry: window_offset must be >= 0 and lane_width > 0")

    @property
    def row_length(self) -> float:
        """[m] ego advance per decision step = length of one terrain row."""
        return self.ego_speed * self.decision_period

    @property
    def cell_length(self) -> float:
        """[m] gap the ego closes on traffic per decision step = length of one traffic cell."""
        return (self.ego_speed - self.traffic_speed) * self.decision_period

    def spawn_dx(self, depth: int) -> float:
        """[m] ``x_car - x_ego`` of a newly spawned car: in window row 1, at ``spawn_phase``.

        It is placed after the simulator step and before the observation, as the grid spawns
        after moving the cars (docs/model.md section 1, step 2)."""
        return self.window_offset + (depth - 1 + self.spawn_phase) * self.cell_length

    def road_row(self, distance: float, rows: int) -> int:
        """Terrain row (0-based, cyclic over ``rows``) of the ego after ``distance`` metres.

        Decisions happen at multiples of ``row_length``; rounding to the nearest row absorbs
        the small longitudinal loss of a lane change (the ego's heading turns briefly)."""
        return math.floor(distance / self.row_length + 0.5) % rows

    def as_dict(self) -> dict:
        return {"ego_speed": self.ego_speed, "traffic_speed": self.traffic_speed,
                "decision_period": self.decision_period, "window_offset": self.window_offset,
                "spawn_phase": self.spawn_phase, "lane_width": self.lane_width,
                "row_length": self.row_length, "cell_length": self.cell_length}


# --------------------------------------------------------------------------- discretiser
def discretise(ego_lane: int, ego_x: float, veh_lanes: np.ndarray, veh_xs: np.ndarray,
               lanes: int, depth: int, cell_length: float, offset: float = 0.0) -> np.ndarray:
    """The grid's nearest-car vector from continuous positions (docs/model.md section 1).

    ``veh_lanes`` (n,) grid lanes (0-based) of the other vehicles, ``veh_xs`` (n,) their
    longitudinal positions [m]; ``ego_x`` the ego's [m] (its lane is not needed: every lane is
    observed, the argument keeps the call self-describing). A car at
    ``dx = x - ego_x - offset`` with ``0 <= dx < depth * cell_length`` is in window row
    ``depth - floor(dx / cell_length)`` (row ``depth`` = the ego's own row, 1 = the farthest).
    Boundaries: a car exactly on a cell boundary belongs to the farther cell (``floor``), so
    ``dx = cell_length`` is row ``depth - 1`` and ``dx = 0`` is row ``depth``; a car at exactly
    ``depth * cell_length`` is outside the window. Cars behind (``dx < 0``), beyond the window,
    or in lanes outside ``0..lanes-1`` are ignored. Per lane the nearest car (largest row) is
    kept, as the grid hides the cars behind it.

    Returns shape (L,), int64: row 1..D per lane, 0 for none. The result may be unreachable on
    the grid (two lanes in one row); see :func:`to_config`.

    Called once per simulator step on a handful of cars, so it loops in plain Python (numpy's
    per-call overhead dominates on 3-5 elements). The arithmetic is the vectorised form's,
    operation for operation (``(x - ego_x) - offset``, ``floor(dx / cell_length)`` of the
    rounded quotient, not ``dx // cell_length``, which differs from it a hair below a
    boundary), so results are bit-for-bit those of the former numpy implementation.
    """
    del ego_lane
    # ndarray.tolist() is the cheap path; anything else is converted as numpy would
    if isinstance(veh_lanes, np.ndarray) and veh_lanes.dtype == np.int64:
        lane_list = veh_lanes.reshape(-1).tolist()
    else:
        lane_list = np.asarray(veh_lanes, dtype=np.int64).reshape(-1).tolist()
    if isinstance(veh_xs, np.ndarray) and veh_xs.dtype == np.float64:
        x_list = veh_xs.reshape(-1).tolist()
    else:
        x_list = np.asarray(veh_xs, dtype=np.float64).reshape(-1).tolist()
    if len(lane_list) != len(x_list):
        raise ValueError("veh_lanes and veh_xs must have the same length")
    ego_x, offset, cell = float(ego_x), float(offset), float(cell_length)
    top = depth * cell
    cars = [0] * lanes
    for lane, x in zip(lane_list, x_list, strict=True):
        dx = x - ego_x - offset
        if 0.0 <= dx < top and 0 <= lane < lanes:  # NaN fails both comparisons: ignored
            # dx >= 0 keeps row <= depth; max(1, .) guards the far edge, where dx a hair
            # below top can round to a quotient of exactly depth
            row = max(1, depth - math.floor(dx / cell))
            # the nearest car (largest row) of a lane hides the ones behind it
            cars[lane] = max(cars[lane], row)
    return np.array(cars, dtype=np.int64)


def resolve_conflicts(cars: np.ndarray, depth: int, dx: np.ndarray | None = None) -> np.ndarray:
    """Map a nearest-car vector onto a reachable grid configuration.

    The continuous world can put the nearest cars of two lanes in one window row, which the
    grid (one car per row) cannot. Rule: going from the ego's row outward, when several lanes
    share a row the nearest car keeps it (smallest ``dx`` when ``dx`` (L,) is given, else the
    lowest lane index) and the others are pushed one row farther; a car pushed beyond row 1 is
    dropped. The ego's own row is never given up by the car that is truly nearest, so an
    impending collision stays visible. Returns a new (L,) int64 array; reachable vectors are
    returned unchanged.
    """
    cars = np.array(cars, dtype=np.int64).reshape(-1)
    occupied = [c for c in cars.tolist() if c > 0]
    if len(set(occupied)) == len(occupied):  # the common case: already reachable
        return cars
    L = cars.shape[0]
    key = np.arange(L, dtype=np.float64) if dx is None else np.asarray(dx, dtype=np.float64)
    for row in range(depth, 0, -1):
        here = np.flatnonzero(cars == row)
        if here.size <= 1:
            continue
        keep = here[np.argmin(key[here])]
        for lane in here:
            if lane != keep:
                cars[lane] = row - 1  # 0 when pushed beyond row 1 = dropped
    return cars


def to_config(space: CarSpace, cars: np.ndarray, dx: np.ndarray | None = None) -> int:
    """Config index (0..C-1) of a nearest-car vector ``cars`` (L,), after
    :func:`resolve_conflicts` (``dx`` (L,) optional tie-break distances)."""
    return config_index(cars, dx, space.depth, space.powers.tolist(), space.lookup)


def config_index(cars: np.ndarray | list[int], dx: np.ndarray | list[float] | None, depth: int,
                 powers: list, lookup) -> int:
    """:func:`to_config` with the car space's ``powers`` (L,) as a list and its ``lookup``
    (a list or an array) taken once by a caller that converts a whole drive (the drive loop
    of :mod:`lanegame.adapters.base`)."""
    # once per simulator step on L <= 8 integers: plain Python; resolve_conflicts only when
    # two lanes' nearest cars share a row (it returns a reachable vector unchanged)
    if type(cars) is list:  # a session's decision_state (lanegame.adapters.base.Session)
        c = cars
    elif isinstance(cars, np.ndarray) and cars.dtype.kind in "iu":
        c = cars.reshape(-1).tolist()
    else:
        c = np.asarray(cars).astype(np.int64).reshape(-1).tolist()
    # the base-(D+1) code of CarSpace, in plain integers, and in the same pass whether two
    # lanes' nearest cars share a row (bit r of ``rows``: a car in row r seen already)
    code = rows = 0
    clash = False
    for ck, pk in zip(c, powers, strict=True):
        code += ck * pk
        if ck > 0:
            bit = 1 << ck
            if rows & bit:
                clash = True
            rows |= bit
    if clash:
        code = 0
        near = None if dx is None else np.asarray(dx, dtype=np.float64)
        resolved = resolve_conflicts(np.asarray(c, dtype=np.int64), depth, near)
        for ck, pk in zip(resolved.tolist(), powers, strict=True):
            code += ck * pk
    idx = int(lookup[code])
    if idx < 0:  # cannot happen after resolve_conflicts; keep CarSpace.index's contract
        raise ValueError("unreachable car configuration: two lanes' nearest cars share a row")
    return idx


# --------------------------------------------------------------------------- lane maps
def grid_to_highway_lane(k: int, lanes: int) -> int:
    """highway-env lane index of grid lane ``k`` (both 0 = leftmost; LANE_LEFT = index - 1)."""
    if not 0 <= k < lanes:
        raise ValueError(f"grid lane {k} outside 0..{lanes - 1}")
    return int(k)


def highway_to_grid_lane(index: int, lanes: int) -> int:
    """Grid lane of highway-env lane ``index`` (identity; both count from the left)."""
    if not 0 <= index < lanes:
        raise ValueError(f"highway-env lane {index} outside 0..{lanes - 1}")
    return int(index)


# --------------------------------------------------------------------------- arrivals
class ArrivalProcess:
    """The grid's arrival process (docs/model.md section 1, step 2) in continuous space.

    Each step, with probability ``spawn_probability`` one car enters at the far edge of the
    window (:meth:`Geometry.spawn_dx`), in a lane drawn from ``lane_weights`` (L,) among the
    lanes whose entry spot is free. :meth:`draw` always consumes exactly two uniforms, so the
    random stream does not depend on the traffic state (determinism across backends).
    """

    def __init__(self, spawn_probability: float, lane_weights: np.ndarray):
        w = np.asarray(lane_weights, dtype=np.float64).reshape(-1)
        if not 0.0 <= spawn_probability <= 1.0:
            raise ValueError("spawn_probability must be in [0, 1]")
        if w.size < 1 or np.any(w < 0) or w.sum() <= 0:
            raise ValueError("lane_weights must be non-negative and not all zero")
        self.spawn_probability = float(spawn_probability)
        self.lane_weights = w / w.sum()
        self._cum = np.cumsum(self.lane_weights)
        self._cum[-1] = 1.0
        self._cum_list = self._cum.tolist()  # draw() bisects these (one call per step)
        self._w_list = self.lane_weights.tolist()

    @classmethod
    def from_road(cls, road) -> ArrivalProcess:
        return cls(road.spawn_probability, road.lane_weights)

    def draw(self, rng: np.random.Generator,
             free_lanes_mask: np.ndarray | Sequence[bool] | None = None) -> int:
        """Lane (0-based grid lane) of this step's new car, or -1 for none.

        ``free_lanes_mask`` (L,) bool: lanes where a car may enter (all when None). If the
        drawn spawn finds no free lane with positive weight, no car enters."""
        u_spawn, u_lane = rng.random(2).tolist()
        return self.draw_uniforms(u_spawn, u_lane, free_lanes_mask)

    def draw_uniforms(self, u_spawn: float, u_lane: float,
                      free_lanes_mask: np.ndarray | Sequence[bool] | None = None) -> int:
        """:meth:`draw` on its two uniforms (a caller that draws them ahead in blocks of the
        same stream)."""
        if u_spawn >= self.spawn_probability:
            return -1
        if free_lanes_mask is None or all(free_lanes_mask):
            # the common case, in plain Python: bisect_right is searchsorted(side="right")
            # on the same cumulative weights
            lane = bisect.bisect_right(self._cum_list, u_lane)
            while self._w_list[lane] <= 0:  # skip zero-weight lanes a rounding could land on
                lane += 1
            return lane
        w = np.where(np.asarray(free_lanes_mask, dtype=bool), self.lane_weights, 0.0)
        total = w.sum()
        if total <= 0:
            return -1
        cum = np.cumsum(w / total)
        cum[-1] = 1.0
        lane = int(np.searchsorted(cum, u_lane, side="right"))
        # skip zero-weight lanes a rounding could land on
        while w[lane] <= 0:
            lane += 1
        return lane
