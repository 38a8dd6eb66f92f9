"""SUMO ``.net.xml`` road networks read as grid roads: pure XML, no simulator import.

**Network format** (written by ``lanegame sumo-net``,
:func:`lanegame.adapters.sumo.write_road_net`).
A road is a straight SUMO network of one edge per terrain row, in driving order:

- edge ``row<i>`` (i = 1..N) runs from node ``n<i-1>`` to node ``n<i>`` and has the road's
  ``L`` lanes;
- every lane carries its terrain value in [-1, 1] as a lane parameter
  ``<lane index="k"><param key="terrain" value="0.5"/></lane>`` (:data:`TERRAIN_PARAM`). SUMO
  numbers lanes from the right (index 0 = rightmost), the grid from the left, so SUMO lane
  ``k`` of an ``L``-lane edge is grid lane ``L - 1 - k`` (0-based; :func:`sumo_to_grid_lane`);
- every edge also carries ``<param key="region" value="r"/>`` (1-based region of the row) and
  ``<param key="region_length" value="D"/>`` (:data:`REGION_LENGTH_PARAM`).

A user's own ``.net.xml`` can be read too: its non-internal edges must form one chain (each
edge ends where the next begins); each edge is one terrain row whatever its length; all edges
need the same lane count and every lane a numeric ``terrain`` parameter. The region length
comes from the edges' ``region_length`` parameter when present, else from the caller.

This module lives in :mod:`lanegame.scenarios` (not in the SUMO adapter) because reading a road
is scenario work: ``lanegame.scenarios.load_road("x.net.xml")`` works without SUMO installed,
and the adapter imports the format from here (adapters sit above scenarios).
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..road import Road

__all__ = [
    "REGION_LENGTH_PARAM",
    "REGION_PARAM",
    "TERRAIN_PARAM",
    "discretise_net",
    "grid_to_sumo_lane",
    "params",
    "sumo_to_grid_lane",
]

#: Lane parameter holding a cell's terrain value.
TERRAIN_PARAM = "terrain"
#: Edge parameters: the row's region (1-based) and the road's region length ``D``.
REGION_PARAM = "region"
REGION_LENGTH_PARAM = "region_length"


def grid_to_sumo_lane(k: int, lanes: int) -> int:
    """SUMO lane index of grid lane ``k``: SUMO counts from the right, ``L - 1 - k``."""
    if not 0 <= k < lanes:
        raise ValueError(f"grid lane {k} outside 0..{lanes - 1}")
    return int(lanes - 1 - k)


def sumo_to_grid_lane(index: int, lanes: int) -> int:
    """Grid lane of SUMO lane ``index``: ``L - 1 - index``."""
    if not 0 <= index < lanes:
        raise ValueError(f"SUMO lane {index} outside 0..{lanes - 1}")
    return int(lanes - 1 - index)


def params(elem: ET.Element) -> dict[str | None, str | None]:
    """The ``<param key=... value=...>`` children of an XML element as a dict."""
    return {p.get("key"): p.get("value") for p in elem.findall("param")}


def _parse(path: Path) -> ET.Element:
    src = str(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise UserError(f"{src}: no such file") from None
    except ET.ParseError as exc:
        raise UserError(f"{src}: not valid XML ({exc})") from None
    if root.tag != "net":
        raise UserError(f"{src}: not a SUMO network (root element <{root.tag}>, expected <net>)")
    return root


def _chain(root: ET.Element, src: str) -> list[ET.Element]:
    """The non-internal edges in driving order; they must form one chain."""
    edges = [e for e in root.findall("edge")
             if e.get("function", "normal") == "normal" and not e.get("id", "").startswith(":")]
    if not edges:
        raise UserError(f"{src}: no edges")
    by_from: dict[str | None, ET.Element] = {}
    to_nodes = set()
    for e in edges:
        f = e.get("from")
        if f in by_from:
            raise UserError(f"{src}: edge {e.get('id')}: a second edge leaves node {f} (edge "
                            f"{by_from[f].get('id')}); the road must be one chain of edges")
        by_from[f] = e
        to_nodes.add(e.get("to"))
    starts = [e for e in edges if e.get("from") not in to_nodes]
    if len(starts) != 1:
        raise UserError(f"{src}: the edges do not form one chain (found {len(starts)} start "
                        "edges)")
    chain = [starts[0]]
    while chain[-1].get("to") in by_from and len(chain) <= len(edges):
        chain.append(by_from[chain[-1].get("to")])
    if len(chain) != len(edges):
        raise UserError(f"{src}: the edges do not form one chain ({len(chain)} of {len(edges)} "
                        "edges reachable from the start)")
    return chain


def _terrain_row(edge: ET.Element, lanes: list[ET.Element], src: str) -> np.ndarray:
    """One terrain row (L,) in grid lane order from an edge's lanes (sorted by SUMO index)."""
    eid, L = edge.get("id"), len(lanes)
    row = np.empty(L)
    for k, lane in enumerate(lanes):
        if int(lane.get("index", "-1")) != k:
            raise UserError(f"{src}: edge {eid}: lane indices are not 0..{L - 1}")
        value = params(lane).get(TERRAIN_PARAM)
        lid = lane.get("id", f"{eid}_{k}")
        if value is None:
            raise UserError(f'{src}: edge {eid} lane {lid}: no <param key="{TERRAIN_PARAM}">'
                            " (terrain value in [-1, 1])")
        try:
            v = float(value)
        except ValueError:
            raise UserError(f"{src}: edge {eid} lane {lid}: terrain {value!r} is not a "
                            "number") from None
        if not (math.isfinite(v) and -1.0 <= v <= 1.0):
            raise UserError(f"{src}: edge {eid} lane {lid}: terrain {value} outside [-1, 1]")
        row[sumo_to_grid_lane(k, L)] = v
    return row


def _region_length(d_params: set[str], src: str) -> int:
    if len(d_params) > 1:
        raise UserError(f"{src}: edges disagree on region_length ({sorted(d_params)})")
    if not d_params:
        raise UserError(f"{src}: no region_length edge parameter; give the region length")
    try:
        return int(next(iter(d_params)))
    except ValueError:
        raise UserError(f"{src}: region_length {next(iter(d_params))!r} is not an "
                        "integer") from None


def discretise_net(path: str | os.PathLike, region_length: int | None = None,
                   spawn_probability: float = 0.5, lane_weights=None,
                   name: str | None = None) -> Road:
    """The terrain grid of a SUMO ``.net.xml`` whose lanes carry ``terrain`` parameters.

    Rows are the non-internal edges in chain order (driving order); columns are grid lanes
    (column 0 = leftmost = the highest SUMO lane index). ``region_length`` defaults to the
    edges' ``region_length`` parameter. Returns a :class:`Road` (N, L) with the given traffic
    (default: the thesis's, spawn probability 0.5 and uniform lanes).
    Raises :class:`UserError` ``"<file>: edge <id>[ lane <id>]: <problem>"`` on bad input.
    """
    path = Path(path)
    src = str(path)
    chain = _chain(_parse(path), src)
    L, first = None, None
    rows: list[np.ndarray] = []
    d_params: set[str] = set()
    for e in chain:
        lanes = sorted(e.findall("lane"), key=lambda lane: int(lane.get("index", "-1")))
        if L is None:
            L, first = len(lanes), e.get("id")
        elif len(lanes) != L:
            raise UserError(f"{src}: edge {e.get('id')}: {len(lanes)} lanes, but edge {first} "
                            f"has {L} (every edge needs the same lane count)")
        rows.append(_terrain_row(e, lanes, src))
        if REGION_LENGTH_PARAM in params(e):
            d_params.add(str(params(e)[REGION_LENGTH_PARAM]))
    if region_length is None:
        region_length = _region_length(d_params, src)
    return Road(name or path.name.removesuffix(".xml").removesuffix(".net"), np.array(rows),
                int(region_length), spawn_probability, lane_weights, source=src)
