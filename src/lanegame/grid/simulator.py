"""Batched simulator of the thesis road (docs/model.md section 1.2, thesis Appendix A ``simulate``)
and the expert heuristic (thesis 4.3.1).

Many episodes advance at once as numpy arrays. The true traffic (cars hidden behind the nearest
one included) is kept per episode as one integer code of the window (one base-(L+1) digit per
row); the agent observes only the nearest car per lane. One step:

1. every car moves one row nearer; the car in row D leaves;
2. with probability p a car appears in row 1, lane drawn from the lane weights;
3. the agent observes ``(lane, row, c)`` and draws an action from its policy table;
4. a collision is a car in row D of the agent's new lane (the episode goes on);
5. the agent advances one terrain row, cyclically over the road.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from ..stats import t_half
from .model import GAMMA
from .space import (
    N_ACTIONS,
    Policy,
    car_space,
    collision_value,
    next_lane_map,
)


@dataclass(frozen=True)
class Records:
    """Per-step records of a drive; every array has shape (steps, episodes).

    ``lane`` is the lane (0-based) the agent ends the step in, ``terrain`` that cell's value,
    ``collision`` whether the step collided, ``region`` the region (0-based) of the step's row,
    ``row`` the road row, ``config`` the car-configuration index and ``action`` the action
    (0 left, 1 stay, 2 right); ``prev_lane`` is the lane the decision was taken in."""

    lane: np.ndarray
    prev_lane: np.ndarray
    row: np.ndarray
    config: np.ndarray
    action: np.ndarray
    terrain: np.ndarray
    collision: np.ndarray
    region: np.ndarray


@dataclass(frozen=True)
class Drive:
    """Result of :func:`simulate`: ``features`` (episodes, k) discounted feature sums
    ``sum_t gamma^t phi_t``, and ``records`` when asked for."""

    features: np.ndarray
    steps: int
    gamma: float
    records: Records | None = None

    def mean_features(self) -> tuple[np.ndarray, np.ndarray]:
        """Monte Carlo ``mu`` and its Student-t 95% half-width (:func:`lanegame.stats.t_half`;
        infinite for a single episode), each shape (k,)."""
        n = self.features.shape[0]
        mean = self.features.mean(axis=0)
        half = (np.asarray(t_half(self.features, axis=0)) if n > 1
                else np.full_like(mean, np.inf))
        return mean, half


def simulate(terrain: np.ndarray, region_length: int, spawn_probability: float,
             lane_weights: np.ndarray | None, policy: Policy, episodes: int, steps: int,
             rng: np.random.Generator, gamma: float = GAMMA, record: bool = False,
             progress: bool = False) -> Drive:
    """Drive ``episodes`` episodes of ``steps`` steps at once.

    ``terrain`` (N, L); ``policy`` a :class:`Policy` whose table covers ``N`` rows or divides
    them. Episodes start in a uniformly drawn lane, on row 0, with an empty road."""
    terrain = np.asarray(terrain, dtype=np.float64)
    N, L = terrain.shape
    D = int(region_length)
    space = car_space(L, D)
    table = policy.table
    R = policy.period
    if table.shape[0] != space.size or table.shape[1] != L or N % R:
        raise ValueError(f"policy {policy.name!r} table {table.shape} does not fit a road of "
                         f"{N} rows x {L} lanes with region length {D}")
    w = np.ones(L) if lane_weights is None else np.asarray(lane_weights, dtype=np.float64)
    cum_w = np.cumsum(w / w.sum())
    cum_w[-1] = 1.0
    next_lane = next_lane_map(L)
    E = int(episodes)
    idx = np.arange(E)
    lane = rng.integers(0, L, size=E)
    row = 0
    # The true window (hidden cars included) is one base-(L+1) number per episode: digit of
    # row r is 1 + the lane of its car (0 for none), row D least significant. The shift of
    # step 1 is then one integer division, and a lookup table gives the observed config.
    B = L + 1
    code_config = window_configs(L, D)
    top = B ** (D - 1)
    window = np.zeros(E, dtype=np.int64)
    mu = np.zeros((E, L + 1))
    g = 1.0
    if record:
        rec = {k: np.empty((steps, E), dtype=dt) for k, dt in (
            ("lane", np.int8), ("prev_lane", np.int8), ("row", np.int32), ("config", np.int32),
            ("action", np.int8), ("terrain", np.float32), ("collision", bool),
            ("region", np.int16))}
    iterator: Iterable[int] = range(steps)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="simulate", unit="step", leave=False)
    p_left = np.ascontiguousarray(table[..., 0]).ravel()  # flat (C * L * R,)
    p_not_right = np.ascontiguousarray(table[..., 0] + table[..., 1]).ravel()
    collide = (space.configs == D).ravel()  # flat (C * L,)
    for t in iterator:
        # 1-2: traffic moves one row nearer (row D leaves), a car may spawn in row 1
        spawn = rng.random(E) < spawn_probability
        spawn_lane = np.searchsorted(cum_w, rng.random(E), side="right")
        window //= B
        window += np.where(spawn, spawn_lane + 1, 0) * top
        config = code_config[window]
        # 3: act on the observation (lane, row, nearest car per lane)
        cell = (config * L + lane) * R + row % R
        u = rng.random(E)
        action = (u >= p_left[cell]).astype(np.int64) + (u >= p_not_right[cell])
        new_lane = next_lane[lane, action]
        # 4: collision with a car in row D of the new lane
        collision = collide[config * L + new_lane]
        tv = terrain[row, new_lane]
        mu[idx, new_lane] += g * tv
        mu[:, L] += g * collision_value(collision)
        if record:
            rec["lane"][t] = new_lane
            rec["prev_lane"][t] = lane
            rec["row"][t] = row
            rec["config"][t] = config
            rec["action"][t] = action
            rec["terrain"][t] = tv
            rec["collision"][t] = collision
            rec["region"][t] = row // D
        lane = new_lane
        # 5: advance one terrain row
        row = (row + 1) % N
        g *= gamma
    return Drive(mu, steps, gamma, Records(**rec) if record else None)


_WINDOW_CACHE: dict[tuple[int, int], np.ndarray] = {}


def window_configs(lanes: int, depth: int) -> np.ndarray:
    """``config[w]`` for every true-window code ``w`` in ``[0, (L+1)^D)``: the index of the
    observed nearest-car configuration (:class:`lanegame.grid.CarSpace`).

    A window code holds one base-(L+1) digit per window row (1 + the lane of the row's car, 0
    for none; row D least significant), so the traffic step is one integer division; the
    gymnasium environments (:mod:`lanegame.envs`) step the same codes."""
    key = (lanes, depth)
    if key not in _WINDOW_CACHE:
        B = lanes + 1
        codes = np.arange(B ** depth, dtype=np.int64)
        cars = np.zeros((codes.size, lanes), dtype=np.int64)
        for r in range(1, depth + 1):  # ascending: nearer rows overwrite farther ones
            digit = (codes // B ** (depth - r)) % B
            has = digit > 0
            cars[np.flatnonzero(has), digit[has] - 1] = r
        space = car_space(lanes, depth)
        table = space.lookup[cars @ space.powers].astype(np.int64)
        table.setflags(write=False)
        _WINDOW_CACHE[key] = table
    return _WINDOW_CACHE[key]


def simulate_road(road, policy: Policy, episodes: int, steps: int, rng: np.random.Generator,
                  gamma: float = GAMMA, record: bool = False, progress: bool = False) -> Drive:
    """:func:`simulate` on a :class:`lanegame.scenarios.Road`."""
    return simulate(road.terrain, road.region_length, road.spawn_probability, road.lane_weights,
                    policy, episodes, steps, rng, gamma, record, progress)


def expert_policy(terrain: np.ndarray, region_length: int, name: str = "expert") -> Policy:
    """The thesis's heuristic expert (4.3.1), as a table over the road's rows (C, L, N, 3).

    - Impending collision (a car in row D of the agent's lane): change to an adjacent lane
      without a car in row D, preferring the better terrain; ties split evenly.
    - Otherwise: change to an adjacent safe lane whose terrain is strictly better than the
      current lane's (the better of the two if both are); else stay.
    Terrain is compared on the row the agent is about to drive (the cell of this step).
    Appendix A's expert only dodges; the text's terrain-aware rules are followed
    (docs/model.md section 2).
    """
    terrain = np.asarray(terrain, dtype=np.float64)
    N, L = terrain.shape
    D = int(region_length)
    space = car_space(L, D)
    at_D = space.configs == D  # (C, L)
    C = space.size
    table = np.zeros((C, L, N, N_ACTIONS))
    for l in range(L):
        impending = at_D[:, l]  # (C,)
        for n in range(N):
            here = terrain[n, l]
            scores = np.full((C, N_ACTIONS), -np.inf)
            for a, nl in ((0, l - 1), (2, l + 1)):
                if 0 <= nl < L:
                    safe = ~at_D[:, nl]
                    scores[safe, a] = terrain[n, nl]
            best = scores.max(axis=1)
            # dodge: any safe side; otherwise only a strictly better safe side
            move = np.where(impending, np.isfinite(best), best > here)
            choice = np.zeros((C, N_ACTIONS))
            ties = (scores == best[:, None]) & np.isfinite(scores)
            choice[move] = ties[move] / ties[move].sum(axis=1, keepdims=True)
            choice[~move, 1] = 1.0
            table[:, l, n] = choice
    return Policy(table, name, {"kind": "expert"})
