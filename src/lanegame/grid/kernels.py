"""Compiled layer kernels: one layer step of the road model as loops over (configuration, lane,
column), compiled by numba (docs/model.md section 1.6; the operators of
:mod:`lanegame.grid.operators` call them).

The numpy formulation of a layer step (:mod:`lanegame.grid.operators`) is a handful of
whole-array operations on slices of a (C, L, ...) array; with L = 5 lanes and few trailing
columns the slices are short strided runs and numpy's per-operation overhead and temporaries
dominate. The kernels here do the same arithmetic in one pass each, in the same order (so the
two agree to the last bits, and to 1e-12 by test), without temporaries:

- ``move_kernel``    the agent's part of a step (``operators.move``);
- ``spmm_kernel``    a CSR matrix times a (C, K) layer (``operators.traffic_step``);
- ``back_kernel``    the backward step ``B X`` (``operators.back``), traffic and lane shifts
  fused row by row;
- ``forward_kernel`` the forward step ``F x`` (``operators.forward``);
- ``tally_kernel``   mass and collision mass by ending lane (``operators.tally``);
- ``move_same``, ``back_same``, ``forward_same``, ``shift_same``: the same when the layer and
  the action blocks have one trailing shape (the common case), without column indices.

Layout: a layer is passed as (C, L, M), its trailing axes flattened into M columns; the action
blocks as (3, C, L, Mp) with Mp their own trailing columns, and ``pidx`` (M,) the column of p
each output column reads (the broadcast of p's trailing axes against the layer's, as an index:
no copy of p). Where a configuration's row holds fewer than
:data:`lanegame.grid.operators.FUSED_COLUMNS` numbers, the traffic product stays scipy's CSR
product (faster on short rows) and only the lane shifts are compiled. The kernels are serial:
the same answer whatever ``NUMBA_NUM_THREADS`` is.

Which implementation the operators use is :func:`backend`: ``numba`` (the default) or
``numpy`` (the reference), set by the environment variable ``LANEGAME_KERNELS`` or by
:func:`use`. Compiled code is cached on disk (numba's ``cache=True``: beside
``_numba_kernels.py``, or in the user's cache directory when the package is read-only, or in
``NUMBA_CACHE_DIR``), so the compilation is paid once per machine, not per command
(docs/development.md, "Compiled kernels"). numba itself is imported only when a kernel is first
needed.
"""

from __future__ import annotations

import os
from types import ModuleType

from ..errors import UserError

#: the implementations :func:`use` accepts: the compiled kernels and the numpy reference
BACKENDS = ("numba", "numpy")
#: the environment variable that chooses the implementation (read once per process)
ENV = "LANEGAME_KERNELS"

_backend: str | None = None
_compiled: ModuleType | None = None


def use(name: str | None) -> None:
    """Choose the implementation of the layer operators for this process: ``"numba"`` or
    ``"numpy"``; ``None`` goes back to the environment's choice (:data:`ENV`)."""
    global _backend
    if name is not None and name not in BACKENDS:
        raise UserError(f"unknown layer kernels {name!r}; use one of {', '.join(BACKENDS)}")
    _backend = name


def backend() -> str:
    """The implementation in force: set by :func:`use`, else by :data:`ENV`, else numba."""
    global _backend
    if _backend is None:
        name = os.environ.get(ENV, "").strip().lower() or "numba"
        if name not in BACKENDS:
            raise UserError(f"environment variable {ENV}={os.environ[ENV]!r}: unknown layer "
                            f"kernels; use one of {', '.join(BACKENDS)}")
        _backend = name
    return _backend


def compiled() -> ModuleType | None:
    """The compiled kernels (:mod:`lanegame.grid._numba_kernels`, imported on first use), or
    None when the numpy reference is in force."""
    global _compiled
    if backend() == "numpy":
        return None
    if _compiled is None:
        from . import _numba_kernels

        _compiled = _numba_kernels
    return _compiled
