"""Roads and suites: the scenario files, their loader and validator.

A *road* (MODEL.md section 1) is a terrain grid of ``N`` rows by ``L`` lanes, read top to
bottom in driving order, cut into regions of ``D`` rows; ``N`` is a multiple of ``D``. The
built-in roads (MODEL.md section 7) live in ``scenarios/roads/*.toml``: the basis roads
``R1``..``R8`` and the evaluation roads ``road1``..``road11``. A *suite* names the basis roads
and the evaluation roads of one experiment (``scenarios/suites/*.toml``: ``basis``, ``thesis``).

Road file format (TOML)::

    name = "R2"
    description = "Basis road: lanes 2-4 paved."   # optional
    lanes = 5                 # L >= 2
    region_length = 5         # D >= 2; the row count must be a multiple of D
    spawn_probability = 0.5   # p in [0, 1]: chance that a new car appears each step
    # lane_weights = [1, 1, 1, 1, 1]   # optional spawn weights per lane, normalised to sum 1;
    #                                  # uniform by default (thesis); non-negative, not all zero
    terrain = \"\"\"
    #...#
    #...#
    #...#
    #...#
    #...#
    \"\"\"

A terrain row is either a compact string of ``.`` (paved, +0.5) and ``#`` (unpaved, -1), or
whitespace-separated tokens, each ``.``, ``#`` or a number in [-1, 1] (e.g.
``0.5 -1 0.2 . #``). Blank lines at the start and end of ``terrain`` are ignored. Row 1 is the
first row in driving order; the first cell of a row is lane 1 (leftmost). Unknown keys are
refused (to catch typos).

Suite file format (TOML)::

    name = "thesis"
    description = "..."                  # optional
    basis = ["R1", "R2", ...]            # roads the primitives are learned on
    roads = ["road1", "road2", ...]      # roads the composition is evaluated on

Each suite entry is a built-in road name or a path to a road file (relative paths are taken
from the suite file's directory).

Every problem raises :class:`lanegame.errors.UserError` with one line naming the file, the
place (key, or terrain row number, 1-based) and the problem, e.g.
``/tmp/x.toml: terrain row 3: unknown cell 'x' (expected '.', '#' or a number in [-1, 1])``.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UserError

__all__ = [
    "PAVED",
    "UNPAVED",
    "Road",
    "Suite",
    "builtin_road_names",
    "builtin_suite_names",
    "load_road",
    "load_suite",
    "resolve_roads",
    "road_from_toml_text",
    "suite_from_toml_text",
]

PAVED = 0.5
UNPAVED = -1.0

_HERE = Path(__file__).resolve().parent
_ROADS_DIR = _HERE / "roads"
_SUITES_DIR = _HERE / "suites"

_ROAD_REQUIRED = ("name", "lanes", "region_length", "spawn_probability", "terrain")
_ROAD_OPTIONAL = ("lane_weights", "description")
_SUITE_REQUIRED = ("name", "basis", "roads")
_SUITE_OPTIONAL = ("description", "batch")
# The ``[batch]`` table of a suite (read by ``lanegame batch``; lanegame.evaluation.batch).
_BATCH_KEYS = ("kind", "backends", "learners", "seeds", "calibrate", "settings", "quick")
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")
_CELL_HELP = "(expected '.', '#' or a number in [-1, 1])"


def _natural_key(name: str) -> tuple:
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name))


def _fmt(x: float) -> str:
    return f"{x:g}"


# ----------------------------------------------------------------------------------------------
# Road


@dataclass(frozen=True, eq=False)
class Road:
    """One road: a terrain grid plus the traffic parameters (MODEL.md section 1).

    ``terrain[i, j]`` is the terrain value in [-1, 1] of row ``i`` (0-based, driving order) and
    lane ``j + 1`` (lane 1 leftmost); shape ``(N, L)``, float64, read-only.
    ``lane_weights`` (shape ``(L,)``, sums to 1, read-only) is the lane distribution of a new
    car; ``None`` at construction means uniform. Construction validates and raises
    :class:`UserError` naming ``source``. Equality and hashing use the content (name, grid,
    region length and traffic), not ``source``.
    """

    name: str
    terrain: np.ndarray
    region_length: int
    spawn_probability: float
    lane_weights: np.ndarray | None = None
    source: str = "<memory>"

    def __post_init__(self) -> None:
        where = self.source
        terrain = np.array(self.terrain, dtype=np.float64)  # a private copy
        if terrain.ndim != 2:
            raise UserError(f"{where}: terrain: expected a 2-d grid, got shape {terrain.shape}")
        n, lanes = terrain.shape
        if lanes < 2:
            raise UserError(f"{where}: lanes: {lanes} lanes, need at least 2")
        if isinstance(self.region_length, bool) or not isinstance(
                self.region_length, (int, np.integer)):
            raise UserError(f"{where}: region_length: expected an integer")
        d = int(self.region_length)
        if d < 2:
            raise UserError(f"{where}: region_length: {d}, need at least 2")
        if n == 0:
            raise UserError(f"{where}: terrain: no rows")
        if n % d:
            raise UserError(f"{where}: terrain: {n} rows is not a multiple of "
                            f"region_length {d}")
        bad = ~(np.isfinite(terrain) & (terrain >= -1.0) & (terrain <= 1.0))
        if bad.any():
            i, j = map(int, np.argwhere(bad)[0])
            raise UserError(f"{where}: terrain row {i + 1}: cell {j + 1}: value "
                            f"{_fmt(terrain[i, j])} outside [-1, 1]")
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
        ``f"{name}[{r+1}]"`` (MODEL.md section 1 numbers regions from 1)."""
        if not 0 <= r < self.n_regions:
            raise IndexError(f"{self.name}: region {r} out of range 0..{self.n_regions - 1}")
        d = self.region_length
        return Road(f"{self.name}[{r + 1}]", self.terrain[r * d:(r + 1) * d], d,
                    self.spawn_probability, self.lane_weights, self.source)

    def with_traffic(self, spawn_probability: float | None = None,
                     lane_weights: Any = None) -> Road:
        """A validated copy with other traffic parameters (``None`` keeps the current one;
        ``lane_weights`` are normalised)."""
        return Road(self.name, self.terrain, self.region_length,
                    self.spawn_probability if spawn_probability is None else spawn_probability,
                    self.lane_weights if lane_weights is None else lane_weights, self.source)

    def paved_fraction(self) -> np.ndarray:
        """Shape ``(L,)``: the fraction of each lane's cells with terrain value > 0."""
        return (self.terrain > 0).mean(axis=0)

    # -- value semantics
    def _key(self) -> tuple:
        return (self.name, self.terrain.shape, self.terrain.tobytes(), self.region_length,
                self.spawn_probability, self.lane_weights.tobytes())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Road):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        return (f"Road(name={self.name!r}, rows={self.rows}, lanes={self.lanes}, "
                f"region_length={self.region_length}, "
                f"spawn_probability={self.spawn_probability:g}, source={self.source!r})")


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def _check_probability(p: Any, where: str) -> float:
    if not _is_number(p):
        raise UserError(f"{where}: spawn_probability: expected a number, got {p!r}")
    p = float(p)
    if not (0.0 <= p <= 1.0):  # also catches NaN
        raise UserError(f"{where}: spawn_probability: {_fmt(p)} outside [0, 1]")
    return p


def _check_weights(w: Any, lanes: int, where: str) -> np.ndarray:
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


# ----------------------------------------------------------------------------------------------
# Parsing


def _parse_toml(text: str, source: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{source}: malformed TOML: {exc}") from None


def _read_text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise UserError(f"{path}: is a directory, not a .toml file") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: not UTF-8 text (byte {exc.start})") from None


def _check_keys(data: dict, required: tuple, optional: tuple, source: str, kind: str) -> None:
    allowed = required + optional
    for key in data:
        if key not in allowed:
            raise UserError(f"{source}: {key}: unknown key in a {kind} file "
                            f"(allowed: {', '.join(allowed)})")
    for key in required:
        if key not in data:
            raise UserError(f"{source}: {key}: missing key")


def _get(data: dict, key: str, types: tuple, what: str, source: str) -> Any:
    value = data[key]
    if isinstance(value, bool) and bool not in types or not isinstance(value, types):
        raise UserError(f"{source}: {key}: expected {what}, got {type(value).__name__} "
                        f"{value!r}"[:200])
    return value


def _check_name(name: str, source: str) -> str:
    if not _NAME_RE.match(name):
        raise UserError(f"{source}: name: {name!r} is not a valid name (letters, digits, "
                        f"'_', '-', '.'; it names output files)")
    return name


def _parse_cell(token: str, row: int, col: int, source: str) -> float:
    if token == ".":
        return PAVED
    if token == "#":
        return UNPAVED
    try:
        value = float(token)
    except ValueError:
        raise UserError(f"{source}: terrain row {row}: unknown cell {token!r} "
                        f"{_CELL_HELP}") from None
    if not (-1.0 <= value <= 1.0):  # also NaN
        raise UserError(f"{source}: terrain row {row}: cell {col}: value {token} "
                        f"outside [-1, 1]")
    return value


def _parse_terrain(text: str, lanes: int, source: str) -> np.ndarray:
    lines = text.splitlines()
    while lines and not lines[0].strip():
        lines.pop(0)
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise UserError(f"{source}: terrain: no rows")
    grid = []
    for i, line in enumerate(lines, start=1):
        tokens = line.split()
        if not tokens:
            raise UserError(f"{source}: terrain row {i}: empty row (blank lines are only "
                            f"allowed before the first and after the last row)")
        if len(tokens) == 1 and tokens[0] not in (".", "#"):
            word = tokens[0]
            if set(word) <= {".", "#"}:
                tokens = list(word)
            else:
                try:
                    float(word)  # a lone number: a one-cell row (reported as ragged below)
                except ValueError:
                    bad = next((c for c in word if c not in ".#"), word)
                    raise UserError(f"{source}: terrain row {i}: unknown cell {bad!r} "
                                    f"{_CELL_HELP}") from None
        cells = [_parse_cell(t, i, j, source) for j, t in enumerate(tokens, start=1)]
        if len(cells) != lanes:
            raise UserError(f"{source}: terrain row {i}: {len(cells)} cells, expected "
                            f"{lanes} (lanes = {lanes})")
        grid.append(cells)
    return np.array(grid, dtype=np.float64)


def _is_suite_data(data: dict) -> bool:
    return "terrain" not in data and ("roads" in data or "basis" in data)


def _road_from_data(data: dict, source: str) -> Road:
    if _is_suite_data(data):
        raise UserError(f"{source}: is a suite file, not a road file")
    _check_keys(data, _ROAD_REQUIRED, _ROAD_OPTIONAL, source, "road")
    name = _check_name(_get(data, "name", (str,), "a string", source), source)
    lanes = _get(data, "lanes", (int,), "an integer", source)
    if lanes < 2:
        raise UserError(f"{source}: lanes: {lanes} lanes, need at least 2")
    d = _get(data, "region_length", (int,), "an integer", source)
    if d < 2:
        raise UserError(f"{source}: region_length: {d}, need at least 2")
    p = _get(data, "spawn_probability", (int, float), "a number", source)
    weights = None
    if "lane_weights" in data:
        weights = _get(data, "lane_weights", (list,), "a list of numbers", source)
    if "description" in data:
        _get(data, "description", (str,), "a string", source)
    text = _get(data, "terrain", (str,), "a multi-line string", source)
    terrain = _parse_terrain(text, lanes, source)
    n = terrain.shape[0]
    if n % d:
        raise UserError(f"{source}: terrain: {n} rows is not a multiple of region_length {d}")
    return Road(name, terrain, d, p, weights, source)


def road_from_toml_text(text: str, source: str) -> Road:
    """Parse and validate one road file's text; ``source`` names it in error messages."""
    return _road_from_data(_parse_toml(text, source), source)


# ----------------------------------------------------------------------------------------------
# Built-ins


def builtin_road_names() -> list[str]:
    """``["R1", ..., "R8", "road1", ..., "road11"]``: the road files shipped with lanegame."""
    return sorted((p.stem for p in _ROADS_DIR.glob("*.toml")), key=_natural_key)


def builtin_suite_names() -> list[str]:
    """The suite files shipped with lanegame (``["basis", "thesis"]``)."""
    return sorted(p.stem for p in _SUITES_DIR.glob("*.toml"))


def _looks_like_path(s: str) -> bool:
    return s.endswith((".toml", ".net.xml")) or "/" in s or "\\" in s or Path(s).exists()


def _road_from_net(path: str) -> Road:
    """A SUMO ``.net.xml`` whose lanes carry ``terrain`` parameters (the format ``lanegame
    sumo-net`` writes; README "SUMO networks"), discretised into the grid road with the
    thesis's traffic (spawn probability 0.5, uniform lanes)."""
    from ..adapters.sumo import discretise_net  # XML only: needs neither libsumo nor SUMO

    return discretise_net(path)


def _unknown_name(name: str, suites: bool) -> UserError:
    msg = f"{name}: unknown road (built-in roads: {', '.join(builtin_road_names())}"
    if suites:
        msg += f"; suites: {', '.join(builtin_suite_names())}"
    return UserError(msg + "; or give a path to a .toml or SUMO .net.xml file)")


def load_road(name_or_path: str) -> Road:
    """A built-in road by name (source ``"builtin:<name>"``), or a road file by path: TOML, or
    a SUMO ``.net.xml`` with terrain lane parameters."""
    name_or_path = str(name_or_path)
    if name_or_path in builtin_road_names():
        source = f"builtin:{name_or_path}"
        road = road_from_toml_text(_read_text(_ROADS_DIR / f"{name_or_path}.toml"), source)
        if road.name != name_or_path:
            raise UserError(f"{source}: name: {road.name!r} differs from the file name")
        return road
    if name_or_path.endswith(".net.xml"):
        return _road_from_net(name_or_path)
    if _looks_like_path(name_or_path):
        return road_from_toml_text(_read_text(Path(name_or_path)), name_or_path)
    raise _unknown_name(name_or_path, suites=False)


# ----------------------------------------------------------------------------------------------
# Suites


@dataclass(frozen=True)
class Suite:
    """One experiment's roads: ``basis`` (learn a primitive on each) and ``roads`` (evaluate the
    composition on each). Entries are built-in road names or absolute paths of road files.
    ``data`` is the raw TOML table (later features read their own keys from it)."""

    name: str
    basis: tuple[str, ...]
    roads: tuple[str, ...]
    source: str
    data: dict = field(default_factory=dict, compare=False, hash=False, repr=False)

    def basis_roads(self) -> list[Road]:
        return [load_road(x) for x in self.basis]

    def evaluation_roads(self) -> list[Road]:
        return [load_road(x) for x in self.roads]


def _suite_entries(data: dict, key: str, source: str, base: Path | None) -> tuple[str, ...]:
    items = _get(data, key, (list,), "a list of road names", source)
    if not items:
        raise UserError(f"{source}: {key}: empty list")
    builtins = builtin_road_names()
    out = []
    for k, item in enumerate(items, start=1):
        if not isinstance(item, str):
            raise UserError(f"{source}: {key}: entry {k}: expected a road name, got {item!r}")
        if item in builtins:
            out.append(item)
        elif _looks_like_path(item) or (base is not None and (base / item).exists()):
            path = Path(item)
            if not path.is_absolute() and base is not None:
                path = base / path
            if not path.is_file():
                raise UserError(f"{source}: {key}: entry {k}: {item}: no such road file")
            load_road(str(path))  # validate now; errors name the road file
            out.append(str(path.resolve()))
        else:
            raise UserError(f"{source}: {key}: entry {k}: {item!r} is not a built-in road "
                            f"(built-in roads: {', '.join(builtins)}) nor a road file")
    return tuple(out)


def _suite_from_data(data: dict, source: str, base: Path | None) -> Suite:
    if "terrain" in data:
        raise UserError(f"{source}: is a road file, not a suite file")
    _check_keys(data, _SUITE_REQUIRED, _SUITE_OPTIONAL, source, "suite")
    name = _check_name(_get(data, "name", (str,), "a string", source), source)
    if "description" in data:
        _get(data, "description", (str,), "a string", source)
    basis = _suite_entries(data, "basis", source, base)
    roads = _suite_entries(data, "roads", source, base)
    if "batch" in data:
        _check_batch(data["batch"], source)
    return Suite(name, basis, roads, source, data)


def _check_batch_names(batch: dict, key: str, source: str) -> None:
    items = batch[key]
    if not isinstance(items, list) or not items:
        raise UserError(f"{source}: batch.{key}: expected a non-empty list of names")
    for k, item in enumerate(items, start=1):
        if not isinstance(item, str) or not _NAME_RE.match(item):
            raise UserError(f"{source}: batch.{key}: entry {k}: {item!r} is not a valid name")
    if len(set(items)) != len(items):
        raise UserError(f"{source}: batch.{key}: repeated entries")


def _check_batch_settings(table: Any, key: str, source: str) -> None:
    if not isinstance(table, dict):
        raise UserError(f"{source}: batch.{key}: expected a table of settings")
    for name, value in table.items():
        place = f"batch.{key}.{name}"
        if not _NAME_RE.match(name):
            raise UserError(f"{source}: {place}: not a valid setting name")
        values = value if isinstance(value, list) else [value]
        if not values:
            raise UserError(f"{source}: {place}: empty list")
        for v in values:
            if isinstance(v, (dict, list)) or not isinstance(v, (str, int, float, bool)):
                raise UserError(f"{source}: {place}: expected a string, number or boolean "
                                f"(or a list of them, one task each), got {v!r}"[:200])
            if isinstance(v, float) and not math.isfinite(v):
                raise UserError(f"{source}: {place}: {v!r} is not finite")


def _check_batch(batch: Any, source: str) -> None:
    """Structure of a suite's ``[batch]`` table (the kinds and backends themselves are checked
    by lanegame.evaluation.batch, which knows them)."""
    if not isinstance(batch, dict):
        raise UserError(f"{source}: batch: expected a table ([batch])")
    for key in batch:
        if key not in _BATCH_KEYS:
            raise UserError(f"{source}: batch.{key}: unknown key in a suite's [batch] table "
                            f"(allowed: {', '.join(_BATCH_KEYS)})")
    for key in ("kind", "backends"):
        if key not in batch:
            raise UserError(f"{source}: batch.{key}: missing key")
    if not isinstance(batch["kind"], str) or not _NAME_RE.match(batch["kind"]):
        raise UserError(f"{source}: batch.kind: expected a task kind name, "
                        f"got {batch['kind']!r}")
    for key in ("backends", "learners", "calibrate"):
        if key in batch:
            _check_batch_names(batch, key, source)
    if "seeds" in batch:
        seeds = batch["seeds"]
        if not isinstance(seeds, list) or not seeds:
            raise UserError(f"{source}: batch.seeds: expected a non-empty list of integers")
        for k, s in enumerate(seeds, start=1):
            if isinstance(s, bool) or not isinstance(s, int) or s < 0:
                raise UserError(f"{source}: batch.seeds: entry {k}: {s!r} is not a "
                                f"non-negative integer")
        if len(set(seeds)) != len(seeds):
            raise UserError(f"{source}: batch.seeds: repeated entries")
    for key in ("settings", "quick"):
        if key in batch:
            _check_batch_settings(batch[key], key, source)


def suite_from_toml_text(text: str, source: str, base: Path | None = None) -> Suite:
    """Parse and validate one suite file's text; relative road paths are taken from ``base``."""
    return _suite_from_data(_parse_toml(text, source), source, base)


def load_suite(name_or_path: str) -> Suite:
    """A built-in suite by name (``basis``, ``thesis``), or a suite file by path."""
    name_or_path = str(name_or_path)
    if name_or_path in builtin_suite_names():
        path = _SUITES_DIR / f"{name_or_path}.toml"
        return suite_from_toml_text(_read_text(path), f"builtin:{name_or_path}", _SUITES_DIR)
    if _looks_like_path(name_or_path):
        path = Path(name_or_path)
        return suite_from_toml_text(_read_text(path), name_or_path, path.parent)
    raise UserError(f"{name_or_path}: unknown suite (built-in suites: "
                    f"{', '.join(builtin_suite_names())}; or give a path to a .toml file)")


def resolve_roads(items: list[str]) -> list[Road]:
    """Roads for a list of items, in order: each a built-in road name, a built-in suite name
    (its ``roads``), or a path to a road file or a suite file. Road names take precedence."""
    out: list[Road] = []
    roads, suites = builtin_road_names(), builtin_suite_names()
    for item in items:
        item = str(item)
        if item in roads:
            out.append(load_road(item))
        elif item in suites:
            out.extend(load_suite(item).evaluation_roads())
        elif item.endswith(".net.xml"):
            out.append(_road_from_net(item))
        elif _looks_like_path(item):
            path = Path(item)
            data = _parse_toml(_read_text(path), item)
            if _is_suite_data(data):
                out.extend(_suite_from_data(data, item, path.parent).evaluation_roads())
            else:
                out.append(_road_from_data(data, item))
        else:
            raise _unknown_name(item, suites=True)
    return out
