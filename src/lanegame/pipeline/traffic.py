"""Which traffic mode drives a road, and the label of its rows: shared by ``evaluate``,
``calibrate`` and ``basis`` on a simulator's demonstrations, so they check and label alike
(the configs' ``traffic`` is a :class:`lanegame.traffic.Traffic`, parsed where it
entered: :mod:`lanegame.cli.options`, the suite's batch). The modes
themselves (what each one drives in which simulator) are
:mod:`lanegame.traffic`; a SUMO scenario (``.sumocfg``) is
:mod:`lanegame.scenarios.sumocfg` and is driven by :class:`lanegame.adapters.sumo_scenario.
ScenarioSession` (docs/model.md section 8).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..errors import SettingError
from ..road import Road, RoadKind
from ..traffic import DEFAULT_TRAFFIC, Traffic

__all__ = ["SCENARIO_LABEL", "is_scenario_road", "road_traffic", "traffic_label"]

#: The ``traffic`` column of a scenario's rows on SUMO: the scenario's own demand.
SCENARIO_LABEL = "scenario"


def is_scenario_road(road: Road) -> bool:
    """Whether ``road`` was read from a SUMO scenario (its traffic is the scenario's)."""
    return road.kind is RoadKind.SCENARIO


def road_traffic(cfg: Any, road: Road) -> Traffic:
    """The traffic mode that drives ``road`` under a config with ``backend``, ``traffic`` (a
    :class:`Traffic`) and ``calibrated`` fields: the grid with a calibration drives the thesis's
    process with the calibrated parameters; a scenario on SUMO drives its own demand (only
    ``thesis``, the default, is accepted there); a scenario on the grid without a calibration
    is refused (the grid cannot drive its demand)."""
    traffic = cfg.traffic
    backend = cfg.backend
    if backend == "grid" and getattr(cfg, "calibrated", None):
        return DEFAULT_TRAFFIC
    if is_scenario_road(road) and backend == "grid":
        # the grid would drive the thesis's arrivals, not the scenario's demand: refused
        # rather than silently substituted (its calibration is what the grid can honour)
        raise SettingError("scenario", f"{road.source}: the grid backend cannot drive the "
                                       f"scenario's own demand; measure it with `lanegame "
                                       f"calibrate` on the scenario and pass its "
                                       f"calibration.json as `calibrated`, or drive it with "
                                       f"`backend` sumo")
    if is_scenario_road(road) and backend == "sumo" and traffic != DEFAULT_TRAFFIC:
        raise SettingError("traffic", f"{traffic.spec()}: scenario {road.source} drives its "
                                      f"own demand and vehicle types (leave `traffic` at "
                                      f"thesis)")
    return traffic.check(backend)


def traffic_label(cfg: Any, road: Road) -> str:
    """The ``traffic`` column of ``road``'s rows: the mode's spec; ``scenario`` for a
    scenario's own demand on SUMO; for the grid with a calibration, the mode the calibration
    observed (its ``traffic`` key; ``thesis`` for older files)."""
    if is_scenario_road(road) and cfg.backend == "sumo":
        return SCENARIO_LABEL
    if cfg.backend == "grid" and getattr(cfg, "calibrated", None):
        try:
            return str(json.loads(Path(cfg.calibrated).read_text()).get("traffic", "thesis"))
        except (OSError, ValueError, AttributeError):
            return "thesis"
    return cfg.traffic.spec()
