"""highway-env backend: the thesis road as a terrain-cost highway.

``lanegame/TerrainHighway-v0`` (registered on import) is highway-env's fast highway
(``highway-fast-v0``: 5 Hz simulation, collisions checked for the ego only) on a straight road
with the scenario's ``L`` lanes and its terrain laid along it: terrain row ``n`` covers
``[n * row_length, (n + 1) * row_length)`` metres, cyclically over the road's ``N`` rows
(:class:`~lanegame.adapters.geometry.Geometry`). The ego drives at constant speed, faster than the
traffic, advances exactly one terrain row per decision, and only changes lanes
(``DiscreteMetaAction`` with ``longitudinal=False``: 0 = LANE_LEFT, 1 = IDLE, 2 = LANE_RIGHT,
the grid's actions; grid lane 1 = highway-env lane 0, leftmost, LANE_LEFT decreases the index
and is a no-op in lane 0).

Traffic keeps coming: the episode starts on an empty road (as the grid's drive does) and after
every decision period the grid's arrival process (docs/model.md section 1, step 2) may put one car
at the far edge of the window (:meth:`Geometry.spawn_dx`) in a free lane drawn from the
scenario's lane weights; cars that have passed the ego are removed. Traffic keeps its lane and
speed by default (the thesis); ``HighwayOptions(traffic_model="idm")`` uses highway-env's IDM
cars and ``mobil=True`` also turns on their MOBIL lane changes.

Each step's ``info`` carries ``features`` (the grid's named features, thesis 4.2.1:
``lane_1..lane_L`` = the terrain value of the cell driven in the lane the step ends in,
``no_collision`` = -1 on a crash else +0.5), ``lane`` (grid lane, 0-based), ``paved`` (the
cell's terrain value > 0), ``terrain``, ``row`` and ``crashed``. The reward is the sum of the
features. A crash terminates highway-env's episode; :func:`drive_records` counts it and starts
a new one until the requested number of decisions is spent (rates per step, as on the grid),
carrying the traffic ahead over into the new episode.

The drives, demonstrations and observed arrivals are the shared driver's
(:class:`lanegame.adapters.base.Adapter`) on a :class:`HighwaySession`; importing this module
imports highway-env (the registry, :mod:`lanegame.adapters.registry`, imports it only when the
``highway`` backend is used).

The module is longer than most (~610 lines) because :class:`TerrainHighwayEnv` is one
highway-env subclass whose hooks (scene, traffic, observation, rewards, terrain rendering) only
make sense together (some 300 lines); the options and their traffic modes, the session, the
adapter and the frame renderer on top of it are some 250, and splitting them off would leave
each importing the subclass (and highway-env) anyway.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field, replace
from typing import ClassVar

import numpy as np

from ..grid.space import COLLISION_VALUE, NO_COLLISION_VALUE, Policy, feature_names
from ..road import Road
from ..seeds import env_seed, generator, speed_generator
from ..traffic import Traffic, car_speed
from .base import Adapter, GridObservation, as_road, check_policy
from .geometry import ArrivalProcess, Geometry

ENV_ID = "lanegame/TerrainHighway-v0"
RAW_ENV_ID = "highway-fast-v0"

__all__ = [
    "ENV_ID", "ADAPTER", "HighwayOptions", "HighwaySession", "TerrainHighwayEnv",
    "demo_features", "drive_many", "drive_records", "make_env", "observed_arrivals",
    "drive_frames", "traffic_options",
]


@dataclass(frozen=True)
class HighwayOptions:
    """Configuration of the highway-env backend (saved into run manifests via :meth:`as_dict`).

    ``geometry``: metres and seconds of the road (:class:`Geometry`); ``traffic_model``:
    ``"constant"`` (cars keep lane and speed, the thesis's exogenous traffic) or ``"idm"``
    (highway-env's IDM cars, which brake for the car ahead); ``mobil``: IDM cars also change
    lanes with MOBIL (implies ``"idm"``); ``vehicles_cap``: at most this many traffic cars on
    the road (a spawn is skipped beyond it); ``observation``: ``"grid"`` (the cheap
    ``(lane, row, c_1..c_L)`` vector) or ``"kinematics"`` (highway-env's default, for
    comparison); ``simulation_frequency`` [Hz] of highway-env's integrator (5 = highway-fast);
    ``max_episode_steps``: decisions before highway-env truncates an episode;
    ``speed_spread``: each traffic car drives ``traffic_speed * f``, ``f ~ Normal(1,
    speed_spread)`` clipped (:func:`lanegame.traffic.car_speed`), 0 = all alike."""

    geometry: Geometry = field(default_factory=Geometry)
    traffic_model: str = "constant"
    mobil: bool = False
    vehicles_cap: int = 40
    observation: str = "grid"
    simulation_frequency: int = 5  # [Hz]
    max_episode_steps: int = 20_000  # [decisions]
    speed_spread: float = 0.0  # [1] relative std of the traffic cars' speeds (traffic.py)

    def __post_init__(self):
        if self.traffic_model not in ("constant", "idm"):
            raise ValueError("HighwayOptions.traffic_model must be 'constant' or 'idm'")
        if self.observation not in ("grid", "kinematics"):
            raise ValueError("HighwayOptions.observation must be 'grid' or 'kinematics'")
        if not 0.0 <= self.speed_spread <= 0.5:
            raise ValueError("HighwayOptions.speed_spread must lie in [0, 0.5]")
        if self.vehicles_cap < 1 or self.max_episode_steps < 1 or self.simulation_frequency < 1:
            raise ValueError("HighwayOptions: vehicles_cap, max_episode_steps and "
                             "simulation_frequency must be positive")
        frames = self.simulation_frequency * self.geometry.decision_period
        if abs(frames - round(frames)) > 1e-9 or round(frames) < 1:
            raise ValueError("HighwayOptions: simulation_frequency * decision_period must be a "
                             "positive integer (frames per decision)")

    @property
    def traffic(self) -> str:
        """The traffic model in effect: MOBIL needs IDM cars."""
        return "idm" if self.mobil else self.traffic_model

    def as_dict(self) -> dict:
        d = asdict(self)
        d["geometry"] = self.geometry.as_dict()
        return d

    @classmethod
    def from_traffic(cls, traffic: Traffic, base: HighwayOptions | None = None
                     ) -> HighwayOptions:
        """The options that drive traffic mode ``traffic`` (:mod:`lanegame.traffic`):
        ``thesis`` constant-speed cars, ``idm`` IDM cars, ``mobil`` IDM cars with MOBIL lane
        changes; its ``spread`` the cars' speed spread. ``base``: the options to start from
        (default: the defaults). The mode is checked for this backend first."""
        traffic.check("highway")
        return replace(base or cls(), traffic_model="constant" if traffic.mode == "thesis"
                       else "idm", mobil=traffic.mode == "mobil", speed_spread=traffic.spread)


def _highway_modules():
    """Import highway-env lazily (the grid works without it)."""
    import highway_env  # noqa: F401  (registers highway-fast-v0)
    from highway_env.envs.common.action import action_factory
    from highway_env.envs.common.observation import ObservationType, observation_factory
    from highway_env.envs.highway_env import HighwayEnvFast
    from highway_env.road.road import Road as HwRoad
    from highway_env.road.road import RoadNetwork
    from highway_env.vehicle.behavior import IDMVehicle
    from highway_env.vehicle.kinematics import Vehicle

    return (action_factory, ObservationType, observation_factory, HighwayEnvFast, HwRoad,
            RoadNetwork, IDMVehicle, Vehicle)


(_action_factory, _ObservationType, _observation_factory, _HighwayEnvFast, _HwRoad,
 _RoadNetwork, _IDMVehicle, _Vehicle) = _highway_modules()


# the base classes come from the lazily imported highway-env (mypy cannot see them)
class _ConstantCar(_Vehicle):  # type: ignore[valid-type,misc]
    """A traffic car that keeps its lane and speed (the grid's exogenous traffic). Its lane
    never changes, so the per-step closest-lane search of highway-env is skipped."""

    def on_state_update(self) -> None:
        pass


class _TrafficIDM(_IDMVehicle):  # type: ignore[valid-type,misc]
    """highway-env's IDM car (MOBIL lane changes when enabled) on the straight road: its lane is
    read from its lateral position (lane k is centred at ``y = k * lane width``, the lane
    boundaries half-way between) instead of highway-env's search over every lane of the
    network, which is a fifth of an IDM drive's time; the car's dynamics are unchanged."""

    def on_state_update(self) -> None:
        lanes = self.road.network.graph["0"]["1"]
        k = min(max(int(round(float(self.position[1]) / lanes[0].width_at(0))), 0),
                len(lanes) - 1)
        index: tuple = getattr(self, "lane_index")  # noqa: B009 - set by highway-env (untyped)
        if index[2] != k:
            self.lane_index = ("0", "1", k)
            self.lane = lanes[k]


class LaneGridObservation(_ObservationType):  # type: ignore[valid-type,misc]
    """The cheap observation: ``[lane, row, c_1..c_L]`` (int64), the grid's state
    (docs/model.md section 1) with ``row`` the terrain row along the road (0..N-1) and ``c`` the
    raw nearest-car vector (:func:`~lanegame.adapters.geometry.discretise`; see
    :func:`~lanegame.adapters.geometry.to_config` for the grid configuration)."""

    def space(self):
        from gymnasium import spaces

        env = self.env
        L, N, D = env.lanes, env.rows, env.depth
        return spaces.MultiDiscrete(np.array([L, N] + [D + 1] * L, dtype=np.int64))

    def observe(self) -> np.ndarray:
        lane, row, cars, _ = self.env.grid_state()
        return np.array([lane, row, *cars], dtype=np.int64)


class TerrainHighwayEnv(_HighwayEnvFast):  # type: ignore[valid-type,misc]
    """highway-fast with the scenario's terrain, constant-speed ego and the grid's arrivals.

    ``road``: a :class:`lanegame.road.Road` or a built-in road name / path; ``options``:
    :class:`HighwayOptions`. ``reset(seed=..., options={"start_row": n, "start_lane": k})``
    starts on an empty road at terrain row ``n`` (default 0) in grid lane ``k`` (default:
    drawn uniformly from the env's generator)."""

    metadata: ClassVar[dict] = {"render_modes": ["human", "rgb_array"], "render_fps": 5}

    def __init__(self, road="R1", options: HighwayOptions | None = None,
                 render_mode: str | None = None):
        self.lg_road = as_road(road)
        self.lg_options = options or HighwayOptions()
        g = self.lg_options.geometry
        self.geometry = g
        self.lanes = self.lg_road.lanes
        self.rows = self.lg_road.rows
        self.depth = self.lg_road.region_length
        self.terrain = np.asarray(self.lg_road.terrain, dtype=np.float64)
        self.arrivals = ArrivalProcess.from_road(self.lg_road)
        self._reset_options: dict = {}
        self._origin = 0.0  # [m] where terrain row 0 of the episode starts
        self._row = 0
        # the grid state (lane, row, cars, dx) as plain lists, set by every grid_state()
        self._last_state: tuple[int, int, list[int], list[float]] | None = None
        self._features: dict | None = None  # this step's named features (computed once)
        self._feature_names = feature_names(self.lanes)
        # geometry constants read every step (Geometry's derived values are properties)
        self._row_length = g.row_length
        self._spawn_dx = g.spawn_dx(self.depth)
        self._offset = g.window_offset
        self._cell = g.cell_length
        # a lane is free for a new car unless one is this close to its entry spot [m]
        self._entry_gap = max(0.5 * g.cell_length, _Vehicle.LENGTH + 1.0)
        self._behind = 2.0 * _Vehicle.LENGTH  # [m] a car this far behind the ego is removed
        # the cars' speeds come from a generator of their own, so the arrivals' stream
        # (np_random) is the same with and without a spread
        self._speed_rng = generator(0)
        config = {
            "observation": {"type": "LaneGrid" if self.lg_options.observation == "grid"
                            else "Kinematics"},
            "action": {"type": "DiscreteMetaAction", "longitudinal": False, "lateral": True,
                       # two speeds: MDPVehicle divides by their spacing; only the first is used
                       "target_speeds": [g.ego_speed, g.ego_speed + 1.0]},
            "lanes_count": self.lanes,
            "vehicles_count": 0,
            "simulation_frequency": self.lg_options.simulation_frequency,
            "policy_frequency": 1.0 / g.decision_period,
            "duration": self.lg_options.max_episode_steps * g.decision_period,
            "offscreen_rendering": True,
            "screen_width": 900,
            "screen_height": 40 + int(self.lanes * g.lane_width * 5.5),
            "scaling": 5.5,  # [px/m]
            "centering_position": [0.25, 0.5],
        }
        super().__init__(config=config, render_mode=render_mode)

    # ------------------------------------------------------------------ spaces
    def define_spaces(self) -> None:
        if self.config["observation"]["type"] == "LaneGrid":
            self.observation_type = LaneGridObservation(self)
        else:
            self.observation_type = _observation_factory(self, self.config["observation"])
        self.action_type = _action_factory(self, self.config["action"])
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()

    # ------------------------------------------------------------------ scene
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._reset_options = dict(options or {})
        if seed is not None:
            self._speed_rng = speed_generator(seed)
        return super().reset(seed=seed, options=options)

    def _reset(self) -> None:
        g = self.geometry
        opts = self._reset_options
        start_row = int(opts.get("start_row", 0)) % self.rows
        start_lane = opts.get("start_lane")
        if start_lane is None:
            start_lane = int(self.np_random.integers(self.lanes))
        if not 0 <= int(start_lane) < self.lanes:
            raise ValueError(f"start_lane {start_lane} outside 0..{self.lanes - 1}")
        # the road is long enough for a whole episode; terrain rows are measured from _origin
        length = (self.lg_options.max_episode_steps + self.rows + 10) * g.row_length
        self.road = _HwRoad(network=_RoadNetwork.straight_road_network(
            self.lanes, length=length, speed_limit=g.ego_speed), np_random=self.np_random,
            record_history=False)
        self._origin = -start_row * g.row_length
        x0 = 0.0
        lane = self.road.network.get_lane(("0", "1", int(start_lane)))
        ego = self.action_type.vehicle_class(self.road, lane.position(x0, 0.0), 0.0, g.ego_speed)
        ego.target_speed = g.ego_speed
        self.controlled_vehicles = [ego]
        self.road.vehicles.append(ego)
        self._row = start_row
        self._last_state = None
        self._features = None
        self._x_decision = float(ego.position[0])
        # cars carried over from a crashed episode: (grid lane, dx [m] ahead of the ego)
        for lane_k, dx in opts.get("traffic", ()):
            self._add_car(int(lane_k), float(ego.position[0] + dx))

    def _simulate(self, action=None) -> None:
        super()._simulate(action)
        ego = self.vehicle
        if not ego.crashed:
            # A lane change turns the ego's heading briefly and costs ~0.28 m of advance in
            # highway-env; hold the advance at exactly one terrain row per decision so rows
            # and traffic cells stay aligned with decisions over long drives (as on the grid).
            ego.position[0] = self._x_decision + self._row_length
        self._maintain_traffic()

    def _maintain_traffic(self) -> None:
        """Remove the cars the ego has passed, then let the arrival process add one at the far
        edge of the window (after the cars moved, before the observation: docs/model.md
        section 1, step 2)."""
        ego = self.vehicle
        # a crashed ego brakes for the rest of the step: measure from where it would have been,
        # so carried-over and new cars keep their cell phase
        ex = self._reference_x()
        behind = ex - self._behind
        vehicles = self.road.vehicles
        x_new = ex + self._spawn_dx
        gap = self._entry_gap
        free = None  # all lanes (the common case: no mask built)
        kept = [ego]
        gone = False
        for v in vehicles:
            if v is ego:
                continue
            x = v.position[0]
            if x < behind:
                gone = True
                continue
            kept.append(v)
            if abs(x - x_new) < gap:
                if free is None:
                    free = [True] * self.lanes  # ArrivalProcess.draw takes any mask
                free[v.lane_index[2]] = False  # _lane_of, inlined (per car, per step)
        if gone:  # the ego first, then the cars in their order (as the filter kept them)
            vehicles[:] = kept if vehicles[0] is ego else [v for v in vehicles
                                                           if v is ego or v.position[0] >= behind]
        lane = self.arrivals.draw(self.np_random, free)
        if lane < 0 or len(vehicles) - 1 >= self.lg_options.vehicles_cap:
            return
        self._add_car(lane, x_new)

    def _reference_x(self) -> float:
        ego = self.vehicle
        if ego.crashed:
            return self._x_decision + self.geometry.row_length
        return float(ego.position[0])

    def carried_traffic(self) -> list[tuple[int, float]]:
        """The cars still ahead of the ego's window edge, as ``(grid lane, dx)`` relative to
        where the ego would be without the crash: passed to the next episode's reset so the
        traffic goes on as on the grid (where a collision does not stop the drive)."""
        ex = self._reference_x()
        out = []
        for v in self.road.vehicles:
            if v is not self.vehicle:
                dx = float(v.position[0] - ex)
                if dx >= self.geometry.window_offset:
                    out.append((self._lane_of(v), dx))
        return out

    def insert_car(self, lane: int, dx: float) -> None:
        """Add a traffic car in grid ``lane`` ``dx`` metres ahead of the ego (the next
        observation shows it)."""
        self._add_car(int(lane), float(self.vehicle.position[0] + dx))
        self._last_state = None

    def _add_car(self, lane: int, x: float) -> None:
        g = self.geometry
        vehicles = self.road.vehicles
        hw_lane = self.road.network.get_lane(("0", "1", lane))
        pos = hw_lane.position(x, 0.0)
        speed = car_speed(g, self.lg_options.speed_spread, self._speed_rng)
        if self.lg_options.traffic == "constant":
            # built off the road and placed on its lane: highway-env would search every lane
            # of the network for the closest one, which is this lane (the car sits on its
            # centre line), at a fifth of a step's cost per new car
            car = _ConstantCar(None, pos, 0.0, speed)
            car.road, car.lane_index, car.lane = self.road, ("0", "1", lane), hw_lane
        else:
            car = _TrafficIDM(self.road, pos, 0.0, speed, target_speed=speed,
                              enable_lane_change=self.lg_options.mobil)
        car.check_collisions = False  # highway-fast: only the ego checks collisions
        vehicles.append(car)

    @staticmethod
    def _lane_of(v) -> int:
        return int(v.lane_index[2])

    # ------------------------------------------------------------------ observation
    def _decision_row(self) -> int:
        return self.geometry.road_row(self.vehicle.position[0] - self._origin, self.rows)

    def grid_state(self) -> tuple[int, int, list[int], list[float]]:
        """The grid state now as plain lists: ego's target lane, the terrain row about to be
        driven, the nearest-car vector ``cars`` (L ints) and each lane's nearest car's
        distance into the window ``dx`` (L floats, inf for none; conflict resolution)."""
        ego = self.vehicle
        ex = ego.position[0] + self._offset
        D, c, L = self.depth, self._cell, self.lanes
        top = D * c
        # plain Python over the handful of cars (numpy's per-call cost dominates here)
        inf = math.inf
        dx_near = [inf] * L
        for v in self.road.vehicles:
            if v is ego:
                continue
            dx = v.position[0] - ex
            if 0.0 <= dx < top:
                k = v.lane_index[2]  # _lane_of, inlined
                if dx < dx_near[k]:
                    dx_near[k] = dx
        # same rule as geometry.discretise: row D - floor(dx / c), clipped to 1..D
        floor = math.floor
        cars = [0 if d == inf else min(max(D - floor(d / c), 1), D) for d in dx_near]
        state = (int(ego.target_lane_index[2]), self._decision_row(), cars, dx_near)
        self._last_state = state
        return state

    def grid_observation(self) -> GridObservation:
        """The grid state now (:meth:`grid_state`) with the nearest-car vector and its
        distances as arrays."""
        lane, row, cars, dx = self.grid_state()
        return GridObservation(lane, row, np.array(cars, dtype=np.int64), np.array(dx))

    def last_grid_state(self) -> tuple[int, int, list[int], list[float]]:
        """The state computed at the end of the last step or reset (no recomputation: the
        grid observation type already computed it)."""
        return self._last_state if self._last_state is not None else self.grid_state()

    def last_grid_observation(self) -> GridObservation:
        """:meth:`last_grid_state` as a :class:`GridObservation`."""
        lane, row, cars, dx = self.last_grid_state()
        return GridObservation(lane, row, np.array(cars, dtype=np.int64), np.array(dx))

    # ------------------------------------------------------------------ step
    def step(self, action):
        self._row = self._decision_row()
        self._x_decision = float(self.vehicle.position[0])
        self._last_state = None
        self._features = None
        return super().step(action)

    def _step_outcome(self) -> tuple[int, float, bool]:
        lane = int(self.vehicle.target_lane_index[2])
        return lane, float(self.terrain[self._row, lane]), bool(self.vehicle.crashed)

    def _rewards(self, action) -> dict[str, float]:
        if self._features is None:
            lane, tv, crashed = self._step_outcome()
            # step_features's phi (thesis 4.2.1), in plain floats: the terrain value in the
            # lane the step ends in, -1 / +0.5 for a collision / none
            phi = [0.0] * (self.lanes + 1)
            phi[lane] = tv
            phi[self.lanes] = COLLISION_VALUE if crashed else NO_COLLISION_VALUE
            self._features = dict(zip(self._feature_names, phi, strict=True))
        return dict(self._features)

    def _reward(self, action) -> float:
        return float(sum(self._rewards(action).values()))

    def _info(self, obs, action=None) -> dict:
        lane, tv, crashed = self._step_outcome()
        feats = self._rewards(action)
        # "paved" is off_paved's complement (lanegame.road), on the one float
        return {"features": feats, "lane": lane, "row": self._row, "terrain": tv,
                "paved": tv > 0, "crashed": crashed,
                "speed": float(self.vehicle.speed), "action": action}

    def _is_terminated(self) -> bool:
        return bool(self.vehicle.crashed)

    def _is_truncated(self) -> bool:
        return bool(self.time >= self.config["duration"])

    # ------------------------------------------------------------------ rendering
    def render_with_terrain(self, alpha: float = 0.45) -> np.ndarray:
        """An rgb frame (H, W, 3) of highway-env's renderer with the terrain cells blended
        onto the road (paved: grey-green, unpaved: brown)."""
        if self.viewer is None:  # type: ignore[has-type]
            from highway_env.envs.common.graphics import EnvViewer

            self.viewer = EnvViewer(self)
        # highway-env stops drawing when SDL_VIDEODRIVER=dummy; offscreen drawing works anyway
        self.viewer.enabled = True
        frame = np.array(self.render(), dtype=np.float64)
        # blend only the grey road pixels, so the vehicles keep their colours
        grey = (np.ptp(frame, axis=2) < 1.0)
        surf = self.viewer.sim_surface
        g = self.geometry
        H, W = frame.shape[:2]
        x_left = surf.origin[0]
        x_right = x_left + W / surf.scaling
        n0 = int(np.floor((x_left - self._origin) / g.row_length))
        n1 = int(np.ceil((x_right - self._origin) / g.row_length))
        for n in range(n0, n1 + 1):
            xa = self._origin + n * g.row_length
            for k in range(self.lanes):
                v = self.terrain[n % self.rows, k]
                color = np.array([90, 170, 90]) if v > 0 else np.array([150, 95, 40])
                ya = (k - 0.5) * g.lane_width
                (px0, py0) = surf.pos2pix(xa, ya)
                (px1, py1) = surf.pos2pix(xa + g.row_length, ya + g.lane_width)
                px0, px1 = max(px0, 0), min(px1, W)
                py0, py1 = max(py0, 0), min(py1, H)
                if px1 > px0 and py1 > py0:
                    block = frame[py0:py1, px0:px1]
                    m = grey[py0:py1, px0:px1]
                    block[m] = (1 - alpha) * block[m] + alpha * color
            # a thin line at each row boundary
            px, _ = surf.pos2pix(xa, 0.0)
            if 0 <= px < W:
                frame[:, px] = 0.7 * frame[:, px]
        return frame.astype(np.uint8)


def make_env(road, options: HighwayOptions | None = None,
             render_mode: str | None = None) -> TerrainHighwayEnv:
    """A bare :class:`TerrainHighwayEnv` (no gymnasium wrappers: the drive loops call it
    directly; ``gymnasium.make(ENV_ID, road=..., options=...)`` gives the wrapped one)."""
    return TerrainHighwayEnv(road, options, render_mode)


class HighwaySession:
    """The :class:`lanegame.adapters.base.Session` of a :class:`TerrainHighwayEnv`.

    A restart after a crash (``reset`` without a seed) carries the traffic ahead over into the
    new episode when ``carry_traffic`` (the grid's traffic does not vanish at a collision).
    ``observer``: the ego's collision check is off after every reset, so an observation drive
    never crashes (the traffic cars check none either, as in highway-fast)."""

    def __init__(self, env: TerrainHighwayEnv, carry_traffic: bool = True,
                 observer: bool = False):
        self.env = env
        self.geometry = env.geometry
        self.depth = env.depth
        self.carry_traffic = carry_traffic
        self.observer = observer
        self._carry: list[tuple[int, float]] = []

    def reset(self, seed: int | None = None, start_row: int = 0,
              start_lane: int | None = None) -> GridObservation:
        carry = self._carry if seed is None and self.carry_traffic else []
        self._carry = []
        self.env.reset(seed=seed, options={"start_row": start_row, "start_lane": start_lane})
        for lane, dx in carry:
            self.insert(lane, dx)
        if self.observer:
            self.env.vehicle.check_collisions = False
        return self.observe()

    def observe(self) -> GridObservation:
        return self.env.last_grid_observation()

    def decision_state(self) -> tuple[int, int, list[int], list[float]]:
        """:meth:`observe` as plain lists (:class:`lanegame.adapters.base.Session`)."""
        return self.env.last_grid_state()

    def act(self, action: int) -> tuple[bool, bool]:
        _, _, terminated, truncated, info = self.env.step(int(action))
        if terminated or truncated:
            self._carry = self.env.carried_traffic()
        return bool(info["crashed"]), bool(terminated or truncated)

    def traffic(self) -> list[tuple[object, int, float]]:
        env = self.env
        ego = env.vehicle
        ex = float(ego.position[0])
        return [(v, env._lane_of(v), float(v.position[0] - ex))
                for v in env.road.vehicles if v is not ego]

    def insert(self, lane: int, dx: float) -> None:
        self.env.insert_car(lane, dx)


class HighwayAdapter(Adapter):
    """The shared driver (:class:`lanegame.adapters.base.Adapter`) on highway-env: one fresh
    :class:`TerrainHighwayEnv` per drive (and one for all episodes of ``demo_features``)."""

    name = "highway"

    def session(self, road: Road, options: HighwayOptions | None = None) -> HighwaySession:
        return HighwaySession(make_env(road, options))

    def arrival_session(self, road: Road, steps: int,
                        options: HighwayOptions | None = None) -> HighwaySession:
        """An observer session whose single episode covers all ``steps`` (the traffic is the
        env's own either way: arrival process, free-lane rule, ``vehicles_cap``,
        constant/IDM/MOBIL dynamics)."""
        options = options or HighwayOptions()
        if options.max_episode_steps <= steps:
            options = replace(options, max_episode_steps=steps + 1)
        return HighwaySession(make_env(road, options), observer=True)

    def close_session(self, session: HighwaySession) -> None:
        session.env.close()


ADAPTER = HighwayAdapter()
#: The adapter contract (:mod:`lanegame.adapters.registry`): ``drive_records(road, policy,
#: steps, seed, options=None, progress=False)``, ``demo_features(road, policy, episodes, steps,
#: seed, options=None, gamma=GAMMA, progress=False)``, ``drive_many(road, policy, steps, seeds,
#: workers, options=None)`` and ``observed_arrivals(road, steps, seed, options=None)``.
drive_records = ADAPTER.drive_records
demo_features = ADAPTER.demo_features
drive_many = ADAPTER.drive_many
observed_arrivals = ADAPTER.observed_arrivals
traffic_options = HighwayOptions.from_traffic


def drive_frames(road, policy: Policy, steps: int, seed: int,
                 options: HighwayOptions | None = None, frames: int = 6
                 ) -> list[tuple[int, np.ndarray]]:
    """Drive ``policy`` for ``steps`` decisions headless and render ``frames`` of them (evenly
    spaced) with the terrain drawn on the road: ``(step, image)`` pairs, each image an RGB
    array ``(height, width, 3)``. The adapter renders;
    :func:`lanegame.evaluation.files.write_frames` writes them as PNG files."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from ..grid.space import car_space
    from .base import policy_action
    from .geometry import to_config

    road = as_road(road)
    check_policy(road, policy)
    env = make_env(road, options, render_mode="rgb_array")
    space = car_space(road.lanes, road.region_length)
    rng = generator(seed)
    env.reset(seed=env_seed(seed))
    keep = set(np.linspace(0, max(steps - 1, 0), num=min(frames, steps)).astype(int).tolist())
    out = []
    for t in range(int(steps)):
        obs = env.grid_observation()
        a = policy_action(policy, to_config(space, obs.cars, obs.dx), obs.lane,
                          obs.row % road.rows, rng)
        _, _, term, trunc, info = env.step(a)
        if t in keep:
            out.append((t, env.render_with_terrain()))
        if term or trunc:
            env.reset(options={"start_row": (obs.row + 1) % road.rows,
                               "start_lane": info["lane"]})
    env.close()
    return out
