"""The layer kernels compiled by numba (:mod:`lanegame.grid.kernels` says what each computes and
how the operators choose them; docs/model.md section 1.6).

Shapes: a layer ``x`` (C, L, Mx), action blocks ``p`` (3, C, L, Mp), an output (C, L, M);
``xidx`` and ``pidx`` (M,) int64 give the column of ``x`` and of ``p`` each output column reads
(a broadcast as an index). The ``*_same`` kernels take the common case of one trailing shape
for all three as (C, L M) arrays, without the indices (twice as fast: contiguous runs). A CSR
matrix enters as its ``indptr``, ``indices`` and ``data``. Every sum runs in the order of the
numpy reference (:mod:`lanegame.grid.operators`), and no kernel uses threads, so the results do
not depend on ``NUMBA_NUM_THREADS``.
"""

from __future__ import annotations

import numba
import numpy as np


def _jit(func):
    """``numba.njit`` with the compiled code cached on disk; without the cache when no cache
    directory is writable (numba then compiles once per process instead of once per machine)."""
    try:
        return numba.njit(cache=True, nogil=True)(func)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(nogil=True)(func)


@_jit
def move_kernel(x, p, xidx, pidx, out):  # pragma: no cover - compiled
    """``out[c, l]`` (C, L, M): the mass of ``x`` that ends the agent's step in lane l (the
    lane shifts clamped at the edges; the order of ``operators.move``'s sums)."""
    C, L, M = out.shape
    last = L - 1
    for c in range(C):
        for l in range(L):
            for m in range(M):
                q = pidx[m]
                k = xidx[m]
                v = x[c, l, k] * p[1, c, l, q]
                if l < last:
                    v += x[c, l + 1, k] * p[0, c, l + 1, q]
                if l == 0:
                    v += x[c, 0, k] * p[0, c, 0, q]
                if l > 0:
                    v += x[c, l - 1, k] * p[2, c, l - 1, q]
                if l == last:
                    v += x[c, last, k] * p[2, c, last, q]
                out[c, l, m] = v


@_jit
def _csr_row(indptr, indices, data, x, i, out):  # pragma: no cover - compiled
    """``out`` (K,) = row ``i`` of ``A @ x`` for a CSR matrix ``A`` and ``x`` (C, K): the terms
    in the order of the row's stored entries (scipy's order), shared by every kernel below that
    applies the traffic matrix."""
    K = out.shape[0]
    for k in range(K):
        out[k] = 0.0
    for jj in range(indptr[i], indptr[i + 1]):
        w = data[jj]
        j = indices[jj]
        for k in range(K):
            out[k] += w * x[j, k]


@_jit
def spmm_kernel(indptr, indices, data, x, out):  # pragma: no cover - compiled
    """``out = A @ x`` for a CSR matrix ``A`` (R, C) and ``x`` (C, K), ``out`` (R, K): the
    terms of each row in the order of its stored entries (scipy's order)."""
    for i in range(out.shape[0]):
        _csr_row(indptr, indices, data, x, i, out[i])


@_jit
def back_kernel(indptr, indices, data, x, p, xidx, pidx, out):  # pragma: no cover - compiled
    """``out[c, l] = sum_a p[a][c, l] sum_c' P[c, c'] x[c', next_lane(l, a)]`` (C, L, M) with
    ``P`` the CSR traffic matrix: each row's expected next values ``ev`` (L, Mx) first (one
    contiguous run of L Mx per stored entry), then the three actions (the order of
    ``operators.back``: stay, left, right)."""
    C, L, M = out.shape
    Mx = x.shape[2]
    K = L * Mx
    last = L - 1
    x2 = x.reshape(x.shape[0], K)
    ev = np.empty(K)
    for c in range(C):
        _csr_row(indptr, indices, data, x2, c, ev)
        for l in range(L):
            here = l * Mx
            left = (l - 1 if l > 0 else 0) * Mx
            right = (l + 1 if l < last else last) * Mx
            for m in range(M):
                q = pidx[m]
                k = xidx[m]
                out[c, l, m] = (p[1, c, l, q] * ev[here + k] + ev[left + k] * p[0, c, l, q]
                                + ev[right + k] * p[2, c, l, q])


@_jit
def move_same(x, p, M, out):  # pragma: no cover - compiled
    """:func:`move_kernel` when the layer and the blocks have the same trailing axes: ``x``
    (C, L M), ``p`` (3, C, L M), ``out`` (C, L M), lane l's columns ``l M .. l M + M - 1``;
    the lane shifts are then offsets of M in contiguous runs (numpy's order of sums)."""
    C, K = out.shape
    for c in range(C):
        for k in range(K):
            out[c, k] = x[c, k] * p[1, c, k]
        for k in range(K - M):
            out[c, k] += x[c, k + M] * p[0, c, k + M]
        for k in range(M):
            out[c, k] += x[c, k] * p[0, c, k]
        for k in range(M, K):
            out[c, k] += x[c, k - M] * p[2, c, k - M]
        for k in range(K - M, K):
            out[c, k] += x[c, k] * p[2, c, k]


@_jit
def back_same(indptr, indices, data, x, p, M, out):  # pragma: no cover - compiled
    """:func:`back_kernel` when the layer and the blocks have the same trailing axes (the
    layout of :func:`move_same`)."""
    C, K = out.shape
    ev = np.empty(K)
    for c in range(C):
        _csr_row(indptr, indices, data, x, c, ev)
        for k in range(K):
            out[c, k] = p[1, c, k] * ev[k]
        for k in range(M):
            out[c, k] += ev[k] * p[0, c, k]
        for k in range(M, K):
            out[c, k] += ev[k - M] * p[0, c, k]
        for k in range(K - M):
            out[c, k] += ev[k + M] * p[2, c, k]
        for k in range(K - M, K):
            out[c, k] += ev[k] * p[2, c, k]


@_jit
def shift_same(ev, p, M, out):  # pragma: no cover - compiled
    """The action part of :func:`back_same` on expected next values ``ev`` (C, L M) already
    computed (``P @ x`` by scipy, faster for short rows): ``out`` (C, L M)."""
    C, K = out.shape
    for c in range(C):
        for k in range(K):
            out[c, k] = p[1, c, k] * ev[c, k]
        for k in range(M):
            out[c, k] += ev[c, k] * p[0, c, k]
        for k in range(M, K):
            out[c, k] += ev[c, k - M] * p[0, c, k]
        for k in range(K - M):
            out[c, k] += ev[c, k + M] * p[2, c, k]
        for k in range(K - M, K):
            out[c, k] += ev[c, k] * p[2, c, k]


@_jit
def forward_same(indptr, indices, data, x, p, M, moved, out):  # pragma: no cover - compiled
    """:func:`forward_kernel` in the layout of :func:`move_same`."""
    move_same(x, p, M, moved)
    spmm_kernel(indptr, indices, data, moved, out)


@_jit
def forward_kernel(indptr, indices, data, x, p, xidx, pidx, moved, out):  # pragma: no cover
    """``out`` (C, L, M): ``x`` moved by the agent's step (:func:`move_kernel`, into the buffer
    ``moved`` (C, L, M)), then by traffic, ``out = P^T moved`` with ``P^T`` given in CSR."""
    move_kernel(x, p, xidx, pidx, moved)
    C, L, M = out.shape
    spmm_kernel(indptr, indices, data, moved.reshape(C, L * M), out.reshape(C, L * M))


@_jit
def tally_kernel(moved, collide, mass, coll):  # pragma: no cover - compiled
    """``mass[l] = sum_c moved[c, l]`` and ``coll[l] = sum_c moved[c, l] [collide[c, l]]``,
    each (L, M), summed over c in order."""
    C, L, M = moved.shape
    for l in range(L):
        for m in range(M):
            mass[l, m] = 0.0
            coll[l, m] = 0.0
    for c in range(C):
        for l in range(L):
            hit = collide[c, l]
            for m in range(M):
                v = moved[c, l, m]
                mass[l, m] += v
                if hit:
                    coll[l, m] += v
