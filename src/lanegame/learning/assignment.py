"""Exact region assignment (beyond the thesis; docs/model.md section 4.8): one primitive per
road segment (a region, or a row), found by coordinate ascent on the exact long-run reward per
step. It starts from the best of a given assignment and every primitive on the whole road, so
the result is never worse on the grid than any primitive or the start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..grid import operators as ops
from ..grid.model import RoadModel
from ..grid.operators import action_blocks
from ..grid.space import Policy

__all__ = ["AssignmentResult", "assign_primitives", "assigned_policy"]


@dataclass
class AssignmentResult:
    """Output of :func:`assign_primitives`.

    assignment    (S,) the primitive driven in each segment (index into the basis)
    segment_rows  rows per segment: D (one primitive per region) or 1 (per row)
    reward        exact long-run reward per step of the assigned composite
    start         where the search started: "given" or a primitive's index as "all:<i>"
    start_reward  the exact long-run reward per step of that start
    evaluations   exact long-run evaluations (one per candidate composite)
    sweeps        passes over the segments (the last one changes nothing)
    seconds       wall time
    """

    assignment: np.ndarray
    segment_rows: int
    reward: float
    start: str
    start_reward: float
    evaluations: int
    sweeps: int
    seconds: float

    def row_assignment(self, rows: int) -> np.ndarray:
        """(rows,) the primitive driven in each road row."""
        return np.repeat(self.assignment, self.segment_rows)[:rows]

    def policy(self, basis: list[Policy], rows: int, name: str = "composite-assigned"
               ) -> Policy:
        """The composite (C, L, rows, 3): row n drives primitive ``row_assignment[n]``'s table
        at its row ``n mod D``."""
        return assigned_policy(basis, self.row_assignment(rows), name)


def assigned_policy(basis: list[Policy], row_assignment: np.ndarray,
                    name: str = "composite-assigned") -> Policy:
    """A road policy (C, L, N, 3) that drives primitive ``row_assignment[n]`` in row ``n``
    (its own row ``n mod D``); ``row_assignment`` (N,) indices into ``basis``."""
    ra = np.asarray(row_assignment, dtype=np.int64)
    N = ra.shape[0]
    tables = [p.on_rows(N) for p in basis]
    out = np.empty_like(tables[0])
    for n, i in enumerate(ra):
        out[:, :, n] = tables[i][:, :, n]
    return Policy(out, name, {"row_assignment": ra.tolist()})


def assign_primitives(model: RoadModel, basis: list[Policy], segment_rows: int | None = None,
                      start: np.ndarray | None = None, tol: float = 1e-9,
                      max_sweeps: int = 50) -> AssignmentResult:
    """Exact search for one primitive per segment that maximises the long-run reward per step
    (the features summed with equal weights, as the evaluation scores it; docs/model.md
    section 5), by coordinate ascent on the exact road model.

    ``basis``: primitives of period D; ``segment_rows`` rows per segment (default D: one
    primitive per region; 1: per row, finer than thesis Algorithm 3's regions, which cannot
    follow a band that moves every row); ``start`` (S,) a start assignment (e.g. the purified
    composition's). The search starts from the best of ``start`` and every primitive driven on
    the whole road, then changes one segment at a time to the primitive that helps most, each
    candidate evaluated exactly (:func:`lanegame.grid.operators.long_run_rates`, all candidates
    of a segment in one batch), until a whole sweep changes nothing. The result is at least as
    good as each primitive alone and as ``start``, by construction."""
    import time

    t0 = time.perf_counter()
    D, N = model.region_length, model.rows
    seg = D if segment_rows is None else int(segment_rows)
    if seg < 1 or N % seg:
        raise ValueError(f"segment_rows {seg} must divide the road's {N} rows")
    n = len(basis)
    if n < 1:
        raise ValueError("the basis is empty")
    for p in basis:
        if p.period != D:
            raise ValueError(f"primitive {p.name!r} has period {p.period}, expected {D}")
    S = N // seg
    # each primitive's action blocks (D, 3, C, L): candidate composites are assembled from them
    blocks = np.stack([action_blocks(p.table, 2) for p in basis])  # (n, D, 3, C, L)
    row_of = np.arange(N) % D
    evaluations = 0

    def rewards(assignments: list[np.ndarray]) -> np.ndarray:
        nonlocal evaluations
        ra = np.stack([np.repeat(a, seg) for a in assignments], axis=-1)  # (N, m)
        pis = blocks[ra, row_of[:, None]]  # (N, m, 3, C, L)
        pis = np.ascontiguousarray(np.moveaxis(pis, 1, -1))  # (N, 3, C, L, m)
        evaluations += ra.shape[1]
        return ops.long_run_rates(model, pis)["reward"]

    starts = [np.full(S, i, dtype=np.int64) for i in range(n)]
    labels = [f"all:{i}" for i in range(n)]
    if start is not None:
        st = np.asarray(start, dtype=np.int64)
        if st.shape != (S,) or st.min() < 0 or st.max() >= n:
            raise ValueError(f"start must be {S} indices into the basis, got {st.tolist()}")
        starts.append(st)
        labels.append("given")
    r0 = rewards(starts)
    best = int(np.argmax(r0))
    current, value = starts[best].copy(), float(r0[best])
    start_label, start_value = labels[best], value
    sweeps = 0
    changed = n > 1
    while changed and sweeps < max_sweeps:
        sweeps += 1
        changed = False
        for s_ in range(S):
            others = [i for i in range(n) if i != current[s_]]
            cands = []
            for i in others:
                c = current.copy()
                c[s_] = i
                cands.append(c)
            r = rewards(cands)
            j = int(np.argmax(r))
            if r[j] > value + tol:
                current, value, changed = cands[j], float(r[j]), True
    return AssignmentResult(current, seg, value, start_label, start_value, evaluations, sweeps,
                            time.perf_counter() - t0)
