"""The exact front of a grid road: the least long-run off-paved rate at each collision rate
(docs/model.md section 5.7). Computes, writes nothing; ``lanegame evaluate`` writes it as
``front.csv`` (:func:`lanegame.evaluation.runs.write_evaluation`).

Every policy's long-run rates ``(off-paved, collisions)`` per step lie in one convex polygon
(the projection of the road's occupancy polytope). Its lower-left boundary, the *front*, is
what no policy can beat in both criteria at once. Its vertices (the corners) are deterministic
optimal policies of ``off + w * collisions`` for some ``w > 0``. The sweep plans with
``reward = terrain + w * no_collision`` on the road's exact model, with the terrain made
two-valued (+0.5 paved, -1 off-paved). Each step's reward is then ``1 - 1.5 (off + w
collision)``, so the planner minimises exactly ``off + w * collisions``. The sweep's weights
(:data:`WEIGHTS`) give the first corners; between two adjacent corners the segment's own
slope is planned again (dichotomic refinement), until no planned point lies below a segment.
Between corners the front is the segment itself, reached by mixing the two corners'
occupancy measures. :func:`constrained_lp` solves the constrained MDP's linear program over
occupancy measures (HiGHS) on small roads; the tests check the front against it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..grid.model import RoadModel
from ..grid.space import N_ACTIONS
from ..road import off_paved

__all__ = ["FRONT_COLUMNS", "WEIGHTS", "Front", "constrained_lp", "exact_front",
           "excess_from_corners", "front_excess"]

#: The collision weights of the sweep: very small (off-paved first, then collisions),
#: the thesis's 1, and very large (collisions first).
WEIGHTS = (1e-3, 0.25, 1.0, 4.0, 16.0, 1e3)

#: front.csv: one row per corner, in order of rising collision rate (falling off-paved rate).
FRONT_COLUMNS = ("road", "corner", "weight", "off_paved_rate", "collision_rate", "source",
                 "bound", "plans", "seconds")


@dataclass(frozen=True)
class Front:
    """The front of one road: ``corners`` (m, 2) of (off-paved rate, collision rate) per
    step, collision rate rising and off-paved rate falling (the vertices of the lower-left
    boundary); ``weights`` (m,) the collision weight whose plan gave each corner; ``plans``
    the policies planned (the sweep and the refinement); ``bound`` the certified bound of the
    true front's distance below the corners' segments (off-paved rate per step;
    :func:`exact_front`); ``seconds`` its wall time."""

    road: str
    corners: np.ndarray
    weights: np.ndarray
    sources: tuple[str, ...]
    plans: int
    bound: float
    seconds: float

    def off_paved_at(self, collisions) -> np.ndarray:
        """The front's least off-paved rate at collision rate(s) ``collisions``: linear
        between corners; beyond the last corner (more collisions than the least-off-paved
        corner) the last corner's rate; below the first corner's collision rate +inf (no
        policy collides less)."""
        c = np.asarray(collisions, dtype=float)
        cc, oo = self.corners[:, 1], self.corners[:, 0]
        out = np.interp(c, cc, oo)
        return np.where(c < cc[0] - 1e-12, np.inf, out)

    def table(self) -> pd.DataFrame:
        """The rows of front.csv (:data:`FRONT_COLUMNS`)."""
        return pd.DataFrame([{"road": self.road, "corner": i, "weight": float(w),
                              "off_paved_rate": float(o), "collision_rate": float(c),
                              "source": s, "bound": self.bound, "plans": self.plans,
                              "seconds": self.seconds}
                             for i, ((o, c), w, s) in enumerate(zip(
                                 self.corners, self.weights, self.sources, strict=True))],
                            columns=list(FRONT_COLUMNS))


def _two_valued(model: RoadModel) -> RoadModel:
    """The road's model with its terrain made two-valued (+0.5 paved, -1 off-paved): the same
    dynamics and the same events, so the same rates; its equal-weights reward is affine in
    the off-paved rate."""
    terrain = np.where(off_paved(model.terrain), -1.0, 0.5)
    return RoadModel(terrain, model.region_length, model.spawn_probability,
                     model.lane_weights, model.gamma, model.name)


def _lower_hull(points: np.ndarray) -> np.ndarray:
    """The lower-left convex front of ``points`` (m, 2) of (off, coll): the vertices of the
    lower convex hull in the (collisions, off) plane between the least-collision point (the
    least off-paved rate among those) and the least-off-paved point, collisions rising."""
    p = np.asarray(points, dtype=float)
    # sort by collisions, then off-paved
    p = p[np.lexsort((p[:, 0], p[:, 1]))]
    hull: list[np.ndarray] = []
    for q in p:
        # keep only points that lower the off-paved rate as collisions rise (the same point
        # planned twice differs by rounding only)
        if hull and q[0] >= hull[-1][0] - 1e-10:
            continue
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            # b on or above the segment a-q (no left turn a, b, q in the (collisions,
            # off) plane): not a vertex
            cross = (b[1] - a[1]) * (q[0] - a[0]) - (b[0] - a[0]) * (q[1] - a[1])
            if cross <= 1e-15:
                hull.pop()
            else:
                break
        hull.append(q)
    return np.array(hull)


def exact_front(model: RoadModel, weights=WEIGHTS, tol: float = 1e-4, max_plans: int = 40
                ) -> Front:
    """The front of ``model``'s road (module docstring; docs/model.md section 5.7): plan the
    optimal deterministic policy of ``terrain + w * no_collision`` (two-valued terrain) for
    each ``w`` of ``weights`` (:func:`lanegame.learning.planning.best_response`, warm-started
    from the plan of the nearest weight), take the exact long-run rates of each plan and keep
    their lower-left convex front. Then each segment between adjacent corners is planned at
    its own slope ``s``: the plan's point ``p`` minimises ``off + s * collisions``, so the
    true front between the two corners lies on or above the line of slope ``s`` through
    ``p``, and no further below the segment than ``depth`` (the segment's ``off + s *
    collisions`` minus ``p``'s). A segment whose ``depth`` exceeds ``tol`` is split at ``p``
    and both halves examined; the others are kept, their ``depth`` the certified bound
    (``Front.bound``: the largest, in off-paved rate per step). At most ``max_plans``
    plans."""
    from ..learning.composition import long_run_many
    from ..learning.planning import best_response, deterministic_table

    started = time.time()
    m2 = _two_valued(model)
    L = m2.lanes
    found: dict[float, np.ndarray] = {}
    source: dict[float, str] = {}
    actions: dict[float, np.ndarray] = {}

    def plan(w: float, how: str) -> np.ndarray:
        fw = np.ones(L + 1)
        fw[L] = w
        near = min(actions, key=lambda v: abs(np.log(v / w))) if actions else None
        br = best_response(m2, fw, start=None if near is None else actions[near])
        actions[w] = br.actions
        lr = long_run_many(m2, deterministic_table(br.actions)[None], tol=1e-12,
                           max_laps=100_000)
        found[w] = np.array([float(lr["off_paved"][0]), float(lr["collisions"][0])])
        source[w] = how
        return found[w]

    for w in sorted(weights):
        plan(float(w), "sweep")
    hull = _lower_hull(np.array(list(found.values())))
    todo = list(zip(hull[:-1], hull[1:], strict=False))
    bound = 0.0
    while todo:
        a, b = todo.pop()
        slope = float((a[0] - b[0]) / (b[1] - a[1]))  # off-paved given up per collision saved
        if slope in found or len(found) >= max_plans:
            # planned already (its point is in the hull) or out of plans: the depth unknown
            # here is at most the segment's own drop
            bound = max(bound, 0.0 if slope in found else float(a[0] - b[0]))
            continue
        p = plan(slope, "refined")
        depth = float((a[0] + slope * a[1]) - (p[0] + slope * p[1]))
        if depth > tol:
            todo += [(a, p), (p, b)]
        else:
            bound = max(bound, depth, 0.0)
    hull = _lower_hull(np.array(list(found.values())))
    # each corner's weight: the plan that found it (the smallest weight, when several did)
    wts, srcs = [], []
    for q in hull:
        ws = [w for w, p in found.items() if np.allclose(p, q, atol=1e-12, rtol=0)]
        wts.append(min(ws) if ws else float("nan"))
        srcs.append(source[min(ws)] if ws else "")
    return Front(model.name, hull, np.array(wts), tuple(srcs), len(found), bound,
                 time.time() - started)


def front_excess(front: Front, off: float, coll: float) -> float:
    """A policy's distance from the front: its off-paved rate minus the front's least
    off-paved rate at the policy's own collision rate (>= 0 up to rounding for every policy;
    NaN when the policy collides less than any corner, which no policy can)."""
    best = float(front.off_paved_at(coll))
    return float(off) - best if np.isfinite(best) else float("nan")


def excess_from_corners(corners: pd.DataFrame, off: float, coll: float) -> float:
    """:func:`front_excess` from front.csv's rows of one road (``off_paved_rate``,
    ``collision_rate`` per corner, collisions rising)."""
    c = corners.sort_values("collision_rate")
    front = Front(str(c["road"].iloc[0]), c[["off_paved_rate", "collision_rate"]].to_numpy(
        dtype=float), c["weight"].to_numpy(dtype=float), tuple(c["source"].astype(str)),
        0, 0.0, 0.0)
    return front_excess(front, off, coll)


def constrained_lp(model: RoadModel, budget: float) -> dict:
    """The constrained MDP's linear program over stationary state-action measures
    ``x(c, l, n, a)`` (docs/model.md section 5.7): minimise the long-run off-paved rate
    subject to a long-run collision rate <= ``budget`` per step, flow balance ``sum_a x(s', a)
    = sum_{s, a} P(s' | s, a) x(s, a)`` and ``sum x = 1``; solved with HiGHS
    (:func:`scipy.optimize.linprog`), the constraint matrix sparse. Size: ``3 C L N``
    variables; meant for small roads (the tests), the front itself needs no LP. Returns
    ``off_paved``, ``collisions`` and ``x`` (C, L, N, 3), or raises ``ValueError`` when the
    budget is infeasible."""
    import scipy.sparse as sp
    from scipy.optimize import linprog

    C, L, N = model.shape
    A = N_ACTIONS
    nl = model.next_lane  # (L, 3)
    # per (l, n, a): the cell's events, and the map to the next (lane, row)
    lna = np.arange(L * N * A)
    l_of, n_of, a_of = np.unravel_index(lna, (L, N, A))
    new_lane = nl[l_of, a_of]
    to = np.ravel_multi_index((new_lane, (n_of + 1) % N), (L, N))
    M = sp.csr_matrix((np.ones(lna.size), (to, lna)), shape=(L * N, L * N * A))
    S = sp.csr_matrix((np.ones(lna.size), (np.ravel_multi_index((l_of, n_of), (L, N)), lna)),
                      shape=(L * N, L * N * A))
    P = sp.csr_matrix(model.traffic)
    # x ordered (c, l, n, a); inflow to (c', l', n') = sum_c P[c, c'] (M x_c)
    flow = sp.kron(sp.identity(C, format="csr"), S) - sp.kron(P.T, M)
    A_eq = sp.vstack([flow, sp.csr_matrix(np.ones((1, C * L * N * A)))]).tocsr()
    b_eq = np.zeros(A_eq.shape[0])
    b_eq[-1] = 1.0
    off = off_paved(model.terrain[n_of, new_lane]).astype(float)  # (L N A,)
    coll = np.asarray(model.collide, dtype=float)[:, new_lane]  # (C, L N A)
    cost = np.tile(off, C)
    res = linprog(cost, A_ub=coll.reshape(1, -1), b_ub=[float(budget)],
                  A_eq=A_eq, b_eq=b_eq, bounds=(0, None),  # type: ignore[call-overload]
                  method="highs")
    if res.status != 0:
        raise ValueError(f"collision budget {budget:g}: {res.message}")
    x = res.x.reshape(C, L, N, A)
    return {"off_paved": float(cost @ res.x), "collisions": float(coll.ravel() @ res.x),
            "x": x}
