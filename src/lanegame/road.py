"""The road: the terrain grid and the traffic parameters every layer of lanegame reads.

A *road* (docs/model.md section 1; thesis 4.1) is a terrain grid of ``N`` rows by ``L`` lanes,
read top to bottom in driving order, cut into regions of ``D`` rows (``N`` a multiple of
``D``), plus the grid's traffic: each step one car appears in window row 1 with probability
``p``, in a lane drawn from the lane weights.

This module is the bottom of the package: it imports numpy and :mod:`lanegame.errors` only,
so the scenario files (:mod:`lanegame.scenarios`), the grid, the learners and the adapters can
all use it without an import circle. It also holds the small vocabulary that goes with a road:
the terrain values of the ``.``/``#`` cells (:data:`PAVED`, :data:`UNPAVED`), what counts as
off the pavement (:func:`off_paved`), the natural order of road names
(:func:`natural_key`: ``R2`` before ``R10``) and what a road was read from
(:class:`RoadKind`: a grid road file, a SUMO network or a SUMO scenario).
"""

from __future__ import annotations

import enum
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import UserError

__all__ = [
    "PAVED",
    "UNPAVED",
    "Road",
    "RoadKind",
    "check_lanes",
    "check_region_length",
    "natural_key",
    "off_paved",
]

#: Terrain value of a paved cell (``.`` in a road file; thesis 4.2.1).
PAVED = 0.5
#: Terrain value of an unpaved cell (``#`` in a road file).
UNPAVED = -1.0


class RoadKind(enum.Enum):
    """What a road was read from, which decides how the simulators drive it.

    GRID      a grid road: a TOML road file, a built-in road or a generated one
    NETWORK   a SUMO network (``.net.xml`` with terrain lane parameters): its edges are the
              rows, its traffic the grid's arrivals (a network has no demand)
    SCENARIO  a SUMO scenario (``.sumocfg``): its network's road, driven on SUMO with the
              scenario's own routes and flows (docs/traffic.md)
    """

    GRID = "grid"
    NETWORK = "network"
    SCENARIO = "scenario"


def off_paved(terrain: Any) -> np.ndarray | np.bool_:
    """Whether a cell (or each cell of an array) is off the pavement: terrain value ``<= 0``.

    The one definition of the off-paved rate's event (docs/model.md section 5; thesis 4.5
    counts the steps that end on such a cell); its complement, ``terrain > 0``, is "paved".
    Accepts a scalar or an array of any shape and returns bools of the same shape."""
    return np.asarray(terrain) <= 0


def natural_key(name: str) -> tuple:
    """Sort key that orders the digit runs of a name by value: ``R2 < R10``, ``road9 <
    road10``. Used wherever road (or primitive) names are listed."""
    # re.split with a group alternates text, digits, text, ...: positions never mix types
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", str(name)))


def _fmt(x: float) -> str:
    return f"{x:g}"


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def check_lanes(lanes: int, where: str) -> int:
    """``L >= 2`` (a one-lane road has no decision to make); raises :class:`UserError`."""
    if lanes < 2:
        raise UserError(f"{where}: lanes: {lanes} lanes, need at least 2")
    return int(lanes)


def check_region_length(d: Any, where: str) -> int:
    """``D`` is an integer ``>= 2`` (the window needs a row besides the ego's)."""
    if isinstance(d, bool) or not isinstance(d, (int, np.integer)):
        raise UserError(f"{where}: region_length: expected an integer")
    if d < 2:
        raise UserError(f"{where}: region_length: {int(d)}, need at least 2")
    return int(d)


def _check_probability(p: Any, where: str) -> float:
    if not _is_number(p):
        raise UserError(f"{where}: spawn_probability: expected a number, got {p!r}")
    p = float(p)
    if not (0.0 <= p <= 1.0):  # also catches NaN
        raise UserError(f"{where}: spawn_probability: {_fmt(p)} outside [0, 1]")
    return p


def _check_weights(w: Any, lanes: int, where: str) -> np.ndarray:
    """Lane weights (L,) normalised to sum 1, read-only; ``None`` is uniform (the thesis)."""
    if w is None:
        out = np.full(lanes, 1.0 / lanes)
    else:
        if isinstance(w, (str, bytes)) or not hasattr(w, "__len__"):
            raise UserError(f"{where}: lane_weights: expected a list of {lanes} numbers")
        items = list(w)
        if len(items) != lanes:
            raise UserError(f"{where}: lane_weights: {len(items)} weights, expected {lanes} "
                            f"(one per lane)")
        for k, x in enumerate(items):
            if not _is_number(x):
                raise UserError(f"{where}: lane_weights: weight {k + 1}: expected a number, "
                                f"got {x!r}")
            if not (math.isfinite(float(x)) and float(x) >= 0):
                raise UserError(f"{where}: lane_weights: weight {k + 1}: {_fmt(float(x))} "
                                f"must be finite and non-negative")
        out = np.array(items, dtype=np.float64)
        total = out.sum()
        if total <= 0:
            raise UserError(f"{where}: lane_weights: all weights are zero")
        out = out / total
    out.setflags(write=False)
    return out


def _check_terrain(terrain: np.ndarray, d: int, where: str) -> None:
    """Rows a positive multiple of ``D``; every value finite and in [-1, 1]."""
    n = terrain.shape[0]
    if n == 0:
        raise UserError(f"{where}: terrain: no rows")
    if n % d:
        raise UserError(f"{where}: terrain: {n} rows is not a multiple of region_length {d}")
    bad = ~(np.isfinite(terrain) & (terrain >= -1.0) & (terrain <= 1.0))
    if bad.any():
        i, j = map(int, np.argwhere(bad)[0])
        raise UserError(f"{where}: terrain row {i + 1}: cell {j + 1}: value "
                        f"{_fmt(terrain[i, j])} outside [-1, 1]")


@dataclass(frozen=True, eq=False)
class Road:
    """One road: a terrain grid plus the traffic parameters (docs/model.md section 1).

    ``terrain[i, j]`` is the terrain value in [-1, 1] of row ``i`` (0-based, driving order) and
    lane ``j + 1`` (lane 1 leftmost); shape ``(N, L)``, float64, read-only.
    ``lane_weights`` (shape ``(L,)``, sums to 1, read-only) is the lane distribution of a new
    car; ``None`` at construction means uniform. ``kind`` (:class:`RoadKind`) what the road
    was read from (``source`` names the file). Construction validates and raises
    :class:`UserError` naming ``source``. Equality and hashing use the content (name, grid,
    region length, traffic and kind), not ``source``.
    """

    name: str
    terrain: np.ndarray
    region_length: int
    spawn_probability: float
    lane_weights: np.ndarray | None = None
    source: str = "<memory>"
    kind: RoadKind = RoadKind.GRID

    def __post_init__(self) -> None:
        where = self.source
        if not isinstance(self.kind, RoadKind):
            raise TypeError(f"{where}: kind: expected a RoadKind, got {self.kind!r}")
        terrain = np.array(self.terrain, dtype=np.float64)  # a private copy
        if terrain.ndim != 2:
            raise UserError(f"{where}: terrain: expected a 2-d grid, got shape {terrain.shape}")
        lanes = check_lanes(terrain.shape[1], where)
        d = check_region_length(self.region_length, where)
        _check_terrain(terrain, d, where)
        p = _check_probability(self.spawn_probability, where)
        weights = _check_weights(self.lane_weights, lanes, where)
        terrain.setflags(write=False)
        object.__setattr__(self, "terrain", terrain)
        object.__setattr__(self, "region_length", d)
        object.__setattr__(self, "spawn_probability", p)
        object.__setattr__(self, "lane_weights", weights)

    # -- shape
    @property
    def lanes(self) -> int:
        """Number of lanes ``L``."""
        return int(self.terrain.shape[1])

    @property
    def rows(self) -> int:
        """Number of terrain rows ``N``."""
        return int(self.terrain.shape[0])

    @property
    def n_regions(self) -> int:
        """Number of regions ``N // D``."""
        return self.rows // self.region_length

    # -- derived roads
    def region(self, r: int) -> Road:
        """Region ``r`` (0-based) as a one-region road: rows ``r*D:(r+1)*D``, named
        ``f"{name}[{r+1}]"`` (docs/model.md section 1 numbers regions from 1)."""
        if not 0 <= r < self.n_regions:
            raise IndexError(f"{self.name}: region {r} out of range 0..{self.n_regions - 1}")
        d = self.region_length
        return Road(f"{self.name}[{r + 1}]", self.terrain[r * d:(r + 1) * d], d,
                    self.spawn_probability, self.lane_weights, self.source, self.kind)

    def with_traffic(self, spawn_probability: float | None = None,
                     lane_weights: Any = None) -> Road:
        """A validated copy with other traffic parameters (``None`` keeps the current one;
        ``lane_weights`` are normalised)."""
        return Road(self.name, self.terrain, self.region_length,
                    self.spawn_probability if spawn_probability is None else spawn_probability,
                    self.lane_weights if lane_weights is None else lane_weights, self.source,
                    self.kind)

    def paved_fraction(self) -> np.ndarray:
        """Shape ``(L,)``: the fraction of each lane's cells that are paved (not
        :func:`off_paved`, i.e. terrain value > 0)."""
        return (~off_paved(self.terrain)).mean(axis=0)

    # -- value semantics
    def _key(self) -> tuple:
        return (self.name, self.terrain.shape, self.terrain.tobytes(), self.region_length,
                self.spawn_probability, np.asarray(self.lane_weights).tobytes(), self.kind)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Road):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        return (f"Road(name={self.name!r}, rows={self.rows}, lanes={self.lanes}, "
                f"region_length={self.region_length}, "
                f"spawn_probability={self.spawn_probability:g}, source={self.source!r}, "
                f"kind={self.kind.value})")
