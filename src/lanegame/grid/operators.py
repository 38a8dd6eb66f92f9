"""The exact numerics of the road model, in one place (docs/model.md sections 1.6, 4.4, 5.3).

Every exact quantity lanegame computes on a road (values, discounted occupancies, long-run and
finite-drive rates, the composition's region values) is built from the operators here, for
one policy or for many at once (:class:`lanegame.grid.model.RoadModel`,
:mod:`lanegame.learning.region_values` and :mod:`lanegame.learning.composition` call them).

Layouts, with C car configurations, L lanes, N road rows and any trailing axes ``...`` (several
policies, regions or features side by side, one sparse product for all of them):

- a *layer* is one row's slice of a value array or distribution, shape (C, L, ...);
- a policy enters as *action blocks* (:func:`action_blocks`): ``p[a]`` (C, L, ...) is the
  probability of action ``a`` (0 left, 1 stay, 2 right) on one row, ``blocks[n]`` (3, C, L, ...)
  on road row ``n``;
- per-row inputs (rewards, blocks) are indexed row first, ``rewards[n]`` (C, L, ...).

The row advances deterministically, so the chain is a cycle of N layers. One layer step is one
sparse (C x C) traffic product and two clamped lane shifts (slice copies). Exact evaluation
solves the fixed point of the *lap* operator (drive once round the road) on the row-0 layer by
GMRES, whose spectrum is clustered because traffic forgets everything within D steps, and
fills in the other layers by one pass (docs/model.md section 1.6).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.sparse as sp

from ..road import off_paved
from . import kernels
from .space import COLLISION_VALUE, NO_COLLISION_VALUE, step_reward

__all__ = [
    "LayerModel", "Tally", "action_blocks", "back", "back_pass", "evaluate", "forward",
    "forward_pass", "lap_back", "lap_forward", "limit_blas_threads", "long_run_rates",
    "long_run_tally", "move", "back_numpy", "move_numpy", "tally_numpy", "traffic_step_numpy",
    "occupancy", "rates", "solve_lap", "stationary_layer0", "tally", "traffic_step",
]


class LayerModel(Protocol):
    """What the operators read of a road model (:class:`lanegame.grid.model.RoadModel`).

    traffic, traffic_T  (C, C) CSR ``P_traffic[c, c']`` and its transpose
    terrain             (N, L) terrain value of each cell
    collide             (C, L) bool: a car in row D of lane l
    start               (C, L, N) start distribution (row 0 only)
    gamma               discount
    shape               (C, L, N)
    """

    @property
    def traffic(self) -> sp.csr_matrix: ...
    @property
    def traffic_T(self) -> sp.csr_matrix: ...
    @property
    def terrain(self) -> np.ndarray: ...
    @property
    def collide(self) -> np.ndarray: ...
    @property
    def start(self) -> np.ndarray: ...
    @property
    def gamma(self) -> float: ...
    @property
    def shape(self) -> tuple[int, int, int]: ...


def action_blocks(pi: np.ndarray, row_axis: int) -> np.ndarray:
    """A policy array with its row axis ``row_axis`` and a trailing action axis, as one
    contiguous array (rows, 3, ...) (the remaining axes in order): the per-row, per-action
    blocks the layer operators read are then contiguous (strided reads of ``pi[:, :, n, a]``
    dominate the cost of a layer step otherwise). A table (C, L, N, 3) gives (N, 3, C, L)."""
    pi = np.moveaxis(pi, (row_axis, pi.ndim - 1), (0, 1))
    return np.ascontiguousarray(pi)


def limit_blas_threads(threads: int = 1):
    """Let BLAS use at most ``threads`` threads in this process and in the workers it forks
    afterwards (``threadpoolctl``). Returns a context manager: ``with limit_blas_threads():``
    restores the previous limits on exit; a plain call keeps them.

    The operators' BLAS calls are GMRES's dot products and updates on vectors of one layer
    (C x L x m, about 1e5 numbers): too short for threads to pay, while OpenBLAS's threads
    spin between calls and take the core a second worker of a process pool needs. Measured
    on a long-run solve of 11 policies on road6 (2 cores): 0.27 s of CPU with one thread
    against 0.69 s with two. A threaded dot sums in another order, so results move at the
    last bits (1e-15), not beyond the solvers' tolerances."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(threads, user_api="blas")


#: vectors of at least this many numbers are where OpenBLAS runs a dot product or an update
#: on several threads (its threshold for ``ddot`` and ``daxpy``); GMRES on such a layer runs
#: with one BLAS thread (:func:`_one_blas_thread`)
BLAS_THREADED_SIZE = 10_000


@functools.lru_cache(maxsize=1)
def _blas_controller():
    """threadpoolctl's controller of the loaded BLAS libraries, found once (finding them costs
    milliseconds; setting a limit with it a fraction of one)."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def _one_blas_thread(size: int):
    """A context in which BLAS runs one thread, for GMRES on vectors of ``size`` numbers (the
    solves of :func:`solve_lap` and :func:`stationary_layer0`); nothing below
    :data:`BLAS_THREADED_SIZE`, where BLAS runs one thread anyway. GMRES's dot products and
    updates on one layer are memory-bound: a second thread does not speed them up and, on a
    loaded machine, waits for the core (measured on a 6 x 6 basis road, 80,000 numbers per
    layer: a best response took 0.19-0.31 s of CPU with one thread, 0.46 s with two; on
    7 x 6, GMRES's own work and norms were half of its time with two). One thread also makes
    the sums' order, hence the last bits, independent of the machine's cores
    (:func:`limit_blas_threads` says the same of the process pools)."""
    import contextlib

    if size < BLAS_THREADED_SIZE:
        return contextlib.nullcontext()
    try:
        return _blas_controller().limit(limits=1, user_api="blas")
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        return contextlib.nullcontext()


# ---------------------------------------------------------------------------------------------
# One layer step

#: below this many numbers per configuration (L x the trailing columns) the traffic product is
#: scipy's CSR product (its fixed-length inner loop beats the compiled one on short rows; about
#: 1.5x at L = 5, one column), above it the compiled kernels fuse it with the lane shifts
#: (benchmarks/bench_kernels.py measures both)
FUSED_COLUMNS = 16


def back(model: LayerModel, X: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Policy-weighted expected next values, (C, L, ...):

        (B X)[c, l] = sum_a p[a][c, l] sum_c' P[c, c'] X[c', next_lane(l, a)]

    ``X`` (C, L, ...) values on the next layer, ``p`` action blocks (3, C, L, ...) (broadcast
    against X's trailing axes). Compiled (:mod:`lanegame.grid.kernels`) unless the numpy
    reference is chosen (:func:`back_numpy`)."""
    k = kernels.compiled()
    if k is None or not _compilable(model.traffic, X, p):
        return back_numpy(model, X, p)
    C, L = X.shape[:2]
    A = model.traffic
    if X.shape[2:] == p.shape[3:]:  # one trailing shape: the kernels without indices
        M = math.prod(X.shape[2:])
        out = np.empty(X.shape)
        if L * M < FUSED_COLUMNS:  # short rows: scipy's product, then the actions compiled
            EV = A @ X.reshape(C, -1)
            k.shift_same(EV, _blocks_flat(p), M, _flat(out))
        else:
            k.back_same(A.indptr, A.indices, A.data, _flat(X), _blocks_flat(p), M, _flat(out))
        return out
    tail = np.broadcast_shapes(X.shape[2:], p.shape[3:])
    out = np.empty((C, L) + tail)
    k.back_kernel(A.indptr, A.indices, A.data, _layer(X), _blocks(p),
                  _columns(X.shape[2:], tail), _columns(p.shape[3:], tail), _layer(out))
    return out


def move(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The agent's part of a step: the measure ``x`` (C, L, ...) after each state's action by
    ``p`` (3, C, L, ...), indexed by the (unchanged) configuration and the lane the step ends
    in, (C, L, ...). Collisions and the step's features are read off it (:func:`tally`).
    Compiled unless the numpy reference is chosen (:func:`move_numpy`)."""
    k = kernels.compiled()
    if k is None or not _compilable(None, x, p):
        return move_numpy(x, p)
    C, L = x.shape[:2]
    if x.shape[2:] == p.shape[3:]:
        out = np.empty(x.shape)
        k.move_same(_flat(x), _blocks_flat(p), math.prod(x.shape[2:]), _flat(out))
        return out
    tail = np.broadcast_shapes(x.shape[2:], p.shape[3:])
    out = np.empty((C, L) + tail)
    k.move_kernel(_layer(x), _blocks(p), _columns(x.shape[2:], tail),
                  _columns(p.shape[3:], tail), _layer(out))
    return out


def traffic_step(model: LayerModel, moved: np.ndarray) -> np.ndarray:
    """Traffic's part of a step: ``sum_c moved[c, l] P[c, c']``, (C, L, ...). scipy's sparse
    product for rows of fewer than :data:`FUSED_COLUMNS` numbers, else compiled."""
    k = kernels.compiled()
    if k is None or not _compilable(model.traffic_T, moved, None):
        return traffic_step_numpy(model, moved)
    if moved.size < FUSED_COLUMNS * moved.shape[0]:
        return (model.traffic_T @ moved.reshape(moved.shape[0], -1)).reshape(moved.shape)
    out = np.empty(moved.shape)
    A = model.traffic_T
    k.spmm_kernel(A.indptr, A.indices, A.data, _flat(moved), _flat(out))
    return out


def forward(model: LayerModel, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Transpose of :func:`back`: distributions ``x`` (C, L, ...) on one layer pushed one step
    (actions by ``p`` (3, C, L, ...), then traffic) onto the next, (C, L, ...)."""
    k = kernels.compiled()
    if k is None or not _compilable(model.traffic_T, x, p):
        return traffic_step_numpy(model, move_numpy(x, p))
    C, L = x.shape[:2]
    A = model.traffic_T
    if x.shape[2:] == p.shape[3:]:
        M = math.prod(x.shape[2:])
        moved = np.empty(x.shape)
        if L * M < FUSED_COLUMNS:  # short rows: the move compiled, then scipy's product
            k.move_same(_flat(x), _blocks_flat(p), M, _flat(moved))
            return (A @ moved.reshape(C, -1)).reshape(x.shape)
        out = np.empty(x.shape)
        k.forward_same(A.indptr, A.indices, A.data, _flat(x), _blocks_flat(p), M,
                       _flat(moved), _flat(out))
        return out
    tail = np.broadcast_shapes(x.shape[2:], p.shape[3:])
    moved = np.empty((C, L) + tail)
    out = np.empty_like(moved)
    k.forward_kernel(A.indptr, A.indices, A.data, _layer(x), _blocks(p),
                     _columns(x.shape[2:], tail), _columns(p.shape[3:], tail), _layer(moved),
                     _layer(out))
    return out


def tally(model: LayerModel, moved: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mass and collision mass by ending lane, each (L, ...), of a measure ``moved``
    (C, L, ...) from :func:`move` (a collision: a car in row D of the lane the step ends in).
    Compiled unless the numpy reference is chosen (:func:`tally_numpy`)."""
    k = kernels.compiled()
    if k is None or not _compilable(None, moved, None) or model.collide.shape != moved.shape[:2]:
        return tally_numpy(model, moved)
    mass = np.empty(moved.shape[1:])
    coll = np.empty_like(mass)
    k.tally_kernel(_layer(moved), np.ascontiguousarray(model.collide, dtype=np.bool_),
                   _flat(mass), _flat(coll))
    return mass, coll


# The numpy reference of each layer operator: whole-array operations, the definitions the
# kernels are tested against (tests/grid/test_kernels.py) and the implementation in force with
# LANEGAME_KERNELS=numpy.

def back_numpy(model: LayerModel, X: np.ndarray, p: np.ndarray) -> np.ndarray:
    """:func:`back` in numpy: one sparse product for all columns; the lane shifts are the
    clamped next-lane map (one lane left / right, staying at the edges) as slice copies."""
    C = X.shape[0]
    EV = (model.traffic @ X.reshape(C, -1)).reshape(X.shape)
    # out = p1 EV + p0 EV[:, next_lane[:, 0]] + p2 EV[:, next_lane[:, 2]], summed in this order
    out = p[1] * EV
    shift = np.empty_like(EV)
    shift[:, 1:] = EV[:, :-1]
    shift[:, 0] = EV[:, 0]
    shift *= p[0]
    out += shift
    shift[:, :-1] = EV[:, 1:]
    shift[:, -1] = EV[:, -1]
    shift *= p[2]
    out += shift
    return out


def move_numpy(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """:func:`move` in numpy (slices of the lane axis)."""
    moved = x * p[1]
    moved[:, :-1] += x[:, 1:] * p[0][:, 1:]
    moved[:, 0] += x[:, 0] * p[0][:, 0]
    moved[:, 1:] += x[:, :-1] * p[2][:, :-1]
    moved[:, -1] += x[:, -1] * p[2][:, -1]
    return moved


def traffic_step_numpy(model: LayerModel, moved: np.ndarray) -> np.ndarray:
    """:func:`traffic_step` by scipy's sparse product."""
    C = moved.shape[0]
    return (model.traffic_T @ moved.reshape(C, -1)).reshape(moved.shape)


def tally_numpy(model: LayerModel, moved: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`tally` in numpy (sums over the configuration axis)."""
    coll = model.collide.reshape(model.collide.shape + (1,) * (moved.ndim - 2))
    return moved.sum(axis=0), (moved * coll).sum(axis=0)


# Argument preparation for the kernels: float64 layers in C order with their trailing axes as
# one column axis, and the broadcast of the trailing axes as column indices.

def _compilable(matrix, x: np.ndarray, p: np.ndarray | None) -> bool:
    """Whether the kernels take these arguments: float64 arrays of at least two axes, blocks
    (3, C, L, ...) with x's first two axes and as many axes as x has after them (numpy's
    broadcast of ``p[a]`` against x is then the broadcast of the trailing axes), a float64 CSR
    matrix (C, C); anything else runs in numpy (which also raises the errors of mismatched
    shapes)."""
    if x.dtype != np.float64 or x.ndim < 2:
        return False
    if p is not None and (p.dtype != np.float64 or p.ndim != x.ndim + 1
                          or p.shape[:3] != (3,) + x.shape[:2]):
        return False
    return matrix is None or (getattr(matrix, "format", None) == "csr"
                              and matrix.shape == (x.shape[0], x.shape[0])
                              and matrix.dtype == np.float64)


def _layer(a: np.ndarray) -> np.ndarray:
    """``a`` (C, L, ...) as a C-ordered (C, L, M) array (a view when it already is one)."""
    a = np.ascontiguousarray(a)
    return a.reshape(a.shape[:2] + (math.prod(a.shape[2:]),))


def _blocks(p: np.ndarray) -> np.ndarray:
    """Action blocks (3, C, L, ...) as a C-ordered (3, C, L, Mp) array."""
    p = np.ascontiguousarray(p)
    return p.reshape(p.shape[:3] + (math.prod(p.shape[3:]),))


def _blocks_flat(p: np.ndarray) -> np.ndarray:
    """Action blocks (3, C, L, ...) as a C-ordered (3, C, L M) array."""
    p = np.ascontiguousarray(p)
    return p.reshape(p.shape[0], p.shape[1], math.prod(p.shape[2:]))


def _flat(a: np.ndarray) -> np.ndarray:
    """``a`` (C, ...) as a C-ordered (C, K) array."""
    a = np.ascontiguousarray(a)
    return a.reshape(a.shape[0], math.prod(a.shape[1:]))


@functools.lru_cache(maxsize=256)
def _columns(own: tuple[int, ...], tail: tuple[int, ...]) -> np.ndarray:
    """For each column of the trailing shape ``tail`` (flattened), the column of an operand
    whose trailing shape ``own`` broadcasts to it, (prod(tail),) int64, read-only (shared by
    the calls; always read-only, so that the kernels see one array type)."""
    index = np.arange(math.prod(own), dtype=np.int64).reshape(own)
    out = np.array(np.broadcast_to(index, tail), dtype=np.int64).reshape(-1)
    out.flags.writeable = False
    return out


# ---------------------------------------------------------------------------------------------
# Passes and laps


def back_pass(model: LayerModel, blocks: np.ndarray, rewards: np.ndarray,
              exit_values: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Backward pass over consecutive rows ``j = J-1 .. 0``:
    ``X_j = rewards[j] + gamma B_j X_{j+1}`` with ``X_J = exit_values``.

    ``blocks`` (J, 3, C, L, ...) the rows' action blocks, ``rewards`` (J, C, L, ...),
    ``exit_values`` (C, L, ...) the values after the last row (zero: a pass with the discount
    restarted at its first row). Returns ``X_0`` (C, L, ...); with ``out`` (J, C, L, ...),
    ``out[j] = X_j`` for every row."""
    X = exit_values
    for j in range(len(blocks) - 1, -1, -1):
        X = rewards[j] + model.gamma * back(model, X, blocks[j])
        if out is not None:
            out[j] = X
    return X


def forward_pass(model: LayerModel, blocks: np.ndarray, x: np.ndarray,
                 out: np.ndarray | None = None,
                 order: Sequence[int] | None = None) -> np.ndarray:
    """Discounted forward pass over the rows in ``order`` (default 0 .. len(blocks) - 1):
    ``x_{j+1} = gamma F_j x_j`` from ``x_0 = x`` (C, L, ...), with :func:`forward` by the
    action blocks ``blocks[n]`` (3, C, L, ...). With ``out`` (rows, C, L, ...),
    ``out[n] = x_j`` for the j-th row n of the order. Returns the distribution after the
    last row."""
    for n in range(len(blocks)) if order is None else order:
        if out is not None:
            out[n] = x
        x = model.gamma * forward(model, x, blocks[n])
    return x


def lap_back(model: LayerModel, blocks: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Values on row 0 from values ``v`` (C, L, ...) on row 0 one lap later, without rewards
    or discount: ``B_0 B_1 ... B_{N-1} v``."""
    for n in range(len(blocks) - 1, -1, -1):
        v = back(model, v, blocks[n])
    return v


def lap_forward(model: LayerModel, blocks: np.ndarray, x: np.ndarray,
                order: Sequence[int] | None = None) -> np.ndarray:
    """A distribution ``x`` (C, L, ...) pushed once round the road, over the rows in
    ``order`` (default 0 .. N-1)."""
    for n in range(len(blocks)) if order is None else order:
        x = forward(model, x, blocks[n])
    return x


def solve_lap(apply_lap: Callable[[np.ndarray], np.ndarray], rhs: np.ndarray, discount: float,
              tol: float, x0: np.ndarray | None = None) -> np.ndarray:
    """Solve ``x - discount Lap(x) = rhs`` for ``x`` of ``rhs``'s shape (a layer, (C, L, ...)).

    GMRES (restart 60, at most 50 restarts; one BLAS thread on a large layer:
    :func:`_one_blas_thread`) to relative residual ``tol``, warm-started from ``x0``. If it
    stalls, fixed-point iteration finishes from its iterate (a contraction by ``discount`` =
    gamma^N per lap) until the change is at most ``tol`` relative to the largest entry
    (docs/model.md section 1.6)."""
    from scipy.sparse.linalg import LinearOperator, gmres

    shape = rhs.shape
    n = rhs.size

    def matvec(v: np.ndarray) -> np.ndarray:
        v = v.reshape(shape)
        return (v - discount * apply_lap(v)).ravel()

    op = LinearOperator((n, n), matvec=matvec, dtype=np.float64)
    with _one_blas_thread(n):
        sol, info = gmres(op, rhs.ravel(), x0=None if x0 is None else x0.ravel(), rtol=tol,
                          atol=0.0, restart=60, maxiter=50)
    x = np.asarray(sol).reshape(shape)
    if info != 0:  # not converged: finish by fixed-point iteration
        for _ in range(100_000):
            new = rhs + discount * apply_lap(x)
            done = np.abs(new - x).max() <= tol * np.abs(new).max()
            x = new
            if done:
                break
    return x


# ---------------------------------------------------------------------------------------------
# Exact evaluation and occupancy


def evaluate(model: LayerModel, blocks: np.ndarray, rewards: np.ndarray, tol: float,
             V0: np.ndarray | None = None) -> np.ndarray:
    """Exact discounted values ``V = sum_t gamma^t P_pi^t r`` on the cyclic road.

    ``blocks`` (N, 3, C, L) the policy's action blocks, ``rewards`` (C, L, N, ...) its expected
    immediate rewards (or features: any trailing axes). The row-0 layer solves
    ``v0 = a + gamma^N Lap(v0)`` with ``a`` the rewards of one lap from zero terminal values
    (:func:`solve_lap`, warm-started from ``V0[:, :, 0]``); one backward pass fills in the
    other rows. Returns V with ``rewards``' shape."""
    N = model.shape[2]
    extra = rewards.ndim - 3
    p = blocks.reshape(blocks.shape + (1,) * extra)  # broadcast over the trailing axes
    r = np.moveaxis(rewards, 2, 0)  # (N, C, L, ...) view
    a = back_pass(model, p, r, np.zeros_like(r[0]))
    v0 = solve_lap(lambda v: lap_back(model, p, v), a, model.gamma ** N, tol,
                   None if V0 is None else V0[:, :, 0])
    V = np.empty_like(rewards)
    back_pass(model, p[1:], r[1:], v0, out=np.moveaxis(V, 2, 0)[1:])
    V[:, :, 0] = v0
    return V


def occupancy(model: LayerModel, blocks: np.ndarray, rho: np.ndarray, tol: float,
              x0: np.ndarray | None = None, start_row: int = 0) -> np.ndarray:
    """Discounted occupancy ``d(s) = sum_t gamma^t P(s_t = s)``, (C, L, N), of a drive that
    starts on row ``start_row`` with the distribution ``rho`` (C, L).

    The transposed problem of :func:`evaluate`: the start row's layer solves
    ``x = rho + gamma^N Lap(x)`` (:func:`solve_lap`, warm-started from ``x0``), pushed forward
    once round the road for the other rows. Sums to ``1 / (1 - gamma)`` for a distribution."""
    C, L, N = model.shape
    order = [(start_row + j) % N for j in range(N)]
    x = solve_lap(lambda v: lap_forward(model, blocks, v, order), rho, model.gamma ** N, tol,
                  x0)
    out = np.empty((N, C, L))
    forward_pass(model, blocks, x, out, order)
    return np.ascontiguousarray(out.transpose(1, 2, 0))


# ---------------------------------------------------------------------------------------------
# Long-run distribution and rates


def stationary_layer0(model: LayerModel, blocks: np.ndarray, tol: float, max_laps: int
                      ) -> np.ndarray:
    """Long-run distributions on row 0, (C, L, m), of the lap chains of ``m`` policies given as
    action blocks ``blocks`` (N, 3, C, L, m), each summing to 1: the fixed point
    ``x = Lap(x)`` reached from the model's start (docs/model.md section 1.6).

    Solved as ``(I - Lap) z = Lap(rho) - rho``, ``x = rho + z`` by GMRES (plain lap-by-lap
    iteration converges slowly when a policy rarely leaves a lane), then polished with the lazy
    chain ``x <- (x + Lap(x)) / 2`` until a lap changes no column by ``tol`` (L1) or
    ``max_laps`` laps: the lap chain can be periodic (a policy can cycle between lanes lap
    after lap) and plain laps would then stop at one phase; the lazy chain has the same
    stationary distribution and always converges (to the Cesaro limit from the start when
    several classes recur)."""
    from scipy.sparse.linalg import LinearOperator, gmres

    C, L, _N = model.shape
    m = blocks.shape[-1]
    rho = np.repeat(model.start[:, :, 0][:, :, None], m, axis=2)

    def lap(x: np.ndarray) -> np.ndarray:
        return lap_forward(model, blocks, x)

    def matvec(v: np.ndarray) -> np.ndarray:
        v = v.reshape(C, L, m)
        return (v - lap(v)).ravel()

    op = LinearOperator((C * L * m,) * 2, matvec=matvec, dtype=np.float64)
    with _one_blas_thread(C * L * m):
        z, _ = gmres(op, (lap(rho) - rho).ravel(), rtol=1e-12, atol=0.0, restart=80,
                     maxiter=10)
    x = np.clip(rho + np.asarray(z).reshape(C, L, m), 0.0, None)
    x /= x.sum(axis=(0, 1), keepdims=True)
    for _ in range(max_laps):
        y = 0.5 * (x + lap(x))
        done = np.abs(y - x).sum(axis=(0, 1)).max() < tol
        x = y
        if done:
            break
    return x


@dataclass(frozen=True)
class Tally:
    """The outcomes of a drive's steps by road row and ending lane (docs/model.md section 5).

    rows        (T,) the road row of each entry (a step takes place on that row)
    mass        (T, L, ...) probability mass of the steps that end in lane l
    collisions  (T, L, ...) the part of ``mass`` with a collision
    A step's features, off-paved event and reward depend only on its row, its ending lane and
    whether it collides, so every rate is a weighted sum of these (:func:`rates`)."""

    rows: np.ndarray
    mass: np.ndarray
    collisions: np.ndarray


def long_run_tally(model: LayerModel, blocks: np.ndarray, tol: float = 1e-9,
                   max_laps: int = 20_000) -> Tally:
    """The :class:`Tally` of an infinitely long drive from the start, per step (the masses sum
    to 1 per policy), for ``m`` policies with action blocks ``blocks`` (N, 3, C, L, m): the
    row-0 long-run distribution (:func:`stationary_layer0`) spread over the rows by one more
    lap, mass 1/N per row. ``mass`` and ``collisions`` have shape (N, L, m)."""
    N = model.shape[2]
    x = stationary_layer0(model, blocks, tol, max_laps)
    mass = np.empty((N,) + x.shape[1:])
    coll = np.empty_like(mass)
    for n in range(N):
        moved = move(x, blocks[n])
        mass[n], coll[n] = tally(model, moved)
        x = traffic_step(model, moved)
    return Tally(np.arange(N), mass / N, coll / N)


def rates(model: LayerModel, t: Tally, weights: np.ndarray | None = None
          ) -> dict[str, np.ndarray]:
    """Sums over a :class:`Tally`'s entries, each entry weighted by ``weights`` (T,) (default
    one): ``features`` (k, ...) with k = L + 1 (docs/model.md section 1.3), ``reward`` (...)
    (the features summed with equal weights: :func:`lanegame.grid.space.step_reward`),
    ``off_paved`` (...) (steps ending on a cell with :func:`lanegame.road.off_paved` terrain),
    ``collisions`` (...), and by ending lane ``lane_share``, ``lane_off_paved`` and
    ``lane_collisions`` (L, ...)."""
    extra = (1,) * (t.mass.ndim - 2)
    w = np.ones(len(t.rows)) if weights is None else np.asarray(weights, dtype=np.float64)
    mass = t.mass * w.reshape((-1, 1) + extra)
    coll = t.collisions * w.reshape((-1, 1) + extra)
    terrain = model.terrain[t.rows].reshape(mass.shape[:2] + extra)  # (T, L, 1...)
    off = off_paved(terrain)
    n_coll = coll.sum(axis=(0, 1))
    features = np.concatenate([(mass * terrain).sum(axis=0),
                               (COLLISION_VALUE * n_coll + NO_COLLISION_VALUE
                                * (mass.sum(axis=(0, 1)) - n_coll))[None]])
    reward = ((mass - coll) * step_reward(terrain, False)
              + coll * step_reward(terrain, True)).sum(axis=(0, 1))
    return {"features": features, "reward": reward, "off_paved": (mass * off).sum(axis=(0, 1)),
            "collisions": n_coll, "lane_share": mass.sum(axis=0),
            "lane_off_paved": (mass * off).sum(axis=0), "lane_collisions": coll.sum(axis=0)}


def long_run_rates(model: LayerModel, blocks: np.ndarray, tol: float = 1e-9,
                   max_laps: int = 20_000) -> dict[str, np.ndarray]:
    """Exact long-run per-step rates of ``m`` policies (docs/model.md section 5.3): what a
    drive of infinite length would measure. ``blocks`` (N, 3, C, L, m); returns the keys of
    :func:`rates`, each with a trailing axis m."""
    return rates(model, long_run_tally(model, blocks, tol, max_laps))

