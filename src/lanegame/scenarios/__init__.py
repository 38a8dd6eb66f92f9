"""Roads and suites: the scenario files, their loader and validator.

A *road* (:class:`lanegame.road.Road`; docs/model.md section 1) is a terrain grid of ``N``
rows by ``L`` lanes, read top to bottom in driving order, cut into regions of ``D`` rows;
``N`` is a multiple of ``D``. The built-in roads (docs/model.md section 7) live in
``scenarios/roads/*.toml``: the basis roads ``R1``..``R8`` and the evaluation roads
``road1``..``road11``. A *suite* names the basis roads and the evaluation roads of one
experiment (``scenarios/suites/*.toml``: ``basis``, ``compare``, ``robustness``,
``thesis``); its optional ``[batch]`` table declares a batch for ``lanegame batch``
(format: :mod:`lanegame.batch`).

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

Modules: :mod:`~lanegame.scenarios.parse` (road files), :mod:`~lanegame.scenarios.catalogue`
(the built-in files, :func:`load_road`), :mod:`~lanegame.scenarios.suites` (suites, the
``[batch]`` table, :func:`resolve_roads`) and :mod:`~lanegame.scenarios.net` (SUMO
``.net.xml`` networks read as roads, pure XML). The :class:`~lanegame.road.Road` type itself
lives in :mod:`lanegame.road` and is re-exported here.
"""

from __future__ import annotations

from ..road import PAVED, UNPAVED, Road, natural_key
from .catalogue import builtin_road_names, builtin_suite_names, load_road
from .net import TERRAIN_PARAM, discretise_net
from .parse import road_from_toml_text
from .suites import (
    BatchTable,
    Suite,
    check_distinct,
    load_suite,
    resolve_roads,
    suite_from_toml_text,
)

__all__ = [
    "PAVED",
    "TERRAIN_PARAM",
    "UNPAVED",
    "BatchTable",
    "Road",
    "Suite",
    "builtin_road_names",
    "check_distinct",
    "builtin_suite_names",
    "discretise_net",
    "load_road",
    "load_suite",
    "natural_key",
    "resolve_roads",
    "road_from_toml_text",
    "suite_from_toml_text",
]
