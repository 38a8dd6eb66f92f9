"""The values Phase 2 takes in: a :class:`Basis` (Phase 1's primitives) and a
:class:`Calibration` (the grid's traffic measured on a simulator). Both are plain frozen data:
:func:`lanegame.pipeline.compose.run_composition`, :func:`lanegame.pipeline.evaluate.
evaluate_roads` and :func:`lanegame.pipeline.reproduce.reproduce` take them and read no file.

Where they come from is the evaluation layer's business: a basis run directory
(``lanegame basis``) is read by :func:`lanegame.evaluation.basis_runs.load_basis`, a
``calibration.json`` (``lanegame calibrate``) by :func:`lanegame.evaluation.basis_runs.
load_calibration`; a basis learned in this process becomes a :class:`Basis` by
:func:`lanegame.evaluation.basis_runs.basis_of` and a calibration computed here by
:meth:`lanegame.pipeline.calibrate.CalibrationResult.calibration`, with nothing written.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SettingError
from ..grid.space import Policy
from ..road import natural_key

__all__ = ["Basis", "Calibration", "basis_digest"]


def _table_digest(name: str, table: np.ndarray) -> bytes:
    """SHA-256 of one primitive: its name, its table's shape and its float64 bytes."""
    t = np.ascontiguousarray(table, dtype=np.float64)
    h = hashlib.sha256(name.encode() + b"\0" + repr(t.shape).encode() + b"\0")
    h.update(t.tobytes())
    return h.digest()


def basis_digest(names: Sequence[str], policies: Sequence[Policy]) -> str:
    """The SHA-256 that identifies a basis: of its primitives' names and tables, in order
    (not of the files' bytes, which carry the archive's timestamps): two bases with the same
    primitives have the same digest wherever they were learned or read from."""
    h = hashlib.sha256()
    for name, pol in zip(names, policies, strict=True):
        h.update(_table_digest(name, pol.table))
    return h.hexdigest()


@dataclass(frozen=True)
class Basis:
    """Phase 1's primitives, the input of Phase 2 (thesis 4.3-4.4).

    names       (n,) the primitives' names (their basis roads: R1, R2, ...), in the order
                the composition uses them (natural order unless a subset chose another)
    policies    (n,) each a :class:`lanegame.grid.Policy` over its basis road's region
                (C, L, D, 3), named as ``names``
    source      where the basis came from, for messages: its run directory, or ``""`` for
                one learned in memory
    provenance  how it was made (the basis run's settings: ``command``, ``config``; empty
                when not known)
    digest      SHA-256 of the primitives' names and tables (:func:`basis_digest`):
                computed, never given, so it always describes ``policies``
    """

    names: tuple[str, ...]
    policies: tuple[Policy, ...]
    source: str = ""
    provenance: Mapping[str, Any] = field(default_factory=dict)
    digest: str = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "policies", tuple(self.policies))
        if len(self.names) != len(self.policies):
            raise ValueError(f"{len(self.names)} names for {len(self.policies)} policies")
        if not self.names:
            raise SettingError("basis", "no primitives", self.source or None)
        object.__setattr__(self, "digest", basis_digest(self.names, self.policies))

    def __len__(self) -> int:
        return len(self.names)

    def subset(self, use: Sequence[str] | None) -> Basis:
        """The primitives named in ``use``, in that order (each once); the whole basis when
        ``use`` is None or empty. An unknown name is a :class:`SettingError` of ``use``."""
        if not use:
            return self
        missing = [u for u in use if u not in self.names]
        if missing:
            where = f"the basis in {self.source}" if self.source else "the basis"
            raise SettingError("use", f"unknown basis polic{'y' if len(missing) == 1 else 'ies'}"
                                      f" {', '.join(missing)} ({where} has "
                                      f"{', '.join(sorted(self.names, key=natural_key))})")
        index = {n: i for i, n in enumerate(self.names)}
        chosen = list(dict.fromkeys(use))
        return Basis(tuple(chosen), tuple(self.policies[index[n]] for n in chosen), self.source,
                     self.provenance)


@dataclass(frozen=True)
class Calibration:
    """The grid's traffic as a simulator's arrivals measured it (``lanegame calibrate``;
    :mod:`lanegame.pipeline.calibrate`): the thesis's process with these parameters.

    spawn_probability  p: each step a car appears in window row 1 with probability p
    lane_weights       (L,) the lane distribution of a new car (non-negative, not all zero;
                       the road normalises them)
    traffic            the simulator's traffic mode it was measured under (the ``traffic``
                       column of the calibrated grid's rows; ``thesis`` for older files)
    source             where it came from, for messages: its file, or ``""`` in memory
    """

    spawn_probability: float
    lane_weights: tuple[float, ...]
    traffic: str = "thesis"
    source: str = ""

    def __post_init__(self):
        object.__setattr__(self, "lane_weights", tuple(float(w) for w in self.lane_weights))
        if not 0 <= self.spawn_probability <= 1:
            raise ValueError(f"spawn_probability must be in [0, 1], got "
                             f"{self.spawn_probability}")
