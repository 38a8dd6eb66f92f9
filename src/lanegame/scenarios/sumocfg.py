"""A user's SUMO scenario (``.sumocfg``: network plus demand) read as the road the grid sees.

A SUMO scenario is a configuration file naming a network (``<net-file value=...>``) and its
demand (``<route-files value="a.rou.xml,b.rou.xml">``: vehicle types, routes, flows). lanegame
reads it with plain XML (no SUMO needed) and drives it as it is with ``--backend sumo``
(:class:`lanegame.adapters.sumo_scenario.ScenarioSession`):

- the ego drives the network's chain of non-internal edges (each edge ends where the next
  begins; every edge has the same lane count, else the error names the first edge that
  differs), over and over (the grid's road is cyclic);
- the traffic is the user's: their routes and flows, with their vehicle types;
- the road the grid sees is the chain resampled by distance
  (:func:`lanegame.scenarios.net.resample_rows`): a row is the ego's advance per decision (30
  m), grid lane 1 is the leftmost lane (SUMO's highest index), and each cell's terrain is the
  ``terrain`` parameter of the lane under the row's midpoint (docs/model.md section 8).

The road's traffic parameters (spawn probability, lane weights) are the thesis's 0.5 and
uniform until ``lanegame calibrate --backend sumo my.sumocfg`` measures the scenario's.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from ..errors import UserError
from ..road import Road, RoadKind
from .net import ROW_LENGTH, chain_edges, discretise_net, parse_sumo_xml

__all__ = ["SumoScenario", "describe_network_road", "is_scenario", "load_scenario",
           "scenario_road"]


def is_scenario(path: str | os.PathLike) -> bool:
    """Whether ``path`` names a SUMO configuration (``.sumocfg``)."""
    return str(path).endswith(".sumocfg")


@dataclass(frozen=True)
class SumoScenario:
    """A parsed ``.sumocfg``: ``config`` its path (absolute), ``net`` the network,
    ``routes`` the route files (absolute, in order), ``edges`` the chain's edge ids in driving
    order, ``lengths`` [m] their lengths, ``lanes`` the lane count, ``road`` the grid's road
    (source = ``config``)."""

    config: str
    net: str
    routes: tuple[str, ...]
    edges: tuple[str, ...]
    lengths: tuple[float, ...]
    lanes: int
    road: Road

    @property
    def offsets(self) -> dict[str, float]:
        """[m] distance along the chain at which each edge starts."""
        out, x = {}, 0.0
        for e, length in zip(self.edges, self.lengths, strict=True):
            out[e] = x
            x += length
        return out

    @property
    def length(self) -> float:
        """[m] the chain's length."""
        return float(sum(self.lengths))


def _files(elem: ET.Element | None, base: Path) -> list[Path]:
    if elem is None or not elem.get("value", "").strip():
        return []
    return [(base / f.strip()).resolve() for f in elem.get("value", "").split(",") if f.strip()]


#: SUMO demand elements that insert vehicles (routes files, sumo.dlr.de "Definition of
#: Vehicles, Vehicle Types, and Routes")
_DEMAND_TAGS = ("vehicle", "trip", "flow")


def _inserts(elem: ET.Element) -> bool:
    """Whether a demand element inserts at least one vehicle: a vehicle or trip always; a
    flow unless its count, rate, period or probability is zero."""
    if elem.tag != "flow":
        return True
    for key in ("number", "vehsPerHour", "perHour", "probability"):
        value = elem.get(key)
        if value is not None:
            try:
                return float(value) > 0
            except ValueError:
                return True  # SUMO itself reports a malformed value
    return True


def _demand(path: Path) -> bool:
    """Whether the routes file ``path`` inserts any vehicle."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise UserError(f"{path}: not valid XML ({exc})") from None
    return any(_inserts(e) for tag in _DEMAND_TAGS for e in root.iter(tag))


def load_scenario(path: str | os.PathLike, row_length: float = ROW_LENGTH) -> SumoScenario:
    """Read ``path`` (``.sumocfg``) and its network; errors are one :class:`UserError` line
    naming the file and the problem."""
    cfg = Path(path)
    src = str(path)
    root = parse_sumo_xml(cfg, "configuration", "SUMO configuration")
    inp = root.find("input")
    base = cfg.resolve().parent
    nets = _files(inp.find("net-file") if inp is not None else None, base)
    if len(nets) != 1:
        raise UserError(f"{src}: input.net-file: expected one network file, got {len(nets)}")
    routes = _files(inp.find("route-files") if inp is not None else None, base)
    for f in (*nets, *routes):
        if not f.is_file():
            raise UserError(f"{src}: {f.name}: no such file (named in the configuration)")
    if not routes:
        raise UserError(f"{src}: input.route-files: none given (the scenario's traffic comes "
                        f"from its routes and flows)")
    if not any(_demand(f) for f in routes):
        raise UserError(f"{src}: input.route-files: no vehicle, trip or flow in "
                        f"{', '.join(f.name for f in routes)} (the scenario has no traffic: "
                        f"every policy would drive an empty road)")
    chain = chain_edges(nets[0])
    lanes = {n for _, n, _ in chain}
    if len(lanes) > 1:  # the net reader names the edges; this keeps the message on the cfg
        first = chain[0]
        bad = next(e for e in chain if e[1] != first[1])
        raise UserError(f"{src}: edge {bad[0]}: {bad[1]} lanes, but edge {first[0]} has "
                        f"{first[1]} (the ego's chain of edges needs one lane count)")
    if any(length is None for _, _, length in chain):
        raise UserError(f"{nets[0]}: lanes without a length: not a netconvert network")
    name = cfg.name.removesuffix(".sumocfg")
    road = discretise_net(nets[0], name=name, row_length=row_length,
                          source=str(cfg.resolve()), kind=RoadKind.SCENARIO)
    return SumoScenario(str(cfg.resolve()), str(nets[0]), tuple(str(r) for r in routes),
                        tuple(e for e, _, _ in chain),
                        tuple(float(length) for _, _, length in chain if length is not None),
                        chain[0][1], road)


def scenario_road(path: str | os.PathLike) -> Road:
    """The road the grid sees of a SUMO scenario (:func:`load_scenario`)."""
    return load_scenario(path).road


def describe_network_road(road: Road, row_length: float = ROW_LENGTH) -> list[str]:
    """Lines showing how a road read from a SUMO network or scenario became grid rows: each
    edge with its length and the rows whose midpoints fall on it, then the terrain grid
    (``.`` paved, ``#`` unpaved, grid lane 1 leftmost). ``[]`` for other roads."""
    src = str(road.source)
    if road.kind is RoadKind.SCENARIO:
        sc = load_scenario(src, row_length)
        net, demand = sc.net, f"traffic: the scenario's routes/flows ({len(sc.routes)} file(s))"
    elif road.kind is RoadKind.NETWORK:
        net, demand = src, "traffic: the grid's arrivals (a network has no demand)"
    else:
        return []
    chain = chain_edges(net)
    if any(length is None for _, _, length in chain):
        return [f"{road.name}: one row per edge ({len(chain)} edges)"]
    parts, x = [], 0.0
    for eid, _, length in chain:
        assert length is not None
        first = math.ceil(x / row_length - 0.5)  # rows whose midpoint lies in [x, x + length)
        x += length
        last = min(math.ceil(x / row_length - 0.5), road.rows) - 1
        rows = f"rows {first + 1}-{last + 1}" if last >= first else "no row"
        parts.append(f"{eid} {length:g} m -> {rows}")
    lines = [f"{road.name}: {', '.join(parts)}; {row_length:g} m per row, {road.rows} rows x "
             f"{road.lanes} lanes, {road.n_regions} regions of {road.region_length}; {demand}"]
    lines += [f"  {i + 1:>3} " + "".join("." if v > 0 else "#" for v in row)
              for i, row in enumerate(road.terrain)]
    return lines
