"""The one registry of backends (DESIGN.md practice 11): how a policy is driven.

Each backend maps a road, a policy (a :class:`lanegame.grid.Policy` table over the road's rows
or a period dividing them), a number of steps and replicate seeds to one
:class:`lanegame.grid.Records` per replicate (fields shaped (steps, 1) or (steps, E)):

- ``grid``: the native batched simulator (:func:`lanegame.grid.simulate_road`, ``record=True``)
  with the road's own traffic; the replicates run as one batch of episodes from
  ``numpy.random.default_rng(seeds[0])`` (one episode per replicate, independent streams of one
  generator; same seeds, same numbers), or one episode per seed with ``batched=False``;
- ``highway``: highway-env through :mod:`lanegame.adapters.highway` (imported lazily);
- ``sumo``: SUMO through :mod:`lanegame.adapters.sumo` (imported lazily).

The simulators are optional dependencies; asking for one that is not installed is a
:class:`UserError` naming the option.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import UserError
from ..grid.simulator import Records, simulate_road

__all__ = ["BACKENDS", "Backend", "drive", "get_backend"]


def _grid_drive(road, policy, steps: int, seeds, workers: int = 1, options=None,
                batched: bool = True) -> list[Records]:
    seeds = [int(s) for s in seeds]
    if batched:
        rng = np.random.default_rng(seeds[0])
        return [simulate_road(road, policy, len(seeds), steps, rng, record=True).records]
    return [simulate_road(road, policy, 1, steps, np.random.default_rng(s), record=True).records
            for s in seeds]


def _adapter_drive(module: str, option: str) -> Callable:
    def drive_fn(road, policy, steps: int, seeds, workers: int = 1, options=None,
                 batched: bool = True) -> list[Records]:
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            raise UserError(f"{option}: backend needs {module}, which cannot be imported "
                            f"({exc}); install lanegame[{module.rsplit('.', 1)[-1]}]") from None
        seeds = [int(s) for s in seeds]
        if workers > 1 and len(seeds) > 1:
            return list(mod.drive_many(road, policy, steps, seeds, workers, options))
        return [mod.drive_records(road, policy, steps, s, options) for s in seeds]

    return drive_fn


@dataclass(frozen=True)
class Backend:
    """A registered backend: ``drive(road, policy, steps, seeds, workers=1, options=None)``
    -> list of :class:`Records`; ``exact`` says whether the grid's exact model describes it."""

    name: str
    drive: Callable
    exact: bool
    description: str


BACKENDS: dict[str, Backend] = {
    "grid": Backend("grid", _grid_drive, True, "native grid simulator (thesis Appendix A)"),
    "highway": Backend("highway", _adapter_drive("lanegame.adapters.highway", "--backend"),
                       False, "highway-env 1.12 through lanegame.adapters.highway"),
    "sumo": Backend("sumo", _adapter_drive("lanegame.adapters.sumo", "--backend"), False,
                    "SUMO (libsumo) through lanegame.adapters.sumo"),
}


def get_backend(name: str, option: str = "--backend") -> Backend:
    """The registered backend ``name``; an unknown name is a :class:`UserError`."""
    try:
        return BACKENDS[name]
    except KeyError:
        raise UserError(f"{option}: unknown backend {name!r} (choose from "
                        f"{', '.join(BACKENDS)})") from None


def drive(name: str, road, policy, steps: int, seeds, workers: int = 1, options=None
          ) -> list[Records]:
    """Drive ``policy`` on ``road`` with backend ``name``: one :class:`Records` per call of
    the backend (the grid returns one batch of ``len(seeds)`` episodes)."""
    return get_backend(name).drive(road, policy, steps, seeds, workers, options)
