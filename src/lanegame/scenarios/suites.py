"""Suites: one experiment's basis roads, evaluation roads and (optionally) its batch.

A suite file names the roads the primitives are learned on (``basis``) and the roads the
composition is evaluated on (``roads``); its optional ``[batch]`` table declares a batch for
``lanegame batch`` (:mod:`lanegame.batch`). This module is the one place where the ``[batch]``
table's *structure* is checked (keys, types, names, seeds, settings values); it returns it as
a typed :class:`BatchTable`. What the names mean (which task kinds and backends exist, which
settings a kind accepts) is known to :mod:`lanegame.batch.plan`, which checks only that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import SettingError, UserError
from ..road import Road
from .catalogue import (
    SUITES_DIR,
    builtin_road_names,
    builtin_suite_names,
    empty_road_name,
    load_road,
    looks_like_path,
    unknown_name,
)
from .parse import (
    NAME_RE,
    check_keys,
    check_name,
    get,
    is_suite_data,
    parse_toml,
    read_text,
    road_from_data,
)
from .sumocfg import is_scenario

__all__ = ["BATCH_KEYS", "BatchTable", "Suite", "check_distinct", "load_suite", "resolve_roads",
           "suite_from_toml_text"]

_SUITE_REQUIRED = ("name", "basis", "roads")
_SUITE_OPTIONAL = ("description", "batch")
#: Settings that count something: the least value and why (checked when the suite is read,
#: so a bad value is refused before any task runs).
_COUNTS = {"replicates": (2, "an interval needs at least 2 drives"),
           "steps": (1, "need at least 1"),
           "calibration_steps": (1, "need at least 1"),
           "calibration_episodes": (1, "need at least 1")}
#: Settings that are a rate per step, at least 0 (the demonstrator's tolerances,
#: docs/model.md section 5.6).
_RATES = ("off_paved_tolerance", "collision_tolerance")
#: The keys of a suite's ``[batch]`` table.
BATCH_KEYS = ("kind", "backends", "learners", "seeds", "calibrate", "settings", "quick")


@dataclass(frozen=True)
class BatchTable:
    """A suite's ``[batch]`` table, structure-checked (format: :mod:`lanegame.batch`).

    ``kind`` the task kind; ``backends``, ``learners``, ``calibrate`` non-empty tuples of
    distinct names (``learners``/``calibrate`` empty when not given); ``seeds`` distinct
    non-negative integers (default ``(0,)``); ``settings`` and ``quick`` map a setting name to
    a string, number or boolean, or a non-empty list of them (a sweep: one task per value)."""

    kind: str
    backends: tuple[str, ...]
    learners: tuple[str, ...] = ()
    seeds: tuple[int, ...] = (0,)
    calibrate: tuple[str, ...] = ()
    settings: dict[str, Any] = field(default_factory=dict, hash=False)
    quick: dict[str, Any] = field(default_factory=dict, hash=False)

    def settings_for(self, quick: bool) -> dict[str, Any]:
        """The settings table, with the ``quick`` table laid over it under ``--quick``."""
        out = dict(self.settings)
        if quick:
            out.update(self.quick)
        return out


@dataclass(frozen=True)
class Suite:
    """One experiment's roads: ``basis`` (learn a primitive on each) and ``roads`` (evaluate the
    composition on each). Entries are built-in road names or absolute paths of road files.
    ``batch`` is the checked ``[batch]`` table (None when the suite declares none); ``data`` is
    the raw TOML table."""

    name: str
    basis: tuple[str, ...]
    roads: tuple[str, ...]
    source: str
    data: dict = field(default_factory=dict, compare=False, hash=False, repr=False)
    batch: BatchTable | None = field(default=None, compare=False, hash=False, repr=False)

    def basis_roads(self) -> list[Road]:
        return [load_road(x) for x in self.basis]

    def evaluation_roads(self) -> list[Road]:
        return [load_road(x) for x in self.roads]


def _suite_entries(data: dict, key: str, source: str, base: Path | None) -> tuple[str, ...]:
    items = get(data, key, (list,), "a list of road names", source)
    if not items:
        raise UserError(f"{source}: {key}: empty list")
    builtins = builtin_road_names()
    out = []
    for k, item in enumerate(items, start=1):
        if not isinstance(item, str):
            raise UserError(f"{source}: {key}: entry {k}: expected a road name, got {item!r}")
        if item in builtins:
            out.append(item)
        elif looks_like_path(item) or (base is not None and (base / item).exists()):
            path = Path(item)
            if not path.is_absolute() and base is not None:
                path = base / path
            if not path.is_file():
                raise UserError(f"{source}: {key}: entry {k}: {item}: no such road file")
            load_road(str(path))  # validate now; errors name the road file
            item = str(path.resolve())
            out.append(item)
        else:
            raise UserError(f"{source}: {key}: entry {k}: {item!r} is not a built-in road "
                            f"(built-in roads: {', '.join(builtins)}) nor a road file")
        if out.index(item) != len(out) - 1:
            raise UserError(f"{source}: {key}: entry {k}: {items[k - 1]!r} repeats entry "
                            f"{out.index(item) + 1} (each road may appear once)")
    return tuple(out)


def _suite_from_data(data: dict, source: str, base: Path | None) -> Suite:
    if "terrain" in data:
        raise UserError(f"{source}: is a road file, not a suite file")
    check_keys(data, _SUITE_REQUIRED, _SUITE_OPTIONAL, source, "suite")
    name = check_name(get(data, "name", (str,), "a string", source), source)
    if "description" in data:
        get(data, "description", (str,), "a string", source)
    basis = _suite_entries(data, "basis", source, base)
    roads = _suite_entries(data, "roads", source, base)
    batch = _batch_table(data["batch"], source) if "batch" in data else None
    return Suite(name, basis, roads, source, data, batch)


# ----------------------------------------------------------------------------------------------
# The [batch] table


def _names(batch: dict, key: str, source: str) -> tuple[str, ...]:
    items = batch[key]
    if not isinstance(items, list) or not items:
        raise UserError(f"{source}: batch.{key}: expected a non-empty list of names")
    for k, item in enumerate(items, start=1):
        if not isinstance(item, str) or not NAME_RE.match(item):
            raise UserError(f"{source}: batch.{key}: entry {k}: {item!r} is not a valid name")
    if len(set(items)) != len(items):
        raise UserError(f"{source}: batch.{key}: repeated entries")
    return tuple(items)


def _seeds(batch: dict, source: str) -> tuple[int, ...]:
    seeds = batch["seeds"]
    if not isinstance(seeds, list) or not seeds:
        raise UserError(f"{source}: batch.seeds: expected a non-empty list of integers")
    for k, s in enumerate(seeds, start=1):
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise UserError(f"{source}: batch.seeds: entry {k}: {s!r} is not a "
                            f"non-negative integer")
    if len(set(seeds)) != len(seeds):
        raise UserError(f"{source}: batch.seeds: repeated entries")
    return tuple(seeds)


def _settings(table: Any, key: str, source: str) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise UserError(f"{source}: batch.{key}: expected a table of settings")
    for name, value in table.items():
        place = f"batch.{key}.{name}"
        if not NAME_RE.match(name):
            raise UserError(f"{source}: {place}: not a valid setting name")
        values = value if isinstance(value, list) else [value]
        if not values:
            raise UserError(f"{source}: {place}: empty list")
        for k, v in enumerate(values, start=1):
            if isinstance(v, (dict, list)) or not isinstance(v, (str, int, float, bool)):
                raise UserError(f"{source}: {place}: expected a string, number or boolean "
                                f"(or a list of them, one task each), got {v!r}"[:200])
            if isinstance(v, float) and not math.isfinite(v):
                raise UserError(f"{source}: {place}: {v!r} is not finite")
            if name in _COUNTS:
                low, why = _COUNTS[name]
                if isinstance(v, bool) or not isinstance(v, int):
                    raise UserError(f"{source}: {place}: expected an integer, got {v!r}"[:200])
                if v < low:
                    raise UserError(f"{source}: {place}: {v}: {why}")
            if name in _RATES and (isinstance(v, bool) or not isinstance(v, int | float)
                                   or v < 0):
                raise UserError(f"{source}: {place}: {v!r}: expected a rate >= 0 per step"[:200])
            if name == "collision_weight" and (isinstance(v, bool)
                                               or not isinstance(v, (int, float)) or v < 1):
                raise UserError(f"{source}: {place}: {v!r}: need a number >= 1 (the factor "
                                f"on no_collision, docs/model.md section 4.9)"[:200])
            if name == "collision_budget" and v != "off" and (
                    isinstance(v, (bool, str)) or v < 0):
                raise UserError(f"{source}: {place}: {v!r}: need a number >= 0 (collisions "
                                f"per step) or \"off\""[:200])
            if name in TRAFFIC_SETTINGS:
                _check_traffic(v, f"{source}: {place}"
                                  + (f": entry {k}" if isinstance(value, list) else ""))
    return dict(table)


#: The settings that name a traffic mode (:mod:`lanegame.traffic`).
TRAFFIC_SETTINGS = ("traffic", "demo_traffic")


def _check_traffic(value: Any, where: str) -> None:
    """Parse a traffic setting where the suite is read, so that a bad mode names the file and
    the place; the table keeps the text (a task's settings are its JSON, and the task parses
    the spec into the :class:`lanegame.traffic.Traffic` of its config). Imported
    here: reading a road imports nothing of the adapters' package."""
    from ..traffic import parse_traffic

    try:
        parse_traffic(value)
    except SettingError as exc:
        raise UserError(f"{where}: {exc.problem}") from None


def _batch_table(batch: Any, source: str) -> BatchTable:
    """Check the structure of a suite's ``[batch]`` table (the meaning of its names is
    :mod:`lanegame.batch.plan`'s business) and return it typed."""
    if not isinstance(batch, dict):
        raise UserError(f"{source}: batch: expected a table ([batch])")
    for key in batch:
        if key not in BATCH_KEYS:
            raise UserError(f"{source}: batch.{key}: unknown key in a suite's [batch] table "
                            f"(allowed: {', '.join(BATCH_KEYS)})")
    for key in ("kind", "backends"):
        if key not in batch:
            raise UserError(f"{source}: batch.{key}: missing key")
    if not isinstance(batch["kind"], str) or not NAME_RE.match(batch["kind"]):
        raise UserError(f"{source}: batch.kind: expected a task kind name, "
                        f"got {batch['kind']!r}")
    lists = {key: _names(batch, key, source)
             for key in ("backends", "learners", "calibrate") if key in batch}
    return BatchTable(
        kind=batch["kind"], backends=lists["backends"], learners=lists.get("learners", ()),
        seeds=_seeds(batch, source) if "seeds" in batch else (0,),
        calibrate=lists.get("calibrate", ()),
        settings=_settings(batch["settings"], "settings", source) if "settings" in batch else {},
        quick=_settings(batch["quick"], "quick", source) if "quick" in batch else {})


def suite_from_toml_text(text: str, source: str, base: Path | None = None) -> Suite:
    """Parse and validate one suite file's text; relative road paths are taken from ``base``."""
    return _suite_from_data(parse_toml(text, source), source, base)


def load_suite(name_or_path: str) -> Suite:
    """A built-in suite by name (``basis``, ``compare``, ``robustness``, ``thesis``), or a
    suite file by path."""
    name_or_path = str(name_or_path)
    if name_or_path in builtin_suite_names():
        path = SUITES_DIR / f"{name_or_path}.toml"
        return suite_from_toml_text(read_text(path), f"builtin:{name_or_path}", SUITES_DIR)
    if looks_like_path(name_or_path):
        path = Path(name_or_path)
        return suite_from_toml_text(read_text(path), name_or_path, path.parent)
    raise UserError(f"{name_or_path}: unknown suite (built-in suites: "
                    f"{', '.join(builtin_suite_names())}; or give a path to a .toml file)")


def check_distinct(roads: list[Road]) -> list[Road]:
    """``roads`` when no two share a name; else a one-line :class:`SettingError` of
    ``roads`` naming the road and where each came from (the same name twice, the same file twice,
    or two files that define the same road name: its rows would be driven twice and its
    results could not be told apart)."""
    seen: dict[str, Road] = {}
    for road in roads:
        first = seen.setdefault(road.name, road)
        if first is not road:
            where = (f"twice by {road.source}" if first.source == road.source
                     else f"by {first.source} and by {road.source}")
            raise SettingError("roads", f"road {road.name!r} is given {where}; each road may "
                                        f"appear once (a suite counts its roads)")
    return roads


def resolve_roads(items: list[str]) -> list[Road]:
    """Roads for a list of items, in order: each a built-in road name, a built-in suite name
    (its ``roads``), or a path to a road file (TOML, SUMO ``.net.xml`` or ``.sumocfg``) or a
    suite file.
    Road names take precedence."""
    out: list[Road] = []
    roads, suites = builtin_road_names(), builtin_suite_names()
    for item in items:
        item = str(item)
        if not item.strip():
            raise empty_road_name()
        if item in roads:
            out.append(load_road(item))
        elif item in suites:
            out.extend(load_suite(item).evaluation_roads())
        elif item.endswith(".net.xml") or is_scenario(item):
            out.append(load_road(item))
        elif looks_like_path(item):
            path = Path(item)
            data = parse_toml(read_text(path), item)
            if is_suite_data(data):
                out.extend(_suite_from_data(data, item, path.parent).evaluation_roads())
            else:
                out.append(road_from_data(data, item))
        else:
            raise unknown_name(item, suites=True)
    return out
