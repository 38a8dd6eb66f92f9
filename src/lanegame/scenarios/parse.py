"""Road files: TOML text -> :class:`lanegame.road.Road` (format in :mod:`lanegame.scenarios`).

The TOML layer checks what only a file has (keys, TOML types, the terrain text, the name);
every property of the road itself (lane count, region length, row count, value range,
traffic) is checked by :class:`~lanegame.road.Road`'s own validators, so a road built in memory
and a road read from a file are refused with the same message.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UserError
from ..road import PAVED, UNPAVED, Road, check_lanes, check_region_length

__all__ = ["road_from_toml_text"]

_ROAD_REQUIRED = ("name", "lanes", "region_length", "spawn_probability", "terrain")
_ROAD_OPTIONAL = ("lane_weights", "description")
NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")
_CELL_HELP = "(expected '.', '#' or a number in [-1, 1])"


def parse_toml(text: str, source: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        hint = ""
        if text.startswith("\ufeff"):  # Notepad's UTF-8 with BOM: TOML wants plain UTF-8
            hint = " (the file starts with a byte-order mark; save it as UTF-8 without BOM)"
        raise UserError(f"{source}: malformed TOML: {exc}{hint}") from None


def read_text(path: Path) -> str:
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


def check_keys(data: dict, required: tuple, optional: tuple, source: str, kind: str) -> None:
    allowed = required + optional
    for key in data:
        if key not in allowed:
            raise UserError(f"{source}: {key}: unknown key in a {kind} file "
                            f"(allowed: {', '.join(allowed)})")
    for key in required:
        if key not in data:
            raise UserError(f"{source}: {key}: missing key")


def get(data: dict, key: str, types: tuple, what: str, source: str) -> Any:
    value = data[key]
    if isinstance(value, bool) and bool not in types or not isinstance(value, types):
        raise UserError(f"{source}: {key}: expected {what}, got {type(value).__name__} "
                        f"{value!r}"[:200])
    return value


def check_name(name: str, source: str) -> str:
    if not NAME_RE.match(name):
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
    if not (-1.0 <= value <= 1.0):  # also NaN; reported with the token as written
        raise UserError(f"{source}: terrain row {row}: cell {col}: value {token} "
                        f"outside [-1, 1]")
    return value


def _row_tokens(line: str, i: int, source: str) -> list[str]:
    tokens = line.split()
    if not tokens:
        raise UserError(f"{source}: terrain row {i}: empty row (blank lines are only "
                        f"allowed before the first and after the last row)")
    if len(tokens) == 1 and tokens[0] not in (".", "#"):
        word = tokens[0]
        if set(word) <= {".", "#"}:
            return list(word)
        try:
            float(word)  # a lone number: a one-cell row (reported as ragged by the caller)
        except ValueError:
            bad = next((c for c in word if c not in ".#"), word)
            raise UserError(f"{source}: terrain row {i}: unknown cell {bad!r} "
                            f"{_CELL_HELP}") from None
    return tokens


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
        cells = [_parse_cell(t, i, j, source)
                 for j, t in enumerate(_row_tokens(line, i, source), start=1)]
        if len(cells) != lanes:
            raise UserError(f"{source}: terrain row {i}: {len(cells)} cells, expected "
                            f"{lanes} (lanes = {lanes})")
        grid.append(cells)
    return np.array(grid, dtype=np.float64)


def is_suite_data(data: dict) -> bool:
    return "terrain" not in data and ("roads" in data or "basis" in data)


def road_from_data(data: dict, source: str) -> Road:
    """A road from a parsed road file's table (``source`` names it in error messages)."""
    if is_suite_data(data):
        raise UserError(f"{source}: is a suite file, not a road file")
    check_keys(data, _ROAD_REQUIRED, _ROAD_OPTIONAL, source, "road")
    name = check_name(get(data, "name", (str,), "a string", source), source)
    # Road's own checks, before the terrain is read: the rows are checked against ``lanes``
    lanes = check_lanes(get(data, "lanes", (int,), "an integer", source), source)
    d = check_region_length(get(data, "region_length", (int,), "an integer", source), source)
    p = get(data, "spawn_probability", (int, float), "a number", source)
    weights = None
    if "lane_weights" in data:
        weights = get(data, "lane_weights", (list,), "a list of numbers", source)
    if "description" in data:
        get(data, "description", (str,), "a string", source)
    text = get(data, "terrain", (str,), "a multi-line string", source)
    return Road(name, _parse_terrain(text, lanes, source), d, p, weights, source)


def road_from_toml_text(text: str, source: str) -> Road:
    """Parse and validate one road file's text; ``source`` names it in error messages."""
    return road_from_data(parse_toml(text, source), source)
