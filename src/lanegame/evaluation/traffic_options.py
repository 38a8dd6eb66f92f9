"""``--traffic`` and ``--scenario``: the command-line side of traffic modes and SUMO scenarios.

Shared by ``evaluate``, ``calibrate`` and ``basis --demos-from`` so the options read, check and
label alike. The modes themselves (what each one drives in which simulator) are
:mod:`lanegame.adapters.traffic`; a SUMO scenario (``.sumocfg``) is
:mod:`lanegame.scenarios.sumocfg` and is driven by :class:`lanegame.adapters.sumo.
ScenarioSession` (docs/model.md section 8).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..adapters.traffic import DEFAULT_TRAFFIC, Traffic, parse_traffic, traffic_help
from ..errors import UserError
from ..road import Road

__all__ = ["SCENARIO_LABEL", "add_traffic_options", "is_scenario_road", "road_traffic",
           "scenario_roads", "traffic_from_args", "traffic_label"]

#: The ``traffic`` column of a scenario's rows on SUMO: the scenario's own demand.
SCENARIO_LABEL = "scenario"


def add_traffic_options(p, scenario: bool = True) -> None:
    """Add ``--traffic`` (and ``--scenario``) to an argparse parser."""
    p.add_argument("--traffic", default="thesis", metavar="MODE", help=traffic_help())
    if scenario:
        p.add_argument("--scenario", metavar="FILE.sumocfg",
                       help="a SUMO scenario (network + routes/flows) driven as it is with "
                            "--backend sumo; its road is added to the roads (it is the only "
                            "road unless more are named)")


def traffic_from_args(args, backend: str, option: str = "--traffic") -> str:
    """The canonical spec of ``args.traffic``, checked for ``backend`` (one-line errors)."""
    return parse_traffic(getattr(args, "traffic", "thesis") or "thesis", option).check(
        backend, option).spec()


def scenario_roads(args, default: tuple[str, ...] = ("thesis",), key: str = "roads") -> list:
    """The road items of a command: ``args.<key>`` (default ``default``, or nothing when a
    scenario is given) followed by ``--scenario``."""
    items = list(getattr(args, key, None) or [])
    sc = getattr(args, "scenario", None)
    if sc:
        if not str(sc).endswith(".sumocfg"):
            raise UserError(f"--scenario: {sc}: expected a SUMO configuration (.sumocfg)")
        if not Path(sc).is_file():
            raise UserError(f"--scenario: {sc}: no such file")
        return [*items, str(sc)]
    return items or list(default)


def is_scenario_road(road: Road) -> bool:
    """Whether ``road`` was read from a SUMO scenario (its traffic is the scenario's)."""
    return str(road.source).endswith(".sumocfg")


def road_traffic(cfg: Any, road: Road) -> Traffic:
    """The traffic mode that drives ``road`` under a config with ``backend``, ``traffic`` and
    ``calibrated`` fields: the grid with a calibration drives the thesis's process with the
    calibrated parameters; a scenario on SUMO drives its own demand (only ``thesis``, the
    default, is accepted there)."""
    traffic = parse_traffic(cfg.traffic)
    backend = cfg.backend
    if backend == "grid" and getattr(cfg, "calibrated", None):
        return DEFAULT_TRAFFIC
    if is_scenario_road(road) and backend == "sumo" and traffic != DEFAULT_TRAFFIC:
        raise UserError(f"--traffic: {traffic.spec()}: scenario {road.source} drives its own "
                        f"demand and vehicle types (leave --traffic at thesis)")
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
    return parse_traffic(cfg.traffic).spec()
