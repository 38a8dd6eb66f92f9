"""Random roads of the kind a user would draw, to measure whether composition generalises
(thesis 4.4 composes basis primitives on roads never seen; docs/model.md sections 4 and 7).

A generated road has ``lanes`` lanes (default 5) and 20-40 rows in regions of 5. Its paved
part is a corridor whose centre and width drift smoothly from row to row (a damped random
walk of the centre's velocity and of the width); on top of it, with some probability, a
*diagonal* (a narrow band that moves one lane every row or two for a few rows, as roads 2-5
of the thesis) and an *island* (the corridor's middle unpaved for a few rows, splitting it in
two, as basis road R3). Every row keeps at least one paved cell. Paved cells are +0.5 and
unpaved -1 (docs/model.md section 1).

Determinism: everything is drawn from the ``numpy.random.Generator`` passed in;
:func:`random_roads` derives one child generator per road from a seed, so road ``i`` of a
seed is the same whatever the count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..seeds import child_seeds, generator
from . import PAVED, UNPAVED, Road

__all__ = ["GeneratorConfig", "random_road", "random_roads", "road_to_toml"]


@dataclass(frozen=True)
class GeneratorConfig:
    """Settings of the random-road generator.

    lanes            L, lanes per row
    region_length    D, rows per region (thesis 5)
    min_regions      fewest regions (4 x 5 = 20 rows)
    max_regions      most regions (8 x 5 = 40 rows)
    min_width        narrowest corridor [lanes]
    max_width        widest corridor [lanes]
    drift            standard deviation of the change of the centre's velocity per row
                     [lanes / row]; the velocity is damped by ``damping`` each row
    damping          factor on the centre's velocity per row (smooth drift, not a jump)
    width_drift      standard deviation of the width's change per row [lanes]
    diagonal_prob    chance that a road has a diagonal band
    diagonal_rows    (min, max) length of the band [rows]
    island_prob      chance that a road has an island
    island_rows      (min, max) length of the island [rows]
    spawn_probability  traffic (thesis 0.5)
    """

    lanes: int = 5
    region_length: int = 5
    min_regions: int = 4
    max_regions: int = 8
    min_width: float = 1.0
    max_width: float = 4.0
    drift: float = 0.25
    damping: float = 0.8
    width_drift: float = 0.35
    diagonal_prob: float = 0.5
    diagonal_rows: tuple[int, int] = (4, 10)
    island_prob: float = 0.5
    island_rows: tuple[int, int] = (2, 5)
    spawn_probability: float = 0.5

    def __post_init__(self):
        if self.lanes < 2 or self.region_length < 2:
            raise ValueError("need at least 2 lanes and a region length of at least 2")
        if not 1 <= self.min_regions <= self.max_regions:
            raise ValueError("need 1 <= min_regions <= max_regions")
        if not 0 < self.min_width <= self.max_width:
            raise ValueError("need 0 < min_width <= max_width")


def _corridor(rng: np.random.Generator, rows: int, cfg: GeneratorConfig
              ) -> tuple[np.ndarray, np.ndarray]:
    """Centre (rows,) and width (rows,) of a smoothly drifting corridor, in lane units
    (lane 0 .. L-1); the centre reflects at the edges."""
    L = cfg.lanes
    centre = np.empty(rows)
    width = np.empty(rows)
    c = rng.uniform(0.0, L - 1.0)
    w = rng.uniform(cfg.min_width, cfg.max_width)
    v = 0.0
    for n in range(rows):
        centre[n], width[n] = c, w
        v = cfg.damping * v + rng.normal(0.0, cfg.drift)
        c += v
        if c < 0.0 or c > L - 1.0:  # reflect: the corridor turns back at the road's edge
            c = -c if c < 0.0 else 2.0 * (L - 1.0) - c
            v = -v
        w = float(np.clip(w + rng.normal(0.0, cfg.width_drift), cfg.min_width, cfg.max_width))
    return centre, width


def random_road(rng: np.random.Generator, config: GeneratorConfig = GeneratorConfig(),
                name: str = "random") -> Road:
    """One random road (module docstring): terrain (N, L) with N a multiple of D in
    ``[min_regions, max_regions] x D``."""
    cfg = config
    L, D = cfg.lanes, cfg.region_length
    rows = int(rng.integers(cfg.min_regions, cfg.max_regions + 1)) * D
    centre, width = _corridor(rng, rows, cfg)
    lanes = np.arange(L)[None, :]
    paved = np.abs(lanes - centre[:, None]) <= width[:, None] / 2.0
    features = []
    if rng.random() < cfg.diagonal_prob:
        k = int(rng.integers(cfg.diagonal_rows[0], min(cfg.diagonal_rows[1], rows) + 1))
        first = int(rng.integers(0, rows - k + 1))
        pace = int(rng.choice([1, 2]))  # one lane every row or every second row
        band = int(rng.choice([1, 2]))
        left_to_right = bool(rng.random() < 0.5)
        start = 0 if left_to_right else L - band
        step = 1 if left_to_right else -1
        for j in range(k):
            lo = int(np.clip(start + step * (j // pace), 0, L - band))
            paved[first + j] = False
            paved[first + j, lo:lo + band] = True
        features.append(f"diagonal rows {first + 1}-{first + k}")
    if rng.random() < cfg.island_prob:
        k = int(rng.integers(cfg.island_rows[0], cfg.island_rows[1] + 1))
        first = int(rng.integers(0, rows - k + 1))
        for n in range(first, first + k):
            idx = np.flatnonzero(paved[n])
            if idx.size < 3:  # too narrow to split: widen it around its middle first
                mid = int(np.clip(round(centre[n]), 1, L - 2))
                paved[n, mid - 1:mid + 2] = True
                idx = np.flatnonzero(paved[n])
            paved[n, idx[idx.size // 2]] = False
        features.append(f"island rows {first + 1}-{first + k}")
    empty = ~paved.any(axis=1)
    for row in np.flatnonzero(empty):  # never a row without pavement
        paved[row, int(np.clip(round(centre[row]), 0, L - 1))] = True
    terrain = np.where(paved, PAVED, UNPAVED)
    source = "<generated: corridor" + "".join(f", {f}" for f in features) + ">"
    return Road(name, terrain, D, cfg.spawn_probability, None, source)


def random_roads(count: int, seed: int = 0, config: GeneratorConfig = GeneratorConfig(),
                 prefix: str = "gen") -> list[Road]:
    """``count`` random roads named ``<prefix><seed>-<i>`` (i from 1), road i drawn from the
    i-th child of ``SeedSequence(seed)``."""
    children = child_seeds(seed, count)
    return [random_road(generator(ss), config, f"{prefix}{seed}-{i + 1}")
            for i, ss in enumerate(children)]


def road_to_toml(road: Road, description: str | None = None) -> str:
    """A road file (the format of :mod:`lanegame.scenarios`) for ``road``: load it back with
    :func:`lanegame.scenarios.load_road`. Terrain cells other than +0.5 / -1 are written as
    numbers."""
    def cell(v: float) -> str:
        return "." if v == PAVED else "#" if v == UNPAVED else f"{v:g}"

    compact = all(v in (PAVED, UNPAVED) for v in road.terrain.ravel())
    sep = "" if compact else " "
    rows = "\n".join(sep.join(cell(v) for v in row) for row in road.terrain)
    lines = [f'name = "{road.name}"']
    desc = description if description is not None else road.source
    if desc:
        lines.append(f'description = "{desc}"')
    lines += [f"lanes = {road.lanes}", f"region_length = {road.region_length}",
              f"spawn_probability = {road.spawn_probability:g}"]
    assert road.lane_weights is not None  # a Road's own weights, set when it is made
    if not np.allclose(road.lane_weights, 1.0 / road.lanes):
        lines.append("lane_weights = [" + ", ".join(f"{w:g}" for w in road.lane_weights) + "]")
    lines.append(f'terrain = """\n{rows}\n"""')
    return "\n".join(lines) + "\n"
