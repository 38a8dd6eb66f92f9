"""``lanegame/GridRoad-v0``: the native thesis road as a gymnasium environment.

The world is the grid road of thesis 4.2 (docs/model.md section 1), stepped exactly as
:func:`lanegame.grid.simulate` steps it, with the same draws from the same kind of generator:

- :meth:`GridRoadEnv.reset` draws the start lane (``integers(0, L)``), puts the agent on road
  row 0 of an empty window and lets the traffic make its first move (two uniforms: does a car
  spawn in window row 1, and in which lane, drawn from the road's lane weights);
- :meth:`GridRoadEnv.step` applies the action (0 left, 1 stay, 2 right, clamped at the edges),
  counts a collision with a car in window row ``D`` of the new lane, takes the step's features,
  advances one road row (cyclically) and lets the traffic move again (two uniforms).

So an agent that draws its action from ``env.np_random`` with one uniform, as the simulator's
policy sampling does, drives the same episode as ``simulate(..., rng=np.random.default_rng(seed))``
after ``reset(seed=seed)`` (``tests/envs`` checks this draw for draw).

Observation (``MultiDiscrete``, int64, shape ``(3 + L,)``), the thesis's state (4.2.1) with the
region made explicit so that it is Markov on a road of several regions::

    obs[0]      lane, 0..L-1 (0 = lane 1, the leftmost)
    obs[1]      region of the row the agent drives next, 0..N/D-1
    obs[2]      row within that region, 0..D-1
    obs[3 + k]  window row (1..D, D = the agent's own row) of the nearest car in lane k+1,
                0 for none; cars behind the nearest one are hidden

:func:`state_index` maps an observation to the road model's flat state index
``(config * L + lane) * N + row`` (:class:`lanegame.grid.RoadModel`), ``0 .. n_states - 1``, so
a tabular agent's ``Q.reshape(C, L, N, 3)`` is a table the exact model can evaluate.

Reward: ``w . phi`` over the feature vocabulary ``lane_1..lane_L, no_collision``
(:func:`lanegame.grid.feature_names`); the default ``w = 1`` is the thesis's evaluation reward
(the features summed, docs/model.md section 5). ``info["features"]`` (a dict by feature name) and
``info["collision"]`` come with every step, as ``lanegame/TerrainHighway-v0``'s do.

A collision does not end the episode (as on the grid); ``terminate_on_collision=True`` ends it.
Episodes are truncated after ``max_episode_steps`` steps: ``gymnasium.make`` applies its
``TimeLimit`` (registered default 1,000 steps; ``gymnasium.make(..., max_episode_steps=n)``
changes it), and a directly constructed env truncates itself when given the argument.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..grid.model import RoadModel
from ..grid.simulator import window_configs
from ..grid.space import (
    COLLISION_VALUE,
    N_ACTIONS,
    NO_COLLISION_VALUE,
    car_space,
    feature_names,
)
from ..scenarios import Road, load_road

__all__ = ["GridRoadEnv", "RoadDynamics", "TabularView", "draw_frame", "resolve_weights",
           "state_index"]


def as_road(road) -> Road:
    if isinstance(road, Road):
        return road
    if isinstance(road, (str, os.PathLike)):
        return load_road(os.fspath(road))
    raise TypeError(f"road: expected a Road, a built-in road name or a road file path, got "
                    f"{type(road).__name__}")


def resolve_weights(lanes: int, weights=None) -> np.ndarray:
    """The reward weights ``w`` (shape ``(L + 1,)``) over ``feature_names(lanes)``.

    ``weights``: ``None`` (all ones: the thesis's evaluation reward), a sequence of ``L + 1``
    numbers in the vocabulary's order, or a mapping from feature name to weight (features not
    named weigh 0)."""
    names = feature_names(lanes)
    if weights is None:
        return np.ones(len(names))
    if isinstance(weights, Mapping):
        unknown = sorted(set(map(str, weights)) - set(names))
        if unknown:
            raise ValueError(f"reward_weights: unknown feature(s) {', '.join(unknown)} "
                             f"(features: {', '.join(names)})")
        w = np.array([float(weights.get(n, 0.0)) for n in names])
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (len(names),):
            raise ValueError(f"reward_weights: expected {len(names)} weights "
                             f"({', '.join(names)}), got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("reward_weights: weights must be finite")
    w.setflags(write=False)
    return w


@dataclass(frozen=True, eq=False)
class RoadDynamics:
    """Everything a step needs (shared by the single and the vectorised env).

    The agent's part of a step is the road model's (``model``, the
    :class:`lanegame.grid.RoadModel` the learners see): its ``terrain`` (N, L), ``next_lane``
    (L, 3), ``next_row`` (N,) and ``collide`` (C, L). The traffic's part is sampled as
    :func:`lanegame.grid.simulate` samples it: ``cum_lane`` (L,) cumulative spawn-lane
    weights, ``code_config`` ((L+1)^D,) window code -> config index, ``configs`` (C, L) the
    nearest-car rows of each config. ``weights`` (k,) the reward weights."""

    road: Road
    weights: np.ndarray
    terminate_on_collision: bool = False
    model: RoadModel = field(init=False, repr=False)
    cum_lane: np.ndarray = field(init=False, repr=False)
    code_config: np.ndarray = field(init=False, repr=False)
    configs: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        road = self.road
        # the model's traffic matrix is cached per road and traffic process
        object.__setattr__(self, "model", RoadModel.from_road(road))
        w = np.asarray(road.lane_weights, dtype=np.float64)
        cum = np.cumsum(w / w.sum())
        cum[-1] = 1.0  # as the simulator: a uniform draw never falls past the last lane
        for name, value in (("cum_lane", cum),
                            ("code_config", window_configs(road.lanes, road.region_length)),
                            ("configs", self.model.space.configs.astype(np.int64))):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def lanes(self) -> int:
        return self.road.lanes

    @property
    def depth(self) -> int:
        return self.road.region_length

    @property
    def rows(self) -> int:
        return self.road.rows

    @property
    def base(self) -> int:
        return self.road.lanes + 1

    @property
    def top(self) -> int:
        """The place value of window row 1's digit, where a new car enters."""
        return self.base ** (self.depth - 1)

    @property
    def n_states(self) -> int:
        return int(self.configs.shape[0]) * self.lanes * self.rows

    def observation_space(self) -> spaces.MultiDiscrete:
        L, D = self.lanes, self.depth
        return spaces.MultiDiscrete(np.array([L, self.road.n_regions, D] + [D + 1] * L,
                                             dtype=np.int64), dtype=np.int64)


def state_index(obs, lanes: int, region_length: int, rows: int):
    """Flat state index of observations ``obs`` (shape ``(..., 3 + L)``) -> shape ``(...)``:
    ``(config * L + lane) * N + region * D + row_in_region``, the layout of
    :class:`lanegame.grid.RoadModel`'s value arrays ``V[config, lane, row]``."""
    obs = np.asarray(obs, dtype=np.int64)
    config = car_space(lanes, region_length).index(obs[..., 3:])
    row = obs[..., 1] * region_length + obs[..., 2]
    return (config * lanes + obs[..., 0]) * rows + row


# Colours of a frame: terrain shades from unpaved (-1) brown to paved-and-better (+1) light grey.
_UNPAVED_RGB = np.array([122.0, 84.0, 48.0])
_PAVED_RGB = np.array([215.0, 215.0, 210.0])
_CAR_RGB = np.array([200, 30, 30], dtype=np.uint8)
_AGENT_RGB = np.array([30, 90, 210], dtype=np.uint8)
CELL_PX = 32


def draw_frame(dyn: RoadDynamics, lane: int, row: int, window: int) -> np.ndarray:
    """An rgb frame (D * 32, L * 32, 3) uint8 of the window ahead: window row 1 (farthest) at
    the top, the agent's row D at the bottom; each cell shaded by its terrain (window row r is
    road row ``row + D - r``, the row the agent reaches when that row's car does), every car of
    the true window in red (hidden cars too), the agent in blue (on red: a collision)."""
    L, D, B, P = dyn.lanes, dyn.depth, dyn.base, CELL_PX
    frame = np.empty((D * P, L * P, 3), dtype=np.uint8)
    for r in range(1, D + 1):
        n = (row + D - r) % dyn.rows
        y = (r - 1) * P
        for k in range(L):
            t = (dyn.model.terrain[n, k] + 1.0) / 2.0
            frame[y:y + P, k * P:(k + 1) * P] = (1 - t) * _UNPAVED_RGB + t * _PAVED_RGB
        digit = (int(window) // B ** (D - r)) % B
        if digit:
            x = (digit - 1) * P
            frame[y + 3:y + P - 3, x + 6:x + P - 6] = _CAR_RGB
    y, x = (D - 1) * P, int(lane) * P
    frame[y + 8:y + P - 8, x + 10:x + P - 10] = _AGENT_RGB
    frame[:, ::P] = 90  # lane borders
    frame[::P, :] = np.maximum(frame[::P, :], 60)
    return frame


class TabularView:
    """The tabular view of a grid env (single or vectorised): its road's flat states."""

    road: Road
    dynamics: RoadDynamics

    @property
    def n_states(self) -> int:
        """Number of flat states ``C * L * N`` (:func:`state_index`'s range)."""
        return self.dynamics.n_states

    def state_index(self, obs):
        """:func:`state_index` on this road: observations (..., 3 + L) -> flat indices
        (...)."""
        return state_index(obs, self.road.lanes, self.road.region_length, self.road.rows)


class GridRoadEnv(TabularView, gym.Env):
    """The grid road of thesis 4.2 as a gymnasium ``Env`` (see the module docstring).

    Parameters: ``road`` a :class:`lanegame.scenarios.Road`, a built-in road name (default
    ``"road6"``, the three-region road of thesis Figure 4.12) or a road file (``.toml`` / SUMO
    ``.net.xml``); ``reward_weights`` see
    :func:`resolve_weights`; ``terminate_on_collision`` end the episode on a collision (default:
    it goes on, as on the grid); ``max_episode_steps`` truncate after this many steps (``None``:
    never; ``gymnasium.make`` adds its ``TimeLimit`` instead); ``render_mode`` ``"rgb_array"``
    or ``None``.

    ``reset(seed=..., options={"start_lane": k, "start_row": n})`` starts in grid lane ``k``
    (0-based; default drawn uniformly) on road row ``n`` (default 0)."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, road="road6", reward_weights=None, terminate_on_collision: bool = False,
                 max_episode_steps: int | None = None, render_mode: str | None = None):
        road = as_road(road)
        self.dynamics = RoadDynamics(road, resolve_weights(road.lanes, reward_weights),
                                     bool(terminate_on_collision))
        if max_episode_steps is not None and int(max_episode_steps) < 1:
            raise ValueError(f"max_episode_steps: {max_episode_steps}, need at least 1")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: {render_mode!r} (supported: 'rgb_array' or None)")
        self.road = road
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.render_mode = render_mode
        self.feature_names = feature_names(road.lanes)
        self.observation_space = self.dynamics.observation_space()
        self.action_space = spaces.Discrete(N_ACTIONS)
        self._lane: int | None = None
        self._row = 0
        self._window = 0
        self._config = 0
        self._steps = 0

    # -- gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        dyn = self.dynamics
        options = dict(options or {})
        unknown = sorted(set(options) - {"start_lane", "start_row"})
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {', '.join(unknown)} "
                             f"(known: start_lane, start_row)")
        if "start_lane" in options:
            lane = int(options["start_lane"])
            if not 0 <= lane < dyn.lanes:
                raise ValueError(f"reset options: start_lane {lane} outside 0..{dyn.lanes - 1}")
        else:
            lane = int(self.np_random.integers(0, dyn.lanes, size=1)[0])
        row = int(options.get("start_row", 0))
        if not 0 <= row < dyn.rows:
            raise ValueError(f"reset options: start_row {row} outside 0..{dyn.rows - 1}")
        self._lane, self._row, self._window, self._steps = lane, row, 0, 0
        self._traffic()
        return self._obs(), {}

    def step(self, action):
        if self._lane is None:
            raise RuntimeError("GridRoadEnv: call reset() before step()")
        a = int(action)
        if not 0 <= a < N_ACTIONS:
            raise ValueError(f"action {action!r} outside Discrete(3) (0 left, 1 stay, 2 right)")
        dyn = self.dynamics
        L, model = dyn.lanes, dyn.model
        lane = int(model.next_lane[self._lane, a])
        collision = bool(model.collide[self._config, lane])
        terrain = float(model.terrain[self._row, lane])
        coll_value = COLLISION_VALUE if collision else NO_COLLISION_VALUE
        reward = float(dyn.weights[lane] * terrain + dyn.weights[L] * coll_value)
        features = dict.fromkeys(self.feature_names, 0.0)
        features[self.feature_names[lane]] = terrain
        features["no_collision"] = coll_value
        info = {"features": features, "collision": collision, "lane": lane, "row": self._row,
                "terrain": terrain, "paved": terrain > 0}
        self._lane = lane
        self._row = int(model.next_row[self._row])
        self._steps += 1
        self._traffic()
        terminated = collision and dyn.terminate_on_collision
        truncated = self.max_episode_steps is not None and self._steps >= self.max_episode_steps
        return self._obs(), reward, terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._lane is None:
            raise RuntimeError("GridRoadEnv: call reset() before render()")
        return draw_frame(self.dynamics, self._lane, self._row, self._window)

    # -- internals ----------------------------------------------------------------------------
    def _traffic(self) -> None:
        """Steps 1-2 of the grid (docs/model.md section 1): the window shifts one row nearer
        (row D leaves), then a car spawns in row 1 with the road's probability. The two uniforms
        are drawn in :func:`lanegame.grid.simulate`'s order."""
        dyn = self.dynamics
        spawn = self.np_random.random() < self.road.spawn_probability
        spawn_lane = int(np.searchsorted(dyn.cum_lane, self.np_random.random(), side="right"))
        self._window = self._window // dyn.base + (spawn_lane + 1) * dyn.top * spawn
        self._config = int(dyn.code_config[self._window])

    def _obs(self) -> np.ndarray:
        D = self.dynamics.depth
        obs = np.empty(3 + self.dynamics.lanes, dtype=np.int64)
        assert self._lane is not None  # set by reset, before the first observation
        obs[0] = self._lane
        obs[1], obs[2] = divmod(self._row, D)
        obs[3:] = self.dynamics.configs[self._config]
        return obs
