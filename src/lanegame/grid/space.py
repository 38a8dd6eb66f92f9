"""The thesis road's observation space, its feature vocabulary and policy tables.

State (thesis 4.2.1, docs/model.md section 1.3): ``s = (lane, row, c_1..c_L)`` where ``lane`` is
0-based (0 = grid lane 1, the leftmost), ``row`` is the agent's terrain row (0-based, within the
region for a basis policy or along the road for a road policy) and ``c_k`` is the row (1..D, D =
the agent's own row) of the nearest car in lane ``k``, 0 for none. Each traffic row holds at most
one car, so the non-zero ``c_k`` are distinct: the reachable car configurations are the partial
injections of lanes into rows (1,546 for L = D = 5), not the appendix's ``(D+1)^L`` table rows.

Actions are 0 = left, 1 = stay, 2 = right (lane index -1, 0, +1, clamped at the edges).

Features (thesis 4.2.1), ``k = L + 1`` of them, of a step's outcome: feature ``j < L`` is the
terrain value of the agent's cell when it ends the step in lane ``j`` (else 0); feature ``L``
(``no_collision``) is -1 on a collision, +0.5 otherwise. Every backend emits this vocabulary.
"""

from __future__ import annotations

from dataclasses import InitVar, dataclass, field
from functools import lru_cache
from itertools import combinations, permutations
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

LEFT, STAY, RIGHT = 0, 1, 2
ACTIONS = ("left", "stay", "right")
N_ACTIONS = 3
COLLISION_VALUE = -1.0
NO_COLLISION_VALUE = 0.5


def collision_value(collision: ArrayLike) -> np.ndarray:
    """The ``no_collision`` feature of a step: :data:`COLLISION_VALUE` (-1) on a collision,
    :data:`NO_COLLISION_VALUE` (+0.5) otherwise (thesis 4.2.1). Bools of any shape -> floats
    of the same shape."""
    return np.where(collision, COLLISION_VALUE, NO_COLLISION_VALUE)


def step_reward(terrain: ArrayLike, collision: ArrayLike) -> np.ndarray:
    """Reward of one step: its features summed with equal weights, i.e. the terrain value of
    the cell the step ends on plus :func:`collision_value` (docs/model.md section 5.1; in
    [-2, 1]). Broadcasts ``terrain`` (floats) against ``collision`` (bools)."""
    return np.asarray(terrain, dtype=np.float64) + collision_value(collision)


@lru_cache(maxsize=64)  # the adapters name every simulator step's features
def feature_names(lanes: int) -> tuple[str, ...]:
    """The named features shared by all backends: ``lane_1..lane_L, no_collision``."""
    return tuple(f"lane_{j + 1}" for j in range(lanes)) + ("no_collision",)


def next_lane_map(lanes: int) -> np.ndarray:
    """``next_lane[l, a]``, shape (L, 3): the lane after action ``a`` from lane ``l``."""
    return np.clip(np.arange(lanes)[:, None] + np.arange(N_ACTIONS)[None, :] - 1, 0, lanes - 1)


@dataclass(frozen=True, eq=False)
class CarSpace:
    """The reachable car configurations for ``lanes`` lanes and a window of ``depth`` rows.

    ``configs`` has shape (C, L), int8: row of the nearest car per lane (0 = none), sorted by
    the base-(D+1) code ``sum_k c_k (D+1)^k``. ``lookup`` maps a code to its index in 0..C-1.
    """

    lanes: int
    depth: int
    configs: np.ndarray = field(repr=False)
    lookup: np.ndarray = field(repr=False)
    powers: np.ndarray = field(repr=False)

    @property
    def size(self) -> int:
        return int(self.configs.shape[0])

    def index(self, cars: np.ndarray) -> np.ndarray:
        """Config index of ``cars`` (shape (..., L), values 0..D) -> shape (...), int.

        Raises ``ValueError`` for an unreachable configuration (two nearest cars in one row)."""
        cars = np.asarray(cars)
        idx = self.lookup[cars.astype(np.int64) @ self.powers]
        if np.any(idx < 0):
            raise ValueError("unreachable car configuration: two lanes' nearest cars share a row")
        return idx

    @property
    def empty(self) -> int:
        """Index of the configuration with no cars."""
        return 0


@lru_cache(maxsize=16)
def car_space(lanes: int, depth: int) -> CarSpace:
    """Enumerate the partial injections of ``lanes`` lanes into rows ``1..depth``."""
    if lanes < 1 or depth < 1:
        raise ValueError("lanes and depth must be positive")
    rows = []
    for n_cars in range(min(lanes, depth) + 1):
        for lane_set in combinations(range(lanes), n_cars):
            for row_set in permutations(range(1, depth + 1), n_cars):
                c = np.zeros(lanes, dtype=np.int8)
                c[list(lane_set)] = row_set
                rows.append(c)
    powers = (depth + 1) ** np.arange(lanes, dtype=np.int64)
    configs = np.array(rows, dtype=np.int8).reshape(-1, lanes)
    codes = configs.astype(np.int64) @ powers
    order = np.argsort(codes)
    configs, codes = configs[order], codes[order]
    lookup = np.full((depth + 1) ** lanes, -1, dtype=np.int32)
    lookup[codes] = np.arange(len(codes), dtype=np.int32)
    for arr in (configs, lookup, powers):
        arr.setflags(write=False)
    return CarSpace(lanes, depth, configs, lookup, powers)


@dataclass(frozen=True, eq=False)
class Policy:
    """A stationary policy as a probability table.

    ``table`` has shape (C, L, R, 3): ``table[config, lane, row, action]``. On a road of ``N``
    rows the policy reads row ``road_row % R``: a basis policy has ``R = D`` (row within the
    region, the thesis's state), a road policy such as the composite has ``R = N`` (one table
    per region, stacked along the rows). Rows of the table sum to 1.

    The rows are normalised once, when the table is made; ``normalise=False`` keeps a table
    that already is a policy's (non-negative rows summing to 1 within 1e-12) to the bit, as
    :meth:`load` reads a saved one back and a renamed policy keeps its own (one more division
    could move a probability by an ulp).
    """

    table: np.ndarray = field(repr=False)
    name: str = "policy"
    meta: dict = field(default_factory=dict, repr=False)
    normalise: InitVar[bool] = True

    def __post_init__(self, normalise: bool = True):
        t = np.asarray(self.table, dtype=np.float64)
        if t.ndim != 4 or t.shape[-1] != N_ACTIONS:
            raise ValueError(f"policy table must have shape (C, L, R, 3), got {t.shape}")
        sums = t.sum(axis=-1)
        if np.any(t < -1e-12) or not np.allclose(sums, 1.0, atol=1e-8):
            raise ValueError("policy table rows must be probability distributions")
        if normalise or np.any(t < 0) or not np.all(np.abs(sums - 1.0) <= 1e-12):
            t = np.clip(t, 0.0, None)
            t = t / t.sum(axis=-1, keepdims=True)
        elif t is self.table and t.flags.writeable:
            t = t.copy()  # the caller's array stays the caller's
        t.setflags(write=False)
        object.__setattr__(self, "table", t)

    @property
    def lanes(self) -> int:
        return self.table.shape[1]

    @property
    def period(self) -> int:
        """R: the number of rows the table covers before it repeats."""
        return self.table.shape[2]

    def on_rows(self, rows: int) -> np.ndarray:
        """The table expanded to a road of ``rows`` rows: shape (C, L, rows, 3)."""
        if rows % self.period:
            raise ValueError(f"policy {self.name!r} covers {self.period} rows, which does not "
                             f"divide the road's {rows} rows")
        if rows == self.period:
            return self.table
        return np.take(self.table, np.arange(rows) % self.period, axis=2)

    def arrays(self, **extra) -> dict[str, np.ndarray]:
        """The arrays of the policy's ``.npz`` file, in the file's order: ``table`` (C, L, R,
        3), ``name`` (a 0-d string) and ``meta`` (0-d, the metadata and ``extra`` as JSON).
        :func:`lanegame.evaluation.files.write_policy` writes them; :meth:`load` reads them
        back."""
        import json

        meta = dict(self.meta)
        meta.update(extra)
        return {"table": self.table, "name": np.array(self.name),
                "meta": np.array(json.dumps(meta, default=str))}

    @classmethod
    def load(cls, path: str | Path) -> Policy:
        """Read a policy file (:meth:`arrays`, written by
        :func:`lanegame.evaluation.files.write_policy`), its table exactly as written
        (checked, not normalised again). A file that is not one (truncated, not an .npz
        archive, arrays missing) raises ``ValueError`` with a plain reason (never
        numpy's advice to allow pickles, which would run code from the file)."""
        import json
        import zipfile
        import zlib

        try:
            data = np.load(path, allow_pickle=False)
            if not isinstance(data, np.lib.npyio.NpzFile):  # a lone .npy array
                raise ValueError("a single .npy array, not an .npz archive of a policy")
            with data:
                files = list(data.files)
                if all(k in files for k in ("table", "name", "meta")):
                    return cls(data["table"], str(data["name"]), json.loads(str(data["meta"])),
                               normalise=False)  # the table as saved
        except (zipfile.BadZipFile, EOFError, zlib.error) as exc:
            raise ValueError(f"truncated or damaged .npz archive ({exc})") from None
        except KeyError as exc:  # numpy's words: "'x is not a file in the archive'"
            raise ValueError(f"{exc.args[0] if exc.args else exc}: not a lanegame policy "
                             f"file") from None
        except ValueError as exc:
            if "pickle" in str(exc):
                raise ValueError("not an .npz archive of arrays") from None
            raise ValueError(f"not a lanegame policy file ({exc})") from None
        missing = next(k for k in ("table", "name", "meta") if k not in files)
        held = ", ".join(repr(f) for f in files) or "none"
        raise ValueError(f"no {missing!r} array (the archive holds {held}): not a lanegame "
                         f"policy file")


def uniform_policy(lanes: int, rows: int, n_configs: int, name: str = "random") -> Policy:
    """The thesis's random baseline (4.3.2): each action with probability 1/3."""
    return Policy(np.full((n_configs, lanes, rows, N_ACTIONS), 1.0 / N_ACTIONS), name)


def mix_policies(policies, weights: np.ndarray, rows: int, name: str = "mixture") -> Policy:
    """Per-state mixture ``sum_i w(i) pi_i(a|s)`` (thesis Algorithm 3's composite).

    ``weights`` has shape (n_policies,) for one mixture over the whole road, or
    (n_regions, n_policies) for one mixture per region of ``rows // n_regions`` rows.
    """
    weights = np.asarray(weights, dtype=np.float64)
    tables = np.stack([p.on_rows(rows) for p in policies])  # (n, C, L, N, 3)
    if weights.ndim == 1:
        mixed = np.tensordot(weights, tables, axes=(0, 0))
    else:
        n_regions = weights.shape[0]
        per_row = np.repeat(weights, rows // n_regions, axis=0)  # (N, n)
        mixed = np.einsum("rn,nclra->clra", per_row, tables, optimize=True)
    return Policy(mixed, name)
