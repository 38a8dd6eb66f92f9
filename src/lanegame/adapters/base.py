"""The one driver of every simulator backend: drives, demonstrations, arrivals, policy checks.

A simulator adapter (:mod:`lanegame.adapters.highway`, :mod:`lanegame.adapters.sumo`) supplies
a :class:`Session`: a running simulation of the thesis road (docs/model.md section 1) that can
be *reset*, *observed* as the grid's state, *acted* on with a grid action, and that *inserts
traffic* (the grid's arrivals, and the cars carried over a restart). Everything else is written
once, here, on top of that interface:

- :func:`check_policy`: a policy fits a road (actions, lanes, period, car configurations);
- :func:`drive`: the grid's decision loop in a simulator, producing :class:`lanegame.grid.Records`;
- :func:`episode_features` / :func:`records_features`: discounted feature sums (thesis 4.2.1),
  the Monte Carlo demonstrations of the expert;
- :func:`observe_arrivals`: what an observer at the window's far edge sees of the traffic
  (the input of ``lanegame calibrate``);
- :class:`Adapter`: ``drive_records``, ``demo_features``, ``drive_many`` and
  ``observed_arrivals`` for one backend, given its session factory. Each adapter module exports
  these four as module-level functions, and ``traffic_options(traffic, base=None)``, its options
  for a :class:`lanegame.traffic.Traffic` (the contract
  :mod:`lanegame.adapters.registry` loads).

Only numpy and :mod:`lanegame.grid` are imported, so this module works without either
simulator installed.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Hashable, Iterable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ..errors import UserError
from ..grid.model import GAMMA
from ..grid.simulator import Records
from ..grid.space import (
    COLLISION_VALUE,
    N_ACTIONS,
    NO_COLLISION_VALUE,
    STAY,
    Policy,
    car_space,
    next_lane_map,
)
from ..road import Road
from ..seeds import env_seed, episode_seeds, generator
from .geometry import Geometry, config_index

__all__ = [
    "Adapter",
    "GridObservation",
    "Session",
    "as_road",
    "check_policy",
    "drive",
    "episode_features",
    "observe_arrivals",
    "policy_action",
    "records_features",
    "step_features",
]


@dataclass(frozen=True)
class GridObservation:
    """What a session shows the grid policy at a decision.

    ``lane`` the ego's grid lane (0-based; after a lane change: the target lane), ``row`` the
    terrain row (0-based, along the road, cyclic) the ego is about to drive, ``cars`` (L,) the
    nearest-car vector (:func:`~lanegame.adapters.geometry.discretise`, possibly unreachable),
    ``dx`` (L,) optional distances [m] of those cars for
    :func:`~lanegame.adapters.geometry.resolve_conflicts`'s tie-break."""

    lane: int
    row: int
    cars: np.ndarray
    dx: np.ndarray | None = None


class Session(Protocol):
    """A running simulation of one road, as the driver needs it.

    - ``reset(seed=None, start_row=0, start_lane=None)`` starts an episode with the ego at
      terrain row ``start_row`` in grid lane ``start_lane`` (None: drawn from the session's
      generator); ``seed`` reseeds that generator (None continues it). A reset after an episode
      ended without ``seed`` is a *restart*: traffic the simulator keeps is not lost.
    - ``observe()`` -> :class:`GridObservation` of the current decision.
    - ``act(action)`` applies a grid action (0 left, 1 stay, 2 right) for one decision period
      and returns ``(collided, episode_over)`` (a crash ends highway-env's episode; SUMO's
      never ends).
    - ``traffic()`` -> the traffic cars on the road as ``(id, grid lane, dx)``, ``dx = x_car -
      x_ego`` [m]; ``insert(lane, dx)`` adds one ``dx`` metres ahead of the ego (the session's
      arrival process calls it each step, after the cars moved and before the observation:
      docs/model.md section 1, step 2).
    - ``geometry`` (:class:`~lanegame.adapters.geometry.Geometry`) and ``depth`` (``D``).
    - optionally ``decision_state()`` -> ``(lane, row, cars, dx)``: the values of
      ``observe()`` as plain Python (``cars`` a list of L ints, ``dx`` a list of L floats or
      None); :func:`drive` reads it when a session has it, saving the arrays per decision.
    """

    geometry: Geometry
    depth: int

    def reset(self, seed: int | None = None, start_row: int = 0,
              start_lane: int | None = None) -> Any: ...

    def observe(self) -> GridObservation: ...

    def act(self, action: int) -> tuple[bool, bool]: ...

    def traffic(self) -> Iterable[tuple[Hashable, int, float]]: ...

    def insert(self, lane: int, dx: float) -> None: ...


def as_road(road: Any) -> Road:
    """A :class:`Road` from a Road, a built-in road name, or a road file (``.toml``, or a SUMO
    ``.net.xml`` whose lanes carry terrain)."""
    if isinstance(road, Road):
        return road
    from ..scenarios import load_road

    return load_road(os.fspath(road) if isinstance(road, os.PathLike) else str(road))


def check_policy(road: Road, policy: Policy) -> None:
    """Refuse (:class:`UserError`) a policy whose table ``(C, L, R, 3)`` does not fit ``road``:
    3 actions, the road's ``L`` lanes, a period ``R`` dividing its ``N`` rows, and one row per
    car configuration ``C`` of ``car_space(L, D)`` (docs/model.md section 1)."""
    table = policy.table
    if table.shape[-1] != N_ACTIONS or policy.lanes != road.lanes or road.rows % policy.period \
            or table.shape[0] != car_space(road.lanes, road.region_length).size:
        raise UserError(f"policy {policy.name!r}: table {table.shape} does not fit road "
                        f"{road.name!r} ({road.rows} rows x {road.lanes} lanes, region length "
                        f"{road.region_length})")


def policy_action(policy: Policy, config: int, lane: int, row: int,
                  rng: np.random.Generator) -> int:
    """Draw an action from ``policy.table[config, lane, row % policy.period]`` with one
    uniform, as the grid simulator does (inverse CDF over left, stay, right)."""
    table = policy.table
    r = row % policy.period
    # item() reads plain floats (no array view per call); the sum is the same float64 add
    p0, p1 = table.item(config, lane, r, 0), table.item(config, lane, r, 1)
    u = rng.random()
    return int(u >= p0) + int(u >= p0 + p1)


_RECORD_DTYPES = (("lane", np.int8), ("prev_lane", np.int8), ("row", np.int32),
                  ("config", np.int32), ("action", np.int8), ("terrain", np.float32),
                  ("collision", bool), ("region", np.int16))


def drive(session: Session, policy: Policy, terrain: np.ndarray, region_length: int,
          steps: int, seed: int, progress: bool = False, restart: str = "continue") -> Records:
    """Drive a grid ``policy`` for exactly ``steps`` decisions through ``session``.

    The grid's step (docs/model.md section 1) in a simulator: observe ``(lane, row, c)``, map
    ``c`` to a reachable configuration (:func:`~lanegame.adapters.geometry.to_config`), draw
    the action from ``policy.table[config, lane, row % R]`` with
    :func:`lanegame.seeds.generator` ``(seed)``, act (the session is reset with
    :func:`lanegame.seeds.env_seed` ``(seed)``). The step's lane is ``clamp(lane + a - 1)``, its
    terrain ``terrain[row, lane]``; ``collision`` is the simulator's crash flag. When the
    simulator ends an episode (a crash in highway-env) the collision is counted and the session
    restarts (``restart="continue"``: at the next terrain row, in the lane the ego was heading
    for, as the grid agent drives on after a collision; ``restart="fresh"``: row 0 and a random
    lane), until ``steps`` decisions are spent, so rates are per step as on the grid.

    ``terrain`` (N, L); ``policy.table`` (C, L, R, 3) with R dividing N. Returns
    :class:`Records` with every field of shape (steps, 1).
    """
    terrain = np.asarray(terrain, dtype=np.float64)
    N, L = terrain.shape
    D = int(region_length)
    space = car_space(L, D)
    if policy.table.shape[0] != space.size or policy.lanes != L or N % policy.period:
        raise ValueError(f"policy {policy.name!r} table {policy.table.shape} does not fit a road "
                         f"of {N} rows x {L} lanes with region length {D}")
    if restart not in ("continue", "fresh"):
        raise ValueError("restart must be 'continue' or 'fresh'")
    rng = generator(seed)
    # one uniform per decision, drawn at once: the same stream as one rng.random() per step
    # (policy_action's draw), for a fraction of the calls
    uniforms = rng.random(int(steps)).tolist()
    # the session's own randomness (start lane, arrivals) gets an independent child seed
    reset_seed = env_seed(seed)
    next_lane = next_lane_map(L).tolist()
    powers, lookup = space.powers.tolist(), space.lookup  # to_config's, taken once
    if lookup.size <= 1 << 16:  # a list reads an element faster; (D+1)^L codes, 7,776 for 5x5
        lookup = lookup.tolist()
    terrain_rows = terrain.tolist()  # plain floats: one list lookup per step
    # the records are collected as plain lists and converted once at the end (the same
    # values: every field is an integer, a bool or a float64 terrain value cast to float32)
    cols: dict[str, list] = {k: [] for k, _ in _RECORD_DTYPES}
    (lane_c, prev_c, row_c, config_c, action_c, terrain_c, coll_c, region_c) = (
        cols[k] for k, _ in _RECORD_DTYPES)
    table = policy.table
    period = policy.period
    state = getattr(session, "decision_state", None)
    session.reset(seed=reset_seed)
    iterator: Iterable[int] = range(steps)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="drive", unit="step", leave=False)
    item = table.item
    act = session.act
    # to_config of a vector whose cars are in distinct rows depends on the vector alone (no
    # tie-break by distance): such a vector's index is kept, keyed by the tuple of its L rows
    # (a drive meets a few hundred; a dictionary read costs less than the code's sum)
    known: dict[tuple, int] = {}
    for t in iterator:
        if state is not None:
            lane, row, cars, dx = state()
            row %= N
            key = tuple(cars)
            config = known.get(key, -1)
            if config < 0:
                config = config_index(cars, dx, D, powers, lookup)  # to_config
                taken = [c for c in cars if c > 0]
                if len(set(taken)) == len(taken):
                    known[key] = config
        else:
            obs = session.observe()
            lane, row, cars, dx = int(obs.lane), int(obs.row) % N, obs.cars, obs.dx
            config = config_index(cars, dx, D, powers, lookup)  # to_config
        # policy_action, inlined (once per decision): inverse CDF over left, stay, right
        r = row % period
        p0 = item(config, lane, r, 0)
        u = uniforms[t]
        action = int(u >= p0) + int(u >= p0 + item(config, lane, r, 1))
        new_lane = next_lane[lane][action]
        collided, done = act(action)
        lane_c.append(new_lane)
        prev_c.append(lane)
        row_c.append(row)
        config_c.append(config)
        action_c.append(action)
        terrain_c.append(terrain_rows[row][new_lane])
        coll_c.append(bool(collided))
        region_c.append(row // D)
        if done and t + 1 < steps:
            if restart == "continue":
                session.reset(seed=None, start_row=(row + 1) % N, start_lane=new_lane)
            else:
                session.reset(seed=None)
    rec = {k: np.array(cols[k], dtype=dt).reshape(steps, 1) for k, dt in _RECORD_DTYPES}
    return Records(**rec)


def records_features(records: Records, terrain: np.ndarray | None = None,
                     gamma: float = GAMMA) -> np.ndarray:
    """Discounted feature sums ``sum_t gamma^t phi_t`` (thesis 4.2.1) of recorded drives.

    ``records`` fields of shape (T, E); returns (E, k), k = L + 1, in
    :func:`lanegame.grid.feature_names` order: feature j < L adds the step's terrain value
    when the step ends in lane j, feature L adds -1 on a collision and +0.5 otherwise. The
    discount runs over the whole drive (collisions do not restart it, as on the grid).
    ``terrain`` (N, L) is used to recompute the terrain values from ``row`` and ``lane``
    (when None the recorded ``terrain`` field is used); L is taken from it, else from the
    recorded lanes' maximum (pass ``terrain`` when some lane is never visited).
    """
    lane = np.asarray(records.lane, dtype=np.int64)
    T, E = lane.shape
    if terrain is not None:
        terrain = np.asarray(terrain, dtype=np.float64)
        L = terrain.shape[1]
        tv = terrain[np.asarray(records.row) % terrain.shape[0], lane]
    else:
        L = int(lane.max()) + 1
        tv = np.asarray(records.terrain, dtype=np.float64)
    disc = gamma ** np.arange(T, dtype=np.float64)  # (T,)
    mu = np.zeros((E, L + 1))
    onehot = lane[..., None] == np.arange(L)  # (T, E, L)
    mu[:, :L] = np.einsum("t,te,tel->el", disc, tv, onehot)
    coll = np.where(np.asarray(records.collision, dtype=bool), COLLISION_VALUE,
                    NO_COLLISION_VALUE)
    mu[:, L] = disc @ coll
    return mu


def step_features(lane: int, terrain_value: float, collided: bool, lanes: int) -> np.ndarray:
    """One step's feature vector phi (k,) (thesis 4.2.1): the terrain value in the slot of
    the lane the step ends in, and -1 / +0.5 for collision / none."""
    phi = np.zeros(lanes + 1)
    phi[lane] = terrain_value
    phi[lanes] = COLLISION_VALUE if collided else NO_COLLISION_VALUE
    return phi


def episode_features(drive_one: Callable[[int], Records], lanes: int, terrain: np.ndarray,
                     episodes: int, seed: int, gamma: float = GAMMA, progress: bool = False,
                     desc: str = "episodes") -> np.ndarray:
    """Discounted feature sums of ``episodes`` drives, shape (episodes, L + 1) (thesis 4.2.1):
    the Monte Carlo ``mu`` is its mean over episodes. ``drive_one(seed) -> Records`` drives one
    episode from a fresh reset; each episode's seed is drawn from ``seed``, so every backend's
    demonstrations are seeded alike."""
    seeds = episode_seeds(seed, episodes)
    out = np.empty((int(episodes), lanes + 1))
    iterator: Iterable[int] = range(int(episodes))
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=desc, unit="episode", leave=False)
    for e in iterator:
        out[e] = records_features(drive_one(int(seeds[e])), terrain, gamma)[0]
    return out


def observe_arrivals(session: Session, steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """What an observer at the window's far edge sees of a session's traffic over ``steps``.

    One episode from ``reset(seed=seed)`` (empty road, row 0, random lane); the ego keeps its
    lane (action stay) and its collisions are ignored. A car *arrives* in the step in which it
    is first seen inside the window, ``window_offset <= dx < window_offset + D * cell_length``
    ahead of the ego. Returns ``arrived`` (steps,) bool (at least one arrival in that step) and
    ``lanes`` (n,) int64, the grid lanes (0-based) of the arrivals in order (n >=
    arrived.sum(); two cars entering in one step both count for the lane distribution)."""
    steps = int(steps)
    session.reset(seed=int(seed))
    g = session.geometry
    near = g.window_offset
    far = near + session.depth * g.cell_length
    arrived = np.zeros(steps, dtype=bool)
    lanes: list[int] = []
    seen: set = set()  # the cars seen so far that are still on the road
    for t in range(steps):
        _, done = session.act(STAY)
        if done:  # pragma: no cover - the observer's sessions never end within ``steps``
            raise RuntimeError("the simulator ended the observation episode early")
        on_road = []
        for car, lane, dx in session.traffic():
            on_road.append(car)
            if car not in seen and near <= dx < far:
                seen.add(car)
                arrived[t] = True
                lanes.append(lane)
        seen.intersection_update(on_road)  # removed cars never come back: forget them
    return arrived, np.asarray(lanes, dtype=np.int64)


def _drive_chunk(args: tuple) -> list[Records]:
    """Worker of :meth:`Adapter.drive_many`: one process drives a chunk of seeds (module-level,
    so a spawned process can unpickle it; the adapter is found by its registry name)."""
    from .registry import get_backend

    name, road, policy, steps, seeds, options = args
    adapter = get_backend(name).load()
    return [adapter.drive_records(road, policy, steps, s, options) for s in seeds]


class Adapter:
    """A simulator backend's drives, demonstrations and arrivals, on its sessions.

    A subclass names its backend (``name``, the registry key) and supplies the sessions:
    :meth:`session` for drives (it may reuse a running simulation), and :meth:`arrival_session`
    for :meth:`observed_arrivals` (by default the same). :meth:`close_session` is called when a
    session made for one call is done. The methods are exported by the adapter module as
    module-level functions (``drive_records = ADAPTER.drive_records``, ...)."""

    name: str = ""

    # -- hooks
    def session(self, road: Road, options: Any = None) -> Session:
        raise NotImplementedError

    def arrival_session(self, road: Road, steps: int, options: Any = None) -> Session:
        return self.session(road, options)

    def close_session(self, session: Any) -> None:
        """Release a session made for one call (default: keep it)."""

    # -- the driver
    def drive_records(self, road: Any, policy: Policy, steps: int, seed: int,
                      options: Any = None, progress: bool = False,
                      session: Session | None = None) -> Records:
        """Drive grid ``policy`` for ``steps`` decisions on ``road`` (:func:`drive`; a collision
        is counted and the drive goes on). The policy reads ``policy.table[config, lane,
        row % policy.period]`` on the discretised state; actions are drawn with
        ``generator(seed)``, the simulator and its arrivals get ``env_seed(seed)``
        (:mod:`lanegame.seeds`). Same
        seed, same records. Returns :class:`Records`, every field (steps, 1)."""
        road = as_road(road)
        check_policy(road, policy)
        own = session is None
        session = session or self.session(road, options)
        try:
            return drive(session, policy, road.terrain, road.region_length, int(steps),
                         int(seed), progress=progress)
        finally:
            if own:
                self.close_session(session)

    def demo_features(self, road: Any, policy: Policy, episodes: int, steps: int, seed: int,
                      options: Any = None, gamma: float = GAMMA,
                      progress: bool = False) -> np.ndarray:
        """Discounted feature sums of ``episodes`` drives of ``steps`` decisions (thesis
        4.2.1), each from a fresh reset (row 0, lane drawn, empty road) with its own seed drawn
        from ``seed``, all on one session; a crash inside an episode is counted and the drive
        goes on (as on the grid). Returns (episodes, k), k = L + 1, in ``feature_names(L)``
        order: the Monte Carlo ``mu_E`` is its mean over episodes (thesis: 500 episodes)."""
        road = as_road(road)
        check_policy(road, policy)
        session = self.session(road, options)
        try:
            return episode_features(
                lambda s: self.drive_records(road, policy, steps, s, options, session=session),
                road.lanes, road.terrain, episodes, seed, gamma, progress, f"{self.name} demos")
        finally:
            self.close_session(session)

    def drive_many(self, road: Any, policy: Policy, steps: int, seeds: Iterable[int],
                   workers: int, options: Any = None) -> list[Records]:
        """One :meth:`drive_records` per seed, in ``workers`` processes (``spawn`` context: one
        simulation per process, as libsumo needs; each process drives every ``workers``-th
        seed). ``workers <= 1`` drives in this process. Results are in ``seeds`` order and do
        not depend on ``workers``."""
        road = as_road(road)
        check_policy(road, policy)
        seeds = [int(s) for s in seeds]
        if workers <= 1 or len(seeds) <= 1:
            return [self.drive_records(road, policy, steps, s, options) for s in seeds]
        from ..workers import pool_size, process_pool

        workers = pool_size(workers, len(seeds))
        chunks = [seeds[i::workers] for i in range(workers)]
        jobs = [(self.name, road, policy, int(steps), c, options) for c in chunks]
        # Ctrl-C stops the simulators at once (lanegame.workers)
        with process_pool(workers, len(jobs), "spawn") as pool:
            parts = list(pool.map(_drive_chunk, jobs))
        out: list[Records | None] = [None] * len(seeds)
        for i, part in enumerate(parts):
            for j, rec in enumerate(part):
                out[i + j * workers] = rec
        return out  # type: ignore[return-value]

    def observed_arrivals(self, road: Any, steps: int, seed: int,
                          options: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """The traffic an observer at the window's far edge sees over ``steps`` steps
        (:func:`observe_arrivals`; ``lanegame calibrate``). Same seed, same arrays."""
        road = as_road(road)
        session = self.arrival_session(road, int(steps), options)
        try:
            return observe_arrivals(session, steps, seed)
        finally:
            self.close_session(session)
