"""gymnasium environments of lanegame's worlds, registered by ``import lanegame``.

- ``lanegame/GridRoad-v0``: the native grid road of the thesis (4.2; docs/model.md section 1),
  :class:`~lanegame.envs.grid_road.GridRoadEnv`; its ``vector_entry_point`` is the batched
  :class:`~lanegame.envs.vector.GridRoadVectorEnv`, so ``gymnasium.make_vec(...,
  vectorization_mode="vector_entry_point")`` steps N roads in one set of numpy operations.
- ``lanegame/TerrainHighway-v0``: the same road laid on highway-env
  (:class:`lanegame.adapters.highway.TerrainHighwayEnv`; docs/model.md section 8).

Registration uses string entry points only: it imports gymnasium's registry (when gymnasium is
installed) and nothing else, so ``import lanegame`` loads neither highway-env, SUMO, nor the
grid's numerics; each module is imported when its environment is first made. The
``"module:id"`` form (``gymnasium.make("lanegame:lanegame/GridRoad-v0")``) works too.
"""

from __future__ import annotations

GRID_ROAD_ID = "lanegame/GridRoad-v0"
TERRAIN_HIGHWAY_ID = "lanegame/TerrainHighway-v0"
# gamma^1000 = 4e-5 at the thesis's gamma = 0.99: an episode covers the discounted criterion
# (docs/model.md section 1), unlike the thesis's 100-step training episodes.
DEFAULT_MAX_EPISODE_STEPS = 1000

__all__ = ["DEFAULT_MAX_EPISODE_STEPS", "GRID_ROAD_ID", "TERRAIN_HIGHWAY_ID", "GridRoadEnv",
           "GridRoadVectorEnv", "register_envs", "state_index"]


def register_envs() -> bool:
    """Register lanegame's environment ids with gymnasium (idempotent). Returns ``False``
    when gymnasium is not installed (the grid and the CLI work without it)."""
    try:
        from gymnasium.envs.registration import register, registry
    except ImportError:
        return False
    if GRID_ROAD_ID not in registry:
        register(id=GRID_ROAD_ID, entry_point="lanegame.envs.grid_road:GridRoadEnv",
                 vector_entry_point="lanegame.envs.vector:GridRoadVectorEnv",
                 max_episode_steps=DEFAULT_MAX_EPISODE_STEPS)
    if TERRAIN_HIGHWAY_ID not in registry:
        register(id=TERRAIN_HIGHWAY_ID,
                 entry_point="lanegame.adapters.highway:TerrainHighwayEnv")
    return True


def __getattr__(name: str):
    # the classes import gymnasium.spaces and the grid's model only when asked for
    if name in ("GridRoadEnv", "state_index"):
        from . import grid_road

        return getattr(grid_road, name)
    if name == "GridRoadVectorEnv":
        from .vector import GridRoadVectorEnv

        return GridRoadVectorEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
