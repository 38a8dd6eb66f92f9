"""The table of roads that ``lanegame roads [NAME|FILE|SUITE ...] [--png DIR]``
(:mod:`lanegame.cli.roads`) prints: validate roads and list them.

With no arguments, lists every built-in road. Each item is a built-in road name, a suite name
(its evaluation roads), or a path to a road or suite file (format: :mod:`lanegame.scenarios`).
Every road is validated before anything is written; ``--png DIR`` then draws one terrain
picture per road, ``DIR/<name>.png``. The ``states`` and ``memory`` columns are the size of
each road's exact model (states = car configurations x lanes x rows) and the size guard's
estimate of its peak memory (:mod:`lanegame.grid.size`), computed without building it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import UserError
from ..grid.size import estimate, human_bytes
from ..scenarios import Road


def unique_roads(roads: list[Road]) -> list[Road]:
    """Drop repeats of the same road; refuse two different roads with one name (their PNGs
    would overwrite each other)."""
    seen: dict[str, Road] = {}
    out = []
    for road in roads:
        other = seen.get(road.name)
        if other is None:
            seen[road.name] = road
            out.append(road)
        elif other != road:
            raise UserError(f"{road.source}: name: {road.name!r} is also the name of a "
                            f"different road in {other.source}")
    return out


def roads_table(roads: list[Road]) -> pd.DataFrame:
    """One row per road: name, size, regions, D, spawn p, paved fraction per lane
    (``lane1``..), the spawn lane distribution and the source."""
    max_lanes = max(r.lanes for r in roads)
    rows = []
    for r in roads:
        size = estimate(r.lanes, r.region_length, r.rows)
        row = {"name": r.name, "rows x lanes": f"{r.rows} x {r.lanes}",
               "regions": r.n_regions, "D": r.region_length, "spawn p": r.spawn_probability,
               "states": f"{size.states:,}", "memory": human_bytes(size.bytes)}
        frac = r.paved_fraction()
        for k in range(max_lanes):
            row[f"lane{k + 1}"] = float(frac[k]) if k < r.lanes else float("nan")
        weights = r.lane_weights
        assert weights is not None  # Road.__post_init__ resolves the default
        uniform = bool(np.allclose(weights, 1.0 / r.lanes))
        row["spawn lanes"] = "uniform" if uniform else " ".join(f"{w:.2f}" for w in weights)
        row["source"] = r.source
        rows.append(row)
    return pd.DataFrame(rows)


