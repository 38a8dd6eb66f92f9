"""The size guard: what a road's exact model will cost, computed before anything is allocated.

With ``L`` lanes and region length ``D`` the reachable car configurations are the partial
injections of lanes into rows (thesis 4.2.1; docs/model.md section 1, "the exact model"):
``C = sum_k binom(L, k) D! / (D - k)!`` (1,546 for L = D = 5, 12,975,561 for L = 8, D = 10).
The peak of a process that builds and learns on it is

* :data:`BASE_BYTES` for the process itself before any model: the interpreter, numpy, scipy,
  numba's compiler and the compiled layer kernels (:mod:`lanegame.grid.kernels`);
* the code lookup table of the car space, ``(D + 1)^L`` int32 entries;
* the traffic matrix and its transpose (CSR, ``C (L + 1)`` non-zeros each, 12 bytes per
  non-zero), built from Python lists (about 110 bytes per non-zero while it is built);
* value, Q and policy arrays of ``C x L x N x 3`` float64 (``N`` the rows of the model: the
  region for a basis road, the whole road for a composition); the learners hold
  :data:`TABLES_HELD` of them at once.

The constants are measured peaks (``VmHWM``) of ``benchmarks/bench_sizes.py`` (a one-region
basis road built and learned with MWAL, one fresh process per size): on 6 x 6, 7 x 5, 7 x 6 and
8 x 5 the estimate is within 10% of the measured peak (docs/results.md, "Reachable sizes of
the exact model").

The build takes about :data:`SECONDS_PER_NONZERO` per non-zero of the traffic matrix (a
Python loop over configurations), measured on a 2-core machine (``benchmarks/bench_sizes.py``).
The default limit is :data:`MEMORY_SHARE` of the machine's memory (or of the process's
cgroup limit when it is lower).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from ..errors import UserError

#: bytes of the process before any model: the interpreter with numpy, scipy, numba (LLVM) and
#: the compiled kernels loaded; measured: a 5 x 5 basis road, whose tables hold about 10 MiB,
#: peaks at 200 MiB (bench_sizes.py, VmHWM)
BASE_BYTES = 190 * 2**20
#: float64 arrays of shape (C, L, N, 3) a learner holds at once (Q, policy, iterates, mixture,
#: occupancies); measured: 350-400 bytes per state above BASE_BYTES on 6 x 6, 7 x 5 and 7 x 6
#: (bench_sizes.py, VmHWM; 16 tables are 384 bytes per state)
TABLES_HELD = 16
#: bytes per traffic non-zero while the matrix is built (three Python lists)
BUILD_BYTES_PER_NONZERO = 110
#: seconds per traffic non-zero to build the model (2-core machine, shared)
SECONDS_PER_NONZERO = 1.7e-5
#: share of the machine's memory the default limit allows
MEMORY_SHARE = 0.5
N_ACTIONS = 3


def configurations(lanes: int, depth: int) -> int:
    """Reachable car configurations: partial injections of ``lanes`` lanes into ``depth``
    rows, ``sum_k binom(L, k) * D! / (D - k)!``."""
    return sum(math.comb(lanes, k) * math.perm(depth, k) for k in range(min(lanes, depth) + 1))


@dataclass(frozen=True)
class SizeEstimate:
    """The cost of one road's exact model. ``bytes`` is the estimated peak; ``seconds`` the
    estimated build time; ``states = configurations x lanes x rows``."""

    lanes: int
    region_length: int
    rows: int
    configurations: int
    states: int
    bytes: int
    seconds: float


def estimate(lanes: int, region_length: int, rows: int) -> SizeEstimate:
    """Memory and build time of the exact model of ``lanes`` x ``rows`` with regions of
    ``region_length`` rows (module docstring), from arithmetic alone."""
    C = configurations(lanes, region_length)
    nnz = C * (lanes + 1)
    lookup = 4 * (region_length + 1) ** lanes
    traffic = 2 * 12 * nnz + 4 * (C + 1) * 2
    tables = TABLES_HELD * C * lanes * rows * N_ACTIONS * 8
    peak = BASE_BYTES + lookup + traffic + max(BUILD_BYTES_PER_NONZERO * nnz, tables)
    return SizeEstimate(lanes, region_length, rows, C, C * lanes * rows, int(peak),
                        SECONDS_PER_NONZERO * nnz)


def machine_memory() -> int | None:
    """Physical memory in bytes, or the cgroup (v2 or v1) limit when lower; None if unknown."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        total = None
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit() and (total is None or int(text) < total):
            total = int(text)
    return total


def default_limit() -> int | None:
    """:data:`MEMORY_SHARE` of :func:`machine_memory` (None when that is unknown)."""
    total = machine_memory()
    return None if total is None else int(MEMORY_SHARE * total)


def human_bytes(n: float) -> str:
    """``1.5 GiB``, ``320 MiB``, ``12 KiB``."""
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}" if n < 10 * scale else f"{n / scale:,.0f} {unit}"
    return f"{int(n)} B"


def human_seconds(s: float) -> str:
    if s < 60:
        return f"{s:.1f} s"
    if s < 3600:
        return f"{s / 60:.0f} min"
    if s < 86400 * 2:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:,.0f} days"


#: a build estimated to take longer than this is announced on stderr before it starts
ANNOUNCE_SECONDS = 10.0


def memory_limit(limit: int | None) -> tuple[int | None, str]:
    """The limit in force (``limit``, else :func:`default_limit`) and how it was set, worded
    for an error (the setting ``max_memory`` in backquotes, which the command line words as
    its option)."""
    if limit is not None:
        return limit, "`max_memory`"
    return default_limit(), (f"half the machine's {human_bytes(machine_memory() or 0)}; "
                             f"`max_memory` to change")


def check_size(road, rows: int | None = None, limit: int | None = None,
               what: str = "its exact model", announce: bool = True) -> SizeEstimate:
    """Refuse ``road`` (a :class:`lanegame.road.Road`) before any allocation when its model
    would need more than ``limit`` bytes (default :func:`default_limit`). ``rows``: rows of
    the model (default the road's). Raises a one-line :class:`UserError` naming the road, the
    estimate, the limit (and its setting, ``max_memory``) and what to reduce; returns the
    estimate otherwise. ``announce``: a model that passes but takes more than
    :data:`ANNOUNCE_SECONDS` to build is named on stderr first, so that a long silence has an
    explanation."""
    est = estimate(road.lanes, road.region_length, road.rows if rows is None else rows)
    limit, source = memory_limit(limit)
    if limit is not None and est.bytes > limit:
        # a built-in road's source is "builtin:<name>": name it once
        where = (road.source if str(road.source) == f"builtin:{road.name}"
                 else f"{road.source}: {road.name}")
        raise UserError(
            f"{where}: {what} needs about {human_bytes(est.bytes)} "
            f"({est.configurations:,} car configurations x {road.lanes} lanes x {est.rows} rows "
            f"x 3 actions; build ~{human_seconds(est.seconds)}), over the limit of "
            f"{human_bytes(limit)} ({source}); reduce lanes or region_length")
    if announce and est.seconds > ANNOUNCE_SECONDS:
        import sys

        print(f"lanegame: {road.name}: building an exact model of {est.states:,} states "
              f"(~{human_bytes(est.bytes)}, ~{human_seconds(est.seconds)})", file=sys.stderr)
    return est
