"""The demonstrations format: :class:`Demonstrations`, the steps of a set as flat arrays.

A demonstration set is a sequence of episodes driven on one road by a policy, a person or a
logged trajectory (docs/demonstrations.md). Each step is the thesis's state, action and
features (thesis 4.2.1; docs/model.md section 1):

- the decision state ``(lane, row, c_1..c_L)``: the lane the decision is taken in (0-based,
  0 = the leftmost), the road row about to be driven (0-based, along the road, cyclic) and the
  nearest-car vector (window row 1..D of the nearest car per lane, 0 for none);
- the action (0 left, 1 stay, 2 right);
- the step's features ``phi`` over ``feature_names(L)`` (``lane_1..lane_L, no_collision``) and
  its collision flag.

On disk a set is a Minari dataset (``lanegame.demos.store``) whose observations are
``lanegame/GridRoad-v0``'s (``[lane, region, row in region, c_1..c_L]``) and a Parquet table
of the same steps. This module holds the in-memory form and the mathematics on it; it imports
numpy and :mod:`lanegame.grid` only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from ..grid.space import N_ACTIONS, car_space, collision_value, feature_names, next_lane_map

__all__ = ["FORMAT_VERSION", "Demonstrations", "observation_nvec"]

#: bumped when the layout of the set changes (written into the dataset's metadata)
FORMAT_VERSION = 1


def observation_nvec(lanes: int, rows: int, region_length: int) -> np.ndarray:
    """``nvec`` of ``lanegame/GridRoad-v0``'s ``MultiDiscrete`` observation space on a road of
    ``rows`` rows, ``lanes`` lanes and region length ``D``: ``[L, N/D, D, D+1, ..., D+1]``
    (:mod:`lanegame.envs.grid_road`)."""
    D = int(region_length)
    return np.array([lanes, rows // D, D] + [D + 1] * lanes, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class Demonstrations:
    """A demonstration set in memory: ``n`` steps of ``E`` episodes, flat in episode order.

    Arrays (all of length ``n``, steps of one episode contiguous and in order):

    - ``episode`` (n,) int64 episode number 0..E-1, ``step`` (n,) int64 step within it;
    - ``lane`` (n,) int64 the decision lane, ``row`` (n,) int64 the road row of the decision,
      ``cars`` (n, L) int64 the nearest-car vector, ``action`` (n,) int64;
    - ``features`` (n, k) float64, k = L + 1, in ``feature_names(L)`` order;
      ``collision`` (n,) bool.

    ``final`` (E, 3) int64 holds each episode's state after its last step ``(lane, row,
    -1)`` and ``final_cars`` (E, L) its nearest cars (Minari stores ``T + 1`` observations).

    ``road`` the road's name, ``road_source`` its file (or the built-in's name), ``lanes``,
    ``rows``, ``region_length``, ``terrain`` (N, L) the road's terrain; ``source`` what drove
    the set (``kind`` = ``policy`` / ``human`` / ``trajectory`` and its details: policy,
    backend, traffic, trajectory file, ego id), ``seed`` the seed (None for a person or a
    trace); ``meta`` anything else that was stored with the set.
    """

    road: str
    road_source: str
    lanes: int
    rows: int
    region_length: int
    terrain: np.ndarray = field(repr=False)
    episode: np.ndarray = field(repr=False)
    step: np.ndarray = field(repr=False)
    lane: np.ndarray = field(repr=False)
    row: np.ndarray = field(repr=False)
    cars: np.ndarray = field(repr=False)
    action: np.ndarray = field(repr=False)
    features: np.ndarray = field(repr=False)
    collision: np.ndarray = field(repr=False)
    final_lane: np.ndarray = field(repr=False)
    final_row: np.ndarray = field(repr=False)
    final_cars: np.ndarray = field(repr=False)
    source: dict = field(default_factory=dict)
    seed: int | None = None
    meta: dict = field(default_factory=dict, repr=False)

    # -- shape ------------------------------------------------------------------------------
    @property
    def n_steps(self) -> int:
        return int(self.action.shape[0])

    @property
    def n_episodes(self) -> int:
        return int(self.final_lane.shape[0])

    @property
    def episode_lengths(self) -> np.ndarray:
        """(E,) int64 steps per episode."""
        return np.bincount(self.episode, minlength=self.n_episodes).astype(np.int64)

    @property
    def feature_names(self) -> tuple[str, ...]:
        return feature_names(self.lanes)

    @cached_property
    def next_lane(self) -> np.ndarray:
        """(n,) the lane each step ends in: ``clamp(lane + action - 1)`` (actions outside
        {0, 1, 2} clipped; :meth:`check_road` refuses them)."""
        return next_lane_map(self.lanes)[self.lane, np.clip(self.action, 0, N_ACTIONS - 1)]

    def config(self) -> np.ndarray:
        """(n,) the car-configuration index of each step (:class:`lanegame.grid.CarSpace`;
        ``ValueError`` for an unreachable vector)."""
        return car_space(self.lanes, self.region_length).index(self.cars).astype(np.int64)

    # -- observations as lanegame/GridRoad-v0 shows them -----------------------------------
    def observation_nvec(self) -> np.ndarray:
        return observation_nvec(self.lanes, self.rows, self.region_length)

    def episode_observations(self, e: int) -> np.ndarray:
        """(T + 1, 3 + L) int64 the observations of episode ``e``: the T decision states and
        the state after the last step, as ``lanegame/GridRoad-v0``'s ``[lane, region, row in
        region, c_1..c_L]``."""
        sl = self.episode_slice(e)
        lanes = np.append(self.lane[sl], self.final_lane[e])
        rows = np.append(self.row[sl], self.final_row[e])
        cars = np.vstack([self.cars[sl], self.final_cars[e][None, :]])
        region, within = np.divmod(rows, self.region_length)
        return np.column_stack([lanes, region, within, cars]).astype(np.int64)

    def episode_slice(self, e: int) -> slice:
        starts = self.episode_starts()
        return slice(int(starts[e]), int(starts[e + 1]))

    def episode_starts(self) -> np.ndarray:
        """(E + 1,) offsets of the episodes into the step arrays."""
        return np.concatenate([[0], np.cumsum(self.episode_lengths)]).astype(np.int64)

    def check_road(self, road: Any, where: str) -> None:
        """Refuse (one-line :class:`lanegame.errors.UserError` starting with ``where``) a set
        a learner on ``road`` cannot use: other lanes, region length or observation space
        (``lanegame/GridRoad-v0``'s on the road), no steps, or actions outside {0, 1, 2}."""
        from ..errors import UserError

        if self.lanes != road.lanes:
            raise UserError(f"{where}: lanes: the set has {self.lanes}, road {road.name} has "
                            f"{road.lanes}")
        if self.region_length != road.region_length:
            raise UserError(f"{where}: region_length: the set has {self.region_length}, road "
                            f"{road.name} has {road.region_length}")
        mine = self.observation_nvec()
        theirs = observation_nvec(road.lanes, road.rows, road.region_length)
        if not np.array_equal(mine, theirs):
            raise UserError(f"{where}: observation space MultiDiscrete({mine.tolist()}) is "
                            f"not road {road.name}'s MultiDiscrete({theirs.tolist()}) "
                            f"({self.rows} rows against {road.rows})")
        if self.n_episodes == 0 or self.n_steps == 0:
            raise UserError(f"{where}: empty set ({self.n_episodes} episodes, {self.n_steps} "
                            f"steps)")
        bad = np.flatnonzero((self.action < 0) | (self.action >= N_ACTIONS))
        if bad.size:
            i = int(bad[0])
            raise UserError(f"{where}: episode {int(self.episode[i])}, step "
                            f"{int(self.step[i])}: action {int(self.action[i])} outside "
                            f"{{0, 1, 2}} (0 left, 1 stay, 2 right; {bad.size} such steps)")
        for name, arr, hi in (("lane", self.lane, self.lanes), ("row", self.row, self.rows)):
            out = np.flatnonzero((arr < 0) | (arr >= hi))
            if out.size:
                i = int(out[0])
                raise UserError(f"{where}: episode {int(self.episode[i])}, step "
                                f"{int(self.step[i])}: {name} {int(arr[i])} outside "
                                f"0..{hi - 1}")

    # -- the mathematics --------------------------------------------------------------------
    def feature_sums(self, gamma: float) -> np.ndarray:
        """(E, k) discounted feature sums ``sum_t gamma^t phi_t`` per episode (thesis 4.2.1):
        their mean is the Monte Carlo ``mu_E`` the learners see.

        The sum runs step by step with ``g *= gamma``, in the order and with the operations of
        :func:`lanegame.grid.simulate`, so a set of the grid's drives gives bit for bit the
        sums the simulator returned for them (episodes of unequal length are padded with zero
        features, which add nothing)."""
        E, k = self.n_episodes, self.lanes + 1
        lengths = self.episode_lengths
        T = int(lengths.max()) if E else 0
        padded = np.zeros((E, T, k))
        padded[self.episode, self.step] = self.features
        mu = np.zeros((E, k))
        g = 1.0
        for t in range(T):
            mu += g * padded[:, t]
            g *= gamma
        return mu

    def mu(self, gamma: float) -> np.ndarray:
        """(k,) the Monte Carlo feature expectations ``mu_E``: :meth:`feature_sums` averaged
        over the episodes."""
        return self.feature_sums(gamma).mean(axis=0)

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def from_records(cls, road: Any, records: Any, steps: int, source: dict,
                     seed: int | None, meta: dict | None = None) -> Demonstrations:
        """A set from :class:`lanegame.grid.Records` of ``steps + 1`` decisions per episode
        (fields (steps + 1, E)): the first ``steps`` are the demonstrations, the last one's
        decision state is each episode's final observation. The features are rebuilt from
        the road's terrain (float64) and the collision flags, as the simulator sums them."""
        T = int(steps)
        lane_all = np.asarray(records.prev_lane, dtype=np.int64)
        if lane_all.shape[0] != T + 1:
            raise ValueError(f"records hold {lane_all.shape[0]} decisions, expected {T + 1}")
        E = lane_all.shape[1]
        L, D = road.lanes, road.region_length
        space = car_space(L, D)
        cars_all = space.configs[np.asarray(records.config, dtype=np.int64)].astype(np.int64)
        # (T, E) -> episode-major flat arrays
        def flat(a):
            return np.ascontiguousarray(np.swapaxes(a[:T], 0, 1)).reshape(E * T, *a.shape[2:])

        lane = flat(lane_all)
        row = flat(np.asarray(records.row, dtype=np.int64))
        action = flat(np.asarray(records.action, dtype=np.int64))
        new_lane = flat(np.asarray(records.lane, dtype=np.int64))
        collision = flat(np.asarray(records.collision, dtype=bool))
        features = np.zeros((E * T, L + 1))
        terrain = np.asarray(road.terrain, dtype=np.float64)
        features[np.arange(E * T), new_lane] = terrain[row % road.rows, new_lane]
        features[:, L] = collision_value(collision)
        return cls(
            road=road.name, road_source=str(road.source), lanes=L, rows=road.rows,
            region_length=D, terrain=terrain,
            episode=np.repeat(np.arange(E, dtype=np.int64), T),
            step=np.tile(np.arange(T, dtype=np.int64), E), lane=lane, row=row,
            cars=flat(cars_all), action=action, features=features, collision=collision,
            final_lane=lane_all[T].copy(), final_row=np.asarray(records.row)[T].astype(np.int64),
            final_cars=cars_all[T].copy(), source=dict(source), seed=seed, meta=dict(meta or {}))

    @classmethod
    def from_episodes(cls, road: Any, episodes: list[dict], source: dict, seed: int | None,
                      meta: dict | None = None) -> Demonstrations:
        """A set from per-episode dicts with arrays ``lane``, ``row``, ``cars`` (T + 1
        decision states: the last is the state after the final step), ``action`` (T,) and
        ``collision`` (T,). Features are rebuilt from the road's terrain."""
        L = road.lanes
        terrain = np.asarray(road.terrain, dtype=np.float64)
        parts: dict[str, list] = {k: [] for k in ("episode", "step", "lane", "row", "cars",
                                                  "action", "collision")}
        finals: dict[str, list] = {"lane": [], "row": [], "cars": []}
        for e, ep in enumerate(episodes):
            lane = np.asarray(ep["lane"], dtype=np.int64)
            T = lane.shape[0] - 1
            parts["episode"].append(np.full(T, e, dtype=np.int64))
            parts["step"].append(np.arange(T, dtype=np.int64))
            parts["lane"].append(lane[:T])
            parts["row"].append(np.asarray(ep["row"], dtype=np.int64)[:T])
            parts["cars"].append(np.asarray(ep["cars"], dtype=np.int64).reshape(T + 1, L)[:T])
            parts["action"].append(np.asarray(ep["action"], dtype=np.int64).reshape(T))
            parts["collision"].append(np.asarray(ep["collision"], dtype=bool).reshape(T))
            finals["lane"].append(int(lane[T]))
            finals["row"].append(int(np.asarray(ep["row"])[T]))
            finals["cars"].append(np.asarray(ep["cars"], dtype=np.int64).reshape(T + 1, L)[T])
        cat = {k: (np.concatenate(v) if v else np.zeros((0, L) if k == "cars" else 0,
                                                         dtype=bool if k == "collision"
                                                         else np.int64))
               for k, v in parts.items()}
        new_lane = next_lane_map(L)[cat["lane"], np.clip(cat["action"], 0, N_ACTIONS - 1)]
        n = cat["action"].shape[0]
        features = np.zeros((n, L + 1))
        features[np.arange(n), new_lane] = terrain[cat["row"] % road.rows, new_lane]
        features[:, L] = collision_value(cat["collision"])
        return cls(
            road=road.name, road_source=str(road.source), lanes=L, rows=road.rows,
            region_length=road.region_length, terrain=terrain, features=features,
            final_lane=np.asarray(finals["lane"], dtype=np.int64),
            final_row=np.asarray(finals["row"], dtype=np.int64),
            final_cars=np.asarray(finals["cars"], dtype=np.int64).reshape(-1, L),
            source=dict(source), seed=seed, meta=dict(meta or {}), **cat)

    # -- tables -----------------------------------------------------------------------------
    def to_frame(self):
        """The steps as a pandas DataFrame: ``episode, step, lane, row, c_1..c_L, action,
        next_lane, collision`` and the features by name (one row per step)."""
        import pandas as pd

        cols: dict[str, Any] = {"episode": self.episode, "step": self.step, "lane": self.lane,
                                "row": self.row}
        for k in range(self.lanes):
            cols[f"c_{k + 1}"] = self.cars[:, k]
        cols["action"] = self.action
        cols["next_lane"] = self.next_lane
        cols["collision"] = self.collision
        for j, name in enumerate(self.feature_names):
            cols[name] = self.features[:, j]
        return pd.DataFrame(cols)

    def describe(self) -> str:
        """One line: road, episodes, steps and the source."""
        what = ", ".join(f"{k} {v}" for k, v in self.source.items() if v not in (None, ""))
        return (f"{self.road}: {self.n_episodes} episode(s), {self.n_steps} steps "
                f"({self.lanes} lanes, region length {self.region_length}); {what}")
