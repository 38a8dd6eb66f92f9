"""lanegame: learning structured driving strategies from demonstration.

Implements the system of "Game-Theoretic Procedures for Learning Structured Strategies from
Demonstration": Phase 1 learns one primitive policy per basis road with MWAL, Phase 2 composes
them per road region by multiplicative-weights regret minimisation. Backends: the native grid
road (``lanegame.grid``), highway-env and SUMO (``lanegame.adapters``). Importing the package
registers the gymnasium ids ``lanegame/GridRoad-v0`` and ``lanegame/TerrainHighway-v0``
(``lanegame.envs``).
"""

__version__ = "0.1.0"

# gymnasium ids (lanegame/GridRoad-v0, lanegame/TerrainHighway-v0) by string entry points:
# imports gymnasium's registry only, never highway-env or SUMO (lanegame.envs).
from .envs import register_envs as _register_envs

_register_envs()
