"""Exact region assignment (beyond the thesis; docs/model.md section 4.8): one primitive per
road segment (a region, or a row), found by coordinate ascent on the exact long-run reward per
step. It starts from the best of a given assignment and every primitive on the whole road and
keeps only changes verified exactly, so the result is never worse on the grid than any
primitive or the start. The default search scores every single change at once
(:func:`screen_changes`) and verifies the best-scored ones, so its cost is linear in the road;
the plain sweep over every change is kept as the reference.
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
    sweeps        rounds of the search (``method="sweep"``: passes over the segments; the last
                  one changes nothing)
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
                      max_sweeps: int = 50, method: str = "screened",
                      verify: int | None = None) -> AssignmentResult:
    """Exact search for one primitive per segment that maximises the long-run reward per step
    (the features summed with equal weights, as the evaluation scores it; docs/model.md
    section 5), by coordinate ascent on the exact road model (docs/model.md section 4.8).

    ``basis``: primitives of period D; ``segment_rows`` rows per segment (default D: one
    primitive per region; 1: per row, finer than thesis Algorithm 3's regions, which cannot
    follow a band that moves every row); ``start`` (S,) a start assignment (e.g. the purified
    composition's). The search starts from the best of ``start`` and every primitive driven on
    the whole road and accepts a change only if the exact long-run reward
    (:func:`lanegame.grid.operators.long_run_rates`) of the changed composite exceeds the
    current one's by ``tol``, so the result is at least as good as each primitive alone and as
    ``start``, by construction. It ends when no change it tries helps.

    ``method``:

    - ``"screened"`` (default; cost linear in the road): each round scores every single-segment
      change at once from the current composite's long-run entry distributions and values
      (:func:`screen_changes`: one backward pass over the road for all segments and
      primitives), then evaluates exactly, in one batch, the joint change of the best-scored
      improving segments (all of them, the best half, quarter, ...) and the ``verify`` best
      single changes (default ``max(2 n, 16)``), and keeps the best that helps. It ends when
      none of them helps: a local optimum of the single changes the scores rank highest
      (every single change when ``S (n - 1) <= verify``). At most ``max_sweeps S`` rounds
      (a round keeps at least one change, a sweep at most ``S``).
    - ``"sweep"``: plain coordinate ascent, the reference: every segment in turn changed to
      the primitive that helps most, all ``n - 1`` candidates of a segment evaluated exactly
      in one batch, until a whole sweep changes nothing (``S (n - 1)`` exact evaluations per
      sweep: quadratic in the road). At most ``max_sweeps`` sweeps.
    """
    import time

    t0 = time.perf_counter()
    D, N = model.region_length, model.rows
    seg = D if segment_rows is None else int(segment_rows)
    if seg < 1 or N % seg:
        raise ValueError(f"segment_rows {seg} must divide the road's {N} rows")
    if method not in ("screened", "sweep"):
        raise ValueError(f"method must be 'screened' or 'sweep', got {method!r}")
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

    # the candidates' action blocks (N, 3, C, L, m) take N 3 C L 8 bytes per column: batches
    # of at most _BATCH_BYTES (a long-run solve costs about the same per column in any batch)
    per_column = blocks[0].size // D * N * 8
    by_row = np.ascontiguousarray(np.moveaxis(blocks, 0, -1))  # (D, 3, C, L, n)
    batch = max(1, _BATCH_BYTES // per_column)

    def rewards(assignments: list[np.ndarray]) -> np.ndarray:
        nonlocal evaluations
        out = []
        for lo in range(0, len(assignments), batch):
            part = assignments[lo:lo + batch]
            ra = np.stack([np.repeat(a, seg) for a in part], axis=-1)  # (N, m)
            pis = np.empty((N,) + blocks.shape[2:] + (len(part),))
            for k in range(N):  # a gather along the primitives' axis, written contiguously
                np.take(by_row[row_of[k]], ra[k], axis=-1, out=pis[k])
            evaluations += len(part)
            out.append(ops.long_run_rates(model, pis)["reward"])
        return np.concatenate(out)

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
    if method == "sweep":
        current, value, sweeps = _sweep(rewards, current, value, n, tol, max_sweeps)
    else:
        k = max(2 * n, 16) if verify is None else max(1, int(verify))
        current, value, sweeps = _screened(model, blocks, seg, rewards, current, value, tol,
                                           max_sweeps * S, k)
    return AssignmentResult(current, seg, value, start_label, start_value, evaluations, sweeps,
                            time.perf_counter() - t0)


def _sweep(rewards, current: np.ndarray, value: float, n: int, tol: float, max_sweeps: int
           ) -> tuple[np.ndarray, float, int]:
    """Plain coordinate ascent (``method="sweep"`` of :func:`assign_primitives`)."""
    S = current.shape[0]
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
    return current, value, sweeps


def _screened(model: RoadModel, blocks: np.ndarray, seg: int, rewards, current: np.ndarray,
              value: float, tol: float, max_rounds: int, verify: int
              ) -> tuple[np.ndarray, float, int]:
    """The screened search (``method="screened"`` of :func:`assign_primitives`); returns the
    assignment, its exact long-run reward and the number of rounds."""
    n = blocks.shape[0]
    rounds = 0
    while n > 1 and rounds < max_rounds:
        rounds += 1
        score = screen_changes(model, blocks, seg, current)  # (S, n)
        score[np.arange(len(current)), current] = -np.inf
        best_i = score.argmax(axis=1)
        best_s = score[np.arange(len(current)), best_i]
        order = np.argsort(-best_s, kind="stable")
        improving = [int(s) for s in order if best_s[s] > 0.0]
        joint: list[np.ndarray] = []
        # joint changes: the best-scored improving segments, all of them, then halves
        m = len(improving)
        while m >= 2:
            c = current.copy()
            c[improving[:m]] = best_i[improving[:m]]
            joint.append(c)
            m //= 2
        # the best-scored single changes (any primitive in any segment)
        singles: list[np.ndarray] = []
        for f in np.argsort(-score, axis=None, kind="stable")[:verify]:
            s_, i = np.unravel_index(int(f), score.shape)
            if np.isfinite(score[s_, i]):
                c = current.copy()
                c[s_] = i
                singles.append(c)
        # first the joint changes and the few best singles; the other singles only if none
        # of those helps (they certify the local optimum of the last round)
        found = False
        for cands in (joint + singles[:_FIRST], singles[_FIRST:]):
            if not cands:
                continue
            r = rewards(cands)
            j = int(np.argmax(r))
            if r[j] > value + tol:
                current, value, found = cands[j], float(r[j]), True
                break
        if not found:
            break
    return current, value, rounds


#: Single changes verified with the joint ones before the rest of a round's (:func:`_screened`).
_FIRST = 4


#: Largest candidate batch of one exact long-run solve, in bytes of action blocks.
_BATCH_BYTES = 256 * 2**20

#: Discount of the values the screen reads (:func:`screen_changes`): near one, so that value
#: differences approach the long-run criterion's (relative values), yet the lap solve stays
#: well conditioned (``gamma^N`` at most 0.96 on the thesis roads).
SCREEN_GAMMA = 0.999


def _row_rewards(model: RoadModel, p: np.ndarray, row: int) -> np.ndarray:
    """Expected summed reward (C, L, ...) of one step on road row ``row`` with action blocks
    ``p`` (3, C, L, ...): the terrain value of the lane the step ends in plus its collision
    value (:func:`lanegame.grid.space.step_reward`)."""
    from ..grid.space import collision_value

    cv = collision_value(model.collide)  # (C, L)
    extra = (1,) * (p.ndim - 3)
    out = np.zeros(np.broadcast_shapes(p.shape[1:], cv.shape + extra))
    for a in range(3):
        nl = model.next_lane[:, a]  # (L,)
        term = model.terrain[row, nl][None, :] + cv[:, nl]  # (C, L)
        out += p[a] * term.reshape(term.shape + extra)
    return out


def screen_changes(model: RoadModel, blocks: np.ndarray, seg: int, assignment: np.ndarray,
                   gamma: float = SCREEN_GAMMA, tol: float = 1e-10) -> np.ndarray:
    """Scores of every single-segment change of an assignment, (S, n), in long-run reward per
    step (docs/model.md section 4.8): ``score[s, i]`` estimates the change of the long-run
    reward when segment ``s`` drives primitive ``i``.

    ``blocks`` (n, D, 3, C, L) the primitives' action blocks, ``seg`` rows per segment,
    ``assignment`` (S,) the current primitive of each segment. With ``x_s`` the current
    composite's long-run distribution at the segment's first row (a probability), ``V`` its
    values at discount ``gamma`` and ``Q_{s,i}`` the value of driving the segment with
    ``pi_i`` and then the composite from the segment's exit values (one backward pass over
    the segment's rows, all segments and primitives at once),

        score[s, i] = x_s . (Q_{s,i} - V_s) / N.

    As ``gamma -> 1`` this is the performance-difference identity of the long-run reward
    with the changed policy's entry distribution replaced by the current one; the change of
    the entry distribution (the switch's effect carried once round the road) is what it
    leaves out, so the search verifies every change it keeps exactly. Cost: one long-run
    distribution, one evaluation and one backward pass over the road, with n columns."""
    import dataclasses

    n, D = blocks.shape[0], blocks.shape[1]
    C, L, N = model.shape
    S = N // seg
    ra = np.repeat(np.asarray(assignment, dtype=np.int64), seg)
    row_of = np.arange(N) % D
    pis = np.ascontiguousarray(blocks[ra, row_of])  # (N, 3, C, L)
    rew = np.stack([_row_rewards(model, pis[k], k) for k in range(N)], axis=-1)  # (C, L, N)
    ms = dataclasses.replace(model, gamma=gamma)
    V = ops.evaluate(ms, pis, rew, tol)  # (C, L, N)
    x = ops.stationary_layer0(model, pis[..., None], tol, 20_000)[..., 0]
    entries = np.empty((C, L, S))
    for k in range(N):
        if k % seg == 0:
            entries[:, :, k // seg] = x
        x = ops.forward(model, x, pis[k])
    score = np.empty((S, n))
    # segments whose rows meet the same rows of the period-D primitives share their blocks
    # (broadcast over the segments); at most 64 columns per backward pass
    chunk = max(1, 64 // n)
    first = np.arange(S) * seg
    for phase in np.unique(first % D):
        group = np.flatnonzero(first % D == phase)
        rows_p = (phase + np.arange(seg)) % D
        p = blocks[:, rows_p]  # (n, seg, 3, C, L)
        p = np.ascontiguousarray(np.moveaxis(p, 0, -1))[:, :, :, :, None, :]  # (seg,3,C,L,1,n)
        for lo in range(0, len(group), chunk):
            ss = group[lo:lo + chunk]
            rows = first[ss][None, :] + np.arange(seg)[:, None]  # (seg, m)
            r = np.stack([np.stack([_row_rewards(model, p[j, :, :, :, 0], int(rows[j, q]))
                                    for q in range(len(ss))], axis=2)
                          for j in range(seg)])  # (seg, C, L, m, n)
            exit_rows = (first[ss] + seg) % N
            X = np.repeat(V[:, :, exit_rows][:, :, :, None], n, axis=3)  # (C, L, m, n)
            Q = ops.back_pass(ms, p, r, X)
            adv = Q - V[:, :, first[ss]][:, :, :, None]
            score[ss] = np.einsum("clm,clmi->mi", entries[:, :, ss], adv) / N
    return score
