"""``GridRoadVectorEnv``: N grid roads stepped at once, the ``vector_entry_point`` of
``lanegame/GridRoad-v0``.

``gymnasium.make_vec("lanegame/GridRoad-v0", num_envs=N, vectorization_mode="vector_entry_point",
road="road6")`` builds it. One step of all N roads is a dozen numpy operations on arrays of
length N, the batched simulator's step (:func:`lanegame.grid.simulate`, thesis Appendix A
``simulate``; docs/model.md section 1), instead of N Python calls of
:class:`~lanegame.envs.grid_road.GridRoadEnv`.

One generator drives all N roads (seeded by ``reset(seed=...)``), drawing what
:func:`lanegame.grid.simulate` draws for N episodes and in its order: ``integers(0, L, N)`` for
the start lanes at reset, then per step two ``random(N)`` (spawn, spawn lane). Until the first
episode ends, N roads driven by an agent that draws its N actions with one ``random(N)`` from
``envs.np_random`` are the simulator's N episodes, draw for draw.

Autoreset: gymnasium's ``AutoresetMode`` (gymnasium >= 1.0), ``metadata["autoreset_mode"]``.
The default is ``NEXT_STEP``, as ``SyncVectorEnv``'s: the step that ends an episode returns
its last observation; the next ``step`` resets that road (its action is ignored; reward 0,
``terminated = truncated = False``, no ``features`` for it). ``autoreset_mode="same_step"``
resets in the ending step and returns the last observation and info in
``info["final_obs"]``/``info["final_info"]``; ``"disabled"`` leaves it to
``reset(options={"reset_mask": mask})``.

Infos are the single env's, in ``SyncVectorEnv``'s layout: ``info["features"]`` a dict from
feature name to an array (N,), ``info["collision"]`` (N,) bool, ``lane``, ``row``, ``terrain``
and ``paved`` (N,), each key with its ``"_key"`` mask.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..grid.space import COLLISION_VALUE, N_ACTIONS, NO_COLLISION_VALUE, feature_names
from .grid_road import RoadDynamics, TabularView, as_road, draw_frame, resolve_weights

__all__ = ["GridRoadVectorEnv"]


class GridRoadVectorEnv(TabularView, VectorEnv):
    """``num_envs`` grid roads in lockstep (see the module docstring).

    Parameters as :class:`~lanegame.envs.grid_road.GridRoadEnv` (``road``, ``reward_weights``,
    ``terminate_on_collision``, ``max_episode_steps``, ``render_mode``), plus ``num_envs`` and
    ``autoreset_mode`` (an :class:`gymnasium.vector.AutoresetMode` or its value: ``"NextStep"``
    (default), ``"SameStep"``, ``"Disabled"``; lower case and underscores accepted).
    Observations (N, 3 + L) int64; actions (N,) in {0, 1, 2}; rewards (N,) float64."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 4,
                                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, road="road6", reward_weights=None,
                 terminate_on_collision: bool = False, max_episode_steps: int | None = None,
                 render_mode: str | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs: {num_envs}, need at least 1")
        if max_episode_steps is not None and int(max_episode_steps) < 1:
            raise ValueError(f"max_episode_steps: {max_episode_steps}, need at least 1")
        if render_mode is not None and render_mode != "rgb_array":
            raise ValueError(f"render_mode: {render_mode!r} (supported: 'rgb_array' or None)")
        road = as_road(road)
        self.road = road
        self.dynamics = RoadDynamics(road, resolve_weights(road.lanes, reward_weights),
                                     bool(terminate_on_collision))
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.num_envs = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.render_mode = render_mode
        self.feature_names = feature_names(road.lanes)
        self.single_observation_space = self.dynamics.observation_space()
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        E, L = self.num_envs, road.lanes
        self._idx = np.arange(E)
        self._lane = np.zeros(E, dtype=np.int64)
        self._row = np.zeros(E, dtype=np.int64)
        self._window = np.zeros(E, dtype=np.int64)
        self._config = np.zeros(E, dtype=np.int64)
        self._steps = np.zeros(E, dtype=np.int64)
        self._autoreset = np.zeros(E, dtype=bool)
        self._started = False
        self._all = np.ones(E, dtype=bool)
        self._all.setflags(write=False)
        self._coll_value = np.array([NO_COLLISION_VALUE, COLLISION_VALUE])
        # the reward of ending a step in lane l on terrain t with collision value v is
        # w[l] * t + w[L] * v: the lane weight is gathered per road, the collision weight is one
        self._w_lane = np.ascontiguousarray(self.dynamics.weights[:L])
        self._w_coll = float(self.dynamics.weights[L])

    # -- gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise ValueError("GridRoadVectorEnv.reset: seed must be one int (one generator "
                             "drives all roads, as the batched simulator's)")
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"reset_mask"})
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {', '.join(unknown)} "
                             f"(known: reset_mask)")
        mask = options.get("reset_mask")
        if mask is None or not self._started:
            mask = self._all
        else:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != (self.num_envs,):
                raise ValueError(f"reset options: reset_mask must have shape "
                                 f"({self.num_envs},), got {mask.shape}")
        self._restart(mask)
        self._traffic(mask if not mask.all() else None)
        self._autoreset[mask] = False
        self._started = True
        return self._obs(), {}

    def step(self, actions):
        if not self._started:
            raise RuntimeError("GridRoadVectorEnv: call reset() before step()")
        dyn = self.dynamics
        L, model = dyn.lanes, dyn.model
        act = np.asarray(actions)
        if act.shape != (self.num_envs,):
            raise ValueError(f"actions: expected shape ({self.num_envs},), got {act.shape}")
        if act.dtype.kind not in "iu" or act.min() < 0 or act.max() >= N_ACTIONS:
            raise ValueError("actions: expected integers in {0, 1, 2} (left, stay, right)")
        mode = self.autoreset_mode
        if mode is AutoresetMode.DISABLED and self._autoreset.any():
            raise RuntimeError("GridRoadVectorEnv (autoreset disabled): reset the ended roads "
                               "with reset(options={'reset_mask': ...}) before stepping them")
        lane = model.next_lane[self._lane, act]
        collision = model.collide[self._config, lane]
        terrain = model.terrain[self._row, lane]
        coll_value = self._coll_value[collision.view(np.int8)]
        reward = self._w_lane[lane] * terrain + self._w_coll * coll_value
        phi = np.zeros((self.num_envs, L + 1))
        phi[self._idx, lane] = terrain
        phi[:, L] = coll_value
        driven = self._row.copy()
        self._lane = lane.copy()  # the info keeps ``lane``; restarts write into ``_lane``
        self._row = model.next_row[self._row]
        self._steps += 1
        if dyn.terminate_on_collision:
            terminated = collision.copy()
        else:
            terminated = np.zeros(self.num_envs, dtype=bool)
        if self.max_episode_steps is not None:
            truncated = self._steps >= self.max_episode_steps
        else:
            truncated = np.zeros(self.num_envs, dtype=bool)
        has = self._all
        restart = self._autoreset if mode is AutoresetMode.NEXT_STEP else None
        if restart is not None and restart.any():
            # these roads ended last step: this step resets them instead (gymnasium NEXT_STEP)
            restart = restart.copy()
            self._restart(restart)
            reward[restart] = 0.0
            terminated[restart] = False
            truncated[restart] = False
            phi[restart] = 0.0
            terrain[restart] = 0.0
            collision = collision & ~restart
            has = ~restart
        self._traffic()
        obs = self._obs()
        info = self._info(phi, collision, lane, driven, terrain, has)
        done = terminated | truncated
        if mode is AutoresetMode.SAME_STEP and done.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            final_info = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = obs[i].copy()
                final_info[i] = {"features": {n: float(phi[i, j])
                                              for j, n in enumerate(self.feature_names)},
                                 "collision": bool(collision[i]), "lane": int(lane[i]),
                                 "row": int(driven[i]), "terrain": float(terrain[i]),
                                 "paved": bool(terrain[i] > 0)}
            self._restart(done)
            self._traffic(done)
            obs = self._obs()
            # the reset roads report the reset's (empty) info, as SyncVectorEnv does
            info = self._info(phi, collision, lane, driven, terrain, ~done)
            info["final_obs"], info["_final_obs"] = final_obs, done.copy()
            info["final_info"], info["_final_info"] = final_info, done.copy()
            self._autoreset[:] = False
        else:
            self._autoreset = done
        return obs, reward, terminated, truncated, info

    def render(self):
        """A tuple of N rgb frames (see :func:`lanegame.envs.grid_road.draw_frame`)."""
        if self.render_mode != "rgb_array":
            return None
        if not self._started:
            raise RuntimeError("GridRoadVectorEnv: call reset() before render()")
        return tuple(draw_frame(self.dynamics, int(l), int(r), int(w))
                     for l, r, w in zip(self._lane, self._row, self._window, strict=True))

    # -- internals ----------------------------------------------------------------------------
    def _restart(self, mask: np.ndarray) -> None:
        """Roads in ``mask`` start again: a uniform lane, road row 0, an empty window (their
        first traffic move follows in the same call)."""
        k = int(np.count_nonzero(mask))
        if k == self.num_envs:
            self._lane = self.np_random.integers(0, self.road.lanes, size=k)
        else:
            self._lane[mask] = self.np_random.integers(0, self.road.lanes, size=k)
        self._row[mask] = 0
        self._window[mask] = 0
        self._steps[mask] = 0

    def _traffic(self, mask: np.ndarray | None = None) -> None:
        """Steps 1-2 of the grid for every road (or only those in ``mask``): the window shifts
        one row nearer, then a car spawns in row 1; two uniforms per road, drawn as
        :func:`lanegame.grid.simulate` draws them."""
        dyn = self.dynamics
        n = self.num_envs if mask is None else int(np.count_nonzero(mask))
        spawn = self.np_random.random(n) < self.road.spawn_probability
        spawn_lane = np.searchsorted(dyn.cum_lane, self.np_random.random(n), side="right")
        new = np.where(spawn, spawn_lane + 1, 0) * dyn.top
        if mask is None:
            self._window //= dyn.base
            self._window += new
            self._config = dyn.code_config[self._window]
        else:
            self._window[mask] = self._window[mask] // dyn.base + new
            self._config[mask] = dyn.code_config[self._window[mask]]

    def _obs(self) -> np.ndarray:
        D, L = self.dynamics.depth, self.dynamics.lanes
        obs = np.empty((self.num_envs, 3 + L), dtype=np.int64)
        obs[:, 0] = self._lane
        np.divmod(self._row, D, out=(obs[:, 1], obs[:, 2]))
        obs[:, 3:] = self.dynamics.configs[self._config]
        return obs

    def _info(self, phi, collision, lane, row, terrain, has) -> dict[str, Any]:
        """The single env's step info, batched as ``SyncVectorEnv`` batches it (``has``: the
        roads that stepped, False for those reset in this call)."""
        features: dict[str, Any] = {}
        for j, name in enumerate(self.feature_names):
            features[name] = phi[:, j]
            features["_" + name] = has
        return {"features": features, "_features": has, "collision": collision,
                "_collision": has, "lane": lane, "_lane": has, "row": row, "_row": has,
                "terrain": terrain, "_terrain": has, "paved": terrain > 0, "_paved": has}


def _autoreset_mode(mode) -> AutoresetMode:
    if isinstance(mode, AutoresetMode):
        return mode
    key = str(mode).replace("_", "").replace("-", "").lower()
    for m in AutoresetMode:
        if m.value.lower() == key or m.name.replace("_", "").lower() == key:
            return m
    raise ValueError(f"autoreset_mode: {mode!r} (one of "
                     f"{', '.join(m.value for m in AutoresetMode)})")
