"""The one registry of backends: name -> how a policy is driven there, and what else it offers.

A *backend* maps a road, a policy (a :class:`lanegame.grid.Policy` table over the road's rows
or a period dividing them), a number of steps and replicate seeds to one
:class:`lanegame.grid.Records` per call (fields shaped (steps, 1) or (steps, E)):

- ``grid``: the native batched simulator (:func:`lanegame.grid.simulate_road`, ``record=True``)
  with the road's own traffic; the replicates run as one batch of episodes from
  ``numpy.random.default_rng(seeds[0])`` (one episode per replicate, independent streams of one
  generator; same seeds, same numbers), or one episode per seed with ``batched=False``. It is
  the only backend the grid's exact model describes (``exact``).
- ``highway``: highway-env through :mod:`lanegame.adapters.highway`;
- ``sumo``: SUMO (libsumo) through :mod:`lanegame.adapters.sumo`.

A simulator's adapter module is imported only when first used (:meth:`Backend.load`), so this
module imports neither highway-env nor SUMO, and asking for one that is not installed is a
:class:`~lanegame.errors.SettingError` of the setting that named it, saying which extra to
install. Each adapter module exports the
functions of :class:`lanegame.adapters.base.Adapter`: ``drive_records``, ``demo_features``,
``drive_many`` and ``observed_arrivals``, and ``traffic_options``: its options for a traffic
mode (:meth:`Backend.options`; the mode, :class:`lanegame.traffic.Traffic`, knows no
simulator).

Capabilities (:data:`CAPABILITIES`): ``drive`` (every backend), ``demos`` (expert
demonstrations for ``lanegame basis --demos-from``), ``arrivals`` (observed traffic for
``lanegame calibrate``), ``render`` (PNG frames of a drive).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from ..errors import SettingError
from ..grid.simulator import Records, simulate_road
from ..seeds import generator
from ..traffic import Traffic

__all__ = ["BACKENDS", "CAPABILITIES", "Backend", "backend_names", "drive", "get_backend"]

CAPABILITIES = ("drive", "demos", "arrivals", "render")


def _records(drive: Any) -> Records:
    """The records of a ``simulate_road(..., record=True)`` drive (always present)."""
    assert drive.records is not None
    return drive.records


@dataclass(frozen=True)
class Backend:
    """A registered backend.

    ``name`` the registry key; ``description`` one line for ``--help`` and manifests;
    ``exact`` whether the grid's exact model describes it; ``module`` the adapter module
    (``None`` for the native grid); ``extra`` the pip extra that installs its simulator;
    ``capabilities`` a subset of :data:`CAPABILITIES`."""

    name: str
    description: str
    exact: bool
    module: str | None
    extra: str | None
    capabilities: frozenset[str]

    def load(self, setting: str = "backend") -> ModuleType:
        """The adapter module, imported now (a :class:`SettingError` of ``setting``, the config
        field that named this backend, when its simulator is not installed)."""
        if self.module is None:
            raise SettingError(setting, f"{self.name}: the native grid has no adapter module")
        try:
            return importlib.import_module(self.module)
        except ImportError as exc:
            raise SettingError(setting, f"{self.name}: backend needs {self.module}, which "
                                        f"cannot be imported ({exc}); install "
                                        f"lanegame[{self.extra}]") from None

    def options(self, traffic: Traffic, base: Any = None) -> Any:
        """This backend's options that drive traffic mode ``traffic`` (the adapter's
        ``traffic_options``; ``base`` the options to start from), or None for the grid, which
        drives its own process. A mode that does not run here is a :class:`SettingError`."""
        if self.module is None:
            traffic.check(self.name)
            return None
        return self.load().traffic_options(traffic, base)

    def drive(self, road, policy, steps: int, seeds, workers: int = 1, options: Any = None,
              batched: bool = True) -> list[Records]:
        """``policy`` driven on ``road`` for ``steps`` steps: one :class:`Records` per seed
        (simulators; ``workers`` processes) or one batch of ``len(seeds)`` episodes (grid)."""
        seeds = [int(s) for s in seeds]
        if self.module is None:
            if batched:
                rng = generator(seeds[0])
                return [_records(simulate_road(road, policy, len(seeds), steps, rng,
                                               record=True))]
            return [_records(simulate_road(road, policy, 1, steps, generator(s),
                                           record=True)) for s in seeds]
        mod = self.load()
        if workers > 1 and len(seeds) > 1:
            return list(mod.drive_many(road, policy, steps, seeds, workers, options))
        return [mod.drive_records(road, policy, steps, s, options) for s in seeds]


BACKENDS: dict[str, Backend] = {b.name: b for b in (
    Backend("grid", "native grid simulator (thesis Appendix A)", True, None, None,
            frozenset({"drive", "demos"})),
    Backend("highway", "highway-env 1.12 through lanegame.adapters.highway", False,
            "lanegame.adapters.highway", "highway", frozenset(CAPABILITIES)),
    Backend("sumo", "SUMO (libsumo) through lanegame.adapters.sumo", False,
            "lanegame.adapters.sumo", "sumo", frozenset({"drive", "demos", "arrivals"})),
)}


def backend_names(capability: str | None = None) -> tuple[str, ...]:
    """Registered backend names, in registry order; with ``capability``, only those that have
    it (e.g. ``backend_names("arrivals")`` = the simulators ``lanegame calibrate`` observes)."""
    if capability is not None and capability not in CAPABILITIES:
        raise ValueError(f"unknown capability {capability!r} (known: {', '.join(CAPABILITIES)})")
    return tuple(n for n, b in BACKENDS.items()
                 if capability is None or capability in b.capabilities)


def get_backend(name: str, setting: str = "backend", capability: str | None = None) -> Backend:
    """The registered backend ``name`` (having ``capability`` when given); anything else is a
    :class:`SettingError` of ``setting`` (the config field that named it: ``backend``,
    ``demos_from``, ``values_from``) listing the choices."""
    choices = backend_names(capability)
    if name not in choices:
        what = "backend" if capability is None else f"backend for {capability}"
        raise SettingError(setting, f"unknown {what} {name!r} (choose from "
                                    f"{', '.join(choices)})")
    return BACKENDS[name]


def drive(name: str, road, policy, steps: int, seeds, workers: int = 1, options: Any = None
          ) -> list[Records]:
    """Drive ``policy`` on ``road`` with backend ``name``: one :class:`Records` per call of
    the backend (the grid returns one batch of ``len(seeds)`` episodes)."""
    return get_backend(name).drive(road, policy, steps, seeds, workers, options)
