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
edge ends where the next begins); all edges need the same lane count and every lane a numeric
``terrain`` parameter. The road the grid sees is the chain *resampled by distance*
(:func:`resample_rows`): a terrain row is the ego's advance per decision (``row_length``, 30 m
by default: ``Geometry.row_length``), row ``i`` takes the terrain of the edge under its
midpoint ``(i + 1/2) * row_length``, and the row count is cut down to a multiple of the region
length (the rest of the chain is not driven). Edges of any length work: a 600 m chain of four
edges of 90-210 m is 20 rows. Networks whose lanes carry no ``length`` (hand-written XML) keep
one row per edge. The region length comes from the edges' ``region_length`` parameter when
present, else from the caller, else the thesis's 5.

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
from ..road import Road, RoadKind

__all__ = [
    "REGION_LENGTH_PARAM",
    "REGION_PARAM",
    "TERRAIN_PARAM",
    "ROW_LENGTH",
    "chain_edges",
    "discretise_net",
    "grid_to_sumo_lane",
    "params",
    "resample_rows",
    "sumo_to_grid_lane",
]

#: Lane parameter holding a cell's terrain value.
TERRAIN_PARAM = "terrain"
#: Edge parameters: the row's region (1-based) and the road's region length ``D``.
REGION_PARAM = "region"
REGION_LENGTH_PARAM = "region_length"
#: [m] default row length: the ego's advance per decision (``Geometry``: 30 m/s x 1 s).
ROW_LENGTH = 30.0
#: The region length when a network names none (the thesis's D).
DEFAULT_REGION_LENGTH = 5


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


def parse_sumo_xml(path, root_tag: str, what: str) -> ET.Element:
    """The root element of the SUMO XML file ``path``, which must be ``<root_tag>`` (``what``
    names that kind of file in the error); a missing file, invalid XML or another root is one
    :class:`UserError` line naming the file."""
    src = str(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise UserError(f"{src}: no such file") from None
    except ET.ParseError as exc:
        raise UserError(f"{src}: not valid XML ({exc})") from None
    if root.tag != root_tag:
        raise UserError(f"{src}: not a {what} (root element <{root.tag}>, "
                        f"expected <{root_tag}>)")
    return root


def _parse(path: Path) -> ET.Element:
    return parse_sumo_xml(path, "net", "SUMO network")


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


def resample_rows(lengths, rows_per_edge, row_length: float = ROW_LENGTH,
                  region_length: int = 1, src: str = "network") -> np.ndarray:
    """Terrain rows of a chain of edges, resampled by distance along it.

    ``lengths`` (E,) [m] the edges' lengths in driving order, ``rows_per_edge`` (E, L) each
    edge's terrain per grid lane, ``row_length`` [m] one terrain row (the ego's advance per
    decision). Row ``i`` covers ``[i, i + 1) * row_length`` and takes the terrain of the edge
    under its midpoint; the edge boundaries are the cumulative lengths, and a midpoint exactly
    on a boundary belongs to the later edge. ``N = floor(total / row_length)`` rows, cut down to
    a multiple of ``region_length``. Returns (N, L); a chain shorter than ``region_length``
    rows is a :class:`UserError`."""
    lengths = np.asarray(lengths, dtype=np.float64).reshape(-1)
    per_edge = np.asarray(rows_per_edge, dtype=np.float64)
    if per_edge.ndim != 2 or per_edge.shape[0] != lengths.size:
        raise ValueError("rows_per_edge must be (E, L) with one row per edge length")
    if np.any(~np.isfinite(lengths)) or np.any(lengths <= 0):
        raise UserError(f"{src}: every edge needs a positive length")
    if not row_length > 0:
        raise ValueError("row_length must be positive")
    total = float(lengths.sum())
    n = int(math.floor(total / row_length + 1e-9))
    n -= n % max(int(region_length), 1)
    if n < max(int(region_length), 1):
        raise UserError(f"{src}: the chain is {total:g} m long: fewer than one region of "
                        f"{region_length} rows of {row_length:g} m")
    mids = (np.arange(n) + 0.5) * row_length
    edge = np.searchsorted(np.cumsum(lengths), mids, side="right")
    return per_edge[np.minimum(edge, lengths.size - 1)]


def _lane_length(lanes: list[ET.Element]) -> float | None:
    """[m] an edge's length: its first lane's ``length`` (None when it has none)."""
    value = lanes[0].get("length") if lanes else None
    try:
        return None if value is None else float(value)
    except ValueError:
        return None


def chain_edges(path: str | os.PathLike) -> list[tuple[str, int, float | None]]:
    """The chain of a network's non-internal edges in driving order: ``(edge id, lanes,
    length [m] or None)``. Errors are one :class:`UserError` line naming the file."""
    path = Path(path)
    out = []
    for e in _chain(_parse(path), str(path)):
        lanes = e.findall("lane")
        out.append((str(e.get("id")), len(lanes), _lane_length(lanes)))
    return out


def _region_length(d_params: set[str], src: str) -> int:
    if len(d_params) > 1:
        raise UserError(f"{src}: edges disagree on region_length ({sorted(d_params)})")
    if not d_params:
        return DEFAULT_REGION_LENGTH
    try:
        return int(next(iter(d_params)))
    except ValueError:
        raise UserError(f"{src}: region_length {next(iter(d_params))!r} is not an "
                        "integer") from None


def discretise_net(path: str | os.PathLike, region_length: int | None = None,
                   spawn_probability: float = 0.5, lane_weights=None,
                   name: str | None = None, row_length: float = ROW_LENGTH,
                   source: str | None = None, kind: RoadKind = RoadKind.NETWORK) -> Road:
    """The terrain grid of a SUMO ``.net.xml`` whose lanes carry ``terrain`` parameters.

    The non-internal edges in chain order (driving order) resampled into rows of
    ``row_length`` metres (:func:`resample_rows`; one row per edge when the lanes carry no
    ``length``); columns are grid lanes (column 0 = leftmost = the highest SUMO lane index).
    ``region_length`` defaults to the edges' ``region_length`` parameter, else 5. Returns a
    :class:`Road` (N, L) with the given traffic (default: the thesis's, spawn probability 0.5
    and uniform lanes), ``source`` (default: the network's path) and ``kind`` (a network's;
    a scenario's road is its network's, of kind :attr:`~lanegame.road.RoadKind.SCENARIO`).
    Raises :class:`UserError` ``"<file>: edge <id>[ lane <id>]: <problem>"`` on bad input.
    """
    path = Path(path)
    src = str(path)
    chain = _chain(_parse(path), src)
    L, first = None, None
    rows: list[np.ndarray] = []
    lengths: list[float | None] = []
    d_params: set[str] = set()
    for e in chain:
        lanes = sorted(e.findall("lane"), key=lambda lane: int(lane.get("index", "-1")))
        if L is None:
            L, first = len(lanes), e.get("id")
        elif len(lanes) != L:
            raise UserError(f"{src}: edge {e.get('id')}: {len(lanes)} lanes, but edge {first} "
                            f"has {L} (every edge needs the same lane count)")
        rows.append(_terrain_row(e, lanes, src))
        lengths.append(_lane_length(lanes))
        if REGION_LENGTH_PARAM in params(e):
            d_params.add(str(params(e)[REGION_LENGTH_PARAM]))
    if region_length is None:
        region_length = _region_length(d_params, src)
    terrain = np.array(rows)
    if all(x is not None for x in lengths):
        terrain = resample_rows(lengths, terrain, row_length, int(region_length), src)
    return Road(name or path.name.removesuffix(".xml").removesuffix(".net"), terrain,
                int(region_length), spawn_probability, lane_weights, source=source or src,
                kind=kind)
