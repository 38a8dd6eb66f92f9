"""The layer operators (``move``, ``back``, ``forward``, ``tally`` of
:mod:`lanegame.grid.operators`) per implementation and layer shape, and what the compiled
kernels' first and later use cost a command.

Implementations, on the same inputs in the same process (docs/development.md, "Compiled
kernels"):

- ``numpy``  the reference (``LANEGAME_KERNELS=numpy``): whole-array operations;
- ``numba``  the compiled kernels of :mod:`lanegame.grid.kernels` (the default);
- ``scipy``  a ``scipy.sparse`` formulation: the lane shifts of a step as a sparse matrix built
  from the action blocks (3 entries per state and column), applied with scipy's CSR product,
  traffic as today's CSR product. Timed twice: applying a prebuilt matrix (what a lap repeated
  by GMRES could reuse) and building it as well;
- ``pythran`` (``--pythran``, when pythran and a C++ compiler are installed) the numba
  kernels' own Python source compiled ahead of time by pythran into a temporary folder.

Shapes: a layer (C, L, ...) of a basis road of ``L`` lanes and regions of ``D`` rows (C car
configurations), with the trailing axes the pipeline gives it: one policy, 13 policies side
by side (the basis's GMRES), 6 features under one policy, road11's 9 regions x 8 primitives
(the composition's region values), 45 rows of one policy. Each figure is the best of
``--repeats`` timings of a loop of calls, in CPU time of the calling thread (one BLAS thread;
the kernels are serial), so that a loaded machine's preemptions do not count.

``compile``: a small command (``lanegame demo R3 --episodes 2 --steps 20``) run in fresh
processes with an empty numba cache (cold: the kernels are compiled), again (warm: loaded from
the cache), and with ``LANEGAME_KERNELS=numpy`` (no numba at all), in wall and CPU seconds.

Prints one JSON object. Usage: ``python benchmarks/bench_kernels.py [--sizes 5x5,6x6]
[--pythran] [--smoke]`` (``--smoke``: a 4 x 4 road, two shapes, one repeat). The machine's
load changes the times; compare ratios within one run.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from lanegame.grid import kernels
from lanegame.grid import operators as ops
from lanegame.grid.model import RoadModel
from lanegame.grid.operators import limit_blas_threads
from lanegame.road import Road

#: (label, trailing axes of the layer, trailing axes of the action blocks)
SHAPES = [("one policy", (), ()), ("13 policies", (13,), (13,)),
          ("6 features, one policy", (6,), (1,)),
          ("9 regions x 8 primitives", (9, 8), (1, 8)), ("45 rows", (45,), (45,))]
SMOKE_SHAPES = SHAPES[:2]
DEMO = ["demo", "R3", "--episodes", "2", "--steps", "20"]


def basis_model(lanes: int, depth: int) -> RoadModel:
    """The exact model of a one-region road of ``lanes`` x ``depth`` (as bench_sizes.py)."""
    terrain = np.full((depth, lanes), 0.5)
    terrain[:, 0] = terrain[:, -1] = -1.0
    return RoadModel.from_road(Road(name=f"L{lanes}xD{depth}", terrain=terrain,
                                    region_length=depth, spawn_probability=0.5))


# --- the scipy.sparse formulation -----------------------------------------------------------

def shift_matrix(p: np.ndarray, tail: tuple[int, ...]) -> sp.csr_matrix:
    """The policy-weighted lane shift of a layer as a sparse matrix on its flattened states
    (C L M): row (c, l, m) holds ``p[a][c, l]`` (broadcast over the M columns of ``tail``) in
    the columns (c, next_lane(l, a), m). ``back`` is ``S @ (P X)``, ``move`` is ``S.T @ x``."""
    _, C, L = p.shape[:3]
    M = math.prod(tail)
    data = np.broadcast_to(p, (3, C, L) + tail).reshape(3, C, L, M)
    data = np.ascontiguousarray(np.moveaxis(data, 0, -1)).ravel()  # (c, l, m, a)
    lanes = np.arange(L)
    nxt = np.stack([np.maximum(lanes - 1, 0), lanes, np.minimum(lanes + 1, L - 1)], axis=1)
    cols = ((np.arange(C)[:, None, None, None] * L + nxt[None, :, None, :]) * M
            + np.arange(M)[None, None, :, None])  # (C, L, M, 3)
    n = C * L * M
    return sp.csr_matrix((data, cols.ravel(), np.arange(0, 3 * n + 1, 3)), shape=(n, n))


def scipy_ops(model: RoadModel, x: np.ndarray, p: np.ndarray):
    """Callables of the scipy formulation: (prebuilt, with the build) per operator."""
    C, L = x.shape[:2]
    tail = x.shape[2:]
    S = shift_matrix(p, tail)
    ST = S.T.tocsr()
    flat = x.reshape(C, -1)
    lane_sum = sp.csr_matrix((np.ones(C * L), np.tile(np.arange(L), C), np.arange(C * L + 1)),
                             shape=(C * L, L)).T.tocsr()
    hit = model.collide.ravel().astype(np.float64)
    lane_coll = sp.csr_matrix((hit, np.tile(np.arange(L), C), np.arange(C * L + 1)),
                              shape=(C * L, L)).T.tocsr()
    cols = x.reshape(C * L, -1)

    def back(S=S):
        return (S @ (model.traffic @ flat).ravel()).reshape(x.shape)

    def move(ST=ST):
        return (ST @ x.ravel()).reshape(x.shape)

    def forward(ST=ST):
        return (model.traffic_T @ (ST @ x.ravel()).reshape(C, -1)).reshape(x.shape)

    def tally():
        return lane_lanes(lane_sum @ cols, tail), lane_lanes(lane_coll @ cols, tail)

    return {"back": (back, lambda: back(shift_matrix(p, tail))),
            "move": (move, lambda: move(shift_matrix(p, tail).T.tocsr())),
            "forward": (forward, lambda: forward(shift_matrix(p, tail).T.tocsr())),
            "tally": (tally, tally)}


def lane_lanes(a: np.ndarray, tail: tuple[int, ...]) -> np.ndarray:
    return a.reshape((a.shape[0],) + tail)


# --- pythran ---------------------------------------------------------------------------------

_PYTHRAN_EXPORTS = """\
#pythran export move_kernel(float64[:,:,:], float64[:,:,:,:], int64[:], int64[:], float64[:,:,:])
#pythran export spmm_kernel(int32[:], int32[:], float64[:], float64[:,:], float64[:,:])
#pythran export back_kernel(int32[:], int32[:], float64[:], float64[:,:,:], float64[:,:,:,:], \
int64[:], int64[:], float64[:,:,:])
#pythran export forward_kernel(int32[:], int32[:], float64[:], float64[:,:,:], \
float64[:,:,:,:], int64[:], int64[:], float64[:,:,:], float64[:,:,:])
#pythran export tally_kernel(float64[:,:,:], bool[:,:], float64[:,:], float64[:,:])
import numpy as np
"""


def pythran_module(work: Path):
    """The numba kernels' Python source (their ``py_func``) compiled by pythran, imported; None
    when pythran or the compiler is missing. Returns (module, compile seconds)."""
    try:
        import pythran  # noqa: F401
    except ImportError:
        return None, None
    from lanegame.grid import _numba_kernels as nk

    names = ["move_kernel", "spmm_kernel", "back_kernel", "forward_kernel", "tally_kernel"]
    body = "\n\n".join(textwrap.dedent(inspect.getsource(getattr(nk, n).py_func))
                       .split("\n", 1)[1] for n in names)  # drop the @_jit line
    src = work / "lanegame_pythran_kernels.py"
    src.write_text(_PYTHRAN_EXPORTS + "\n\n" + body)
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "pythran.run", "-O3", src.name, "-o",
                        "lanegame_pythran_kernels.so"], cwd=work, capture_output=True,
                       text=True, check=False)
    seconds = time.perf_counter() - t
    if r.returncode != 0:
        print(r.stderr[-2000:], file=sys.stderr)
        return None, None
    sys.path.insert(0, str(work))
    import lanegame_pythran_kernels as pk  # type: ignore[import-not-found]

    return pk, round(seconds, 1)


def with_kernels(module, name: str, model: RoadModel, x: np.ndarray, p: np.ndarray):
    """``operators.<name>`` run on the kernels of ``module`` (numba's or pythran's)."""
    saved = kernels._compiled, kernels._backend
    kernels._backend, kernels._compiled = "numba", module
    try:
        return {"back": lambda: ops.back(model, x, p), "move": lambda: ops.move(x, p),
                "forward": lambda: ops.forward(model, x, p),
                "tally": lambda: ops.tally(model, x)}[name]()
    finally:
        kernels._compiled, kernels._backend = saved


# --- timing ----------------------------------------------------------------------------------

def best_us(fn, repeats: int, budget: float = 0.1) -> float:
    """Best CPU time of one call, in microseconds, over ``repeats`` loops of ~``budget`` s of
    this thread's CPU (``time.thread_time``: the kernels and the reference run on this thread
    alone, so a loaded machine's preemptions do not count)."""
    fn()
    t = time.thread_time()
    fn()
    once = max(time.thread_time() - t, 1e-6)
    n = max(1, int(budget / once))
    best = math.inf
    for _ in range(repeats):
        t = time.thread_time()
        for _ in range(n):
            fn()
        best = min(best, (time.thread_time() - t) / n)
    return round(1e6 * best, 1)


def numpy_ops(model: RoadModel, x: np.ndarray, p: np.ndarray):
    return {"back": lambda: ops.back_numpy(model, x, p), "move": lambda: ops.move_numpy(x, p),
            "forward": lambda: ops.traffic_step_numpy(model, ops.move_numpy(x, p)),
            "tally": lambda: ops.tally_numpy(model, x)}


def measure_shapes(sizes: list[tuple[int, int]], shapes, repeats: int, pyk) -> list[dict]:
    from lanegame.grid import _numba_kernels as nk

    rng = np.random.default_rng(0)
    rows = []
    for lanes, depth in sizes:
        model = basis_model(lanes, depth)
        C, L, _ = model.shape
        for label, xt, pt in shapes:
            x = rng.random((C, L) + xt)
            p = rng.random((3, C, L) + pt)
            p /= p.sum(axis=0)
            ref = numpy_ops(model, x, p)
            sci = scipy_ops(model, x, p)
            for op in ("move", "back", "forward", "tally"):
                want = ref[op]()
                row = {"road": f"{lanes}x{depth}", "shape": list((C, L) + xt),
                       "blocks": list((3, C, L) + pt), "label": label, "op": op,
                       "numpy_us": best_us(ref[op], repeats)}
                impls = {"numba": lambda op=op, m=model, x=x, p=p: with_kernels(nk, op, m, x, p),
                         "scipy": sci[op][0], "scipy_with_build": sci[op][1]}
                if pyk is not None:
                    impls["pythran"] = (lambda op=op, m=model, x=x, p=p:
                                        with_kernels(pyk, op, m, x, p))
                for name, fn in impls.items():
                    got = fn()
                    err = max(float(np.abs(np.asarray(g) - np.asarray(w)).max())
                              for g, w in zip(got if op == "tally" else (got,),
                                              want if op == "tally" else (want,), strict=True))
                    row[f"{name}_us"] = best_us(fn, repeats)
                    row[f"{name}_max_abs_diff"] = err
                    row[f"{name}_speedup"] = round(row["numpy_us"] / row[f"{name}_us"], 1)
                rows.append(row)
                print(json.dumps(row), file=sys.stderr)
    return rows


def command_seconds(args: list[str], env: dict) -> tuple[float, float]:
    """Wall seconds and CPU seconds (user + system) of one ``lanegame`` command in a fresh
    process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "lanegame.cli", *args], env=env, check=True,
                   capture_output=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return round(wall, 2), round(cpu, 2)


def measure_compile(runs: int) -> dict:
    """Wall and CPU seconds of :data:`DEMO` in fresh processes: with an empty numba cache
    (cold: the kernels are compiled), again with that cache (warm), and with the numpy
    reference (``LANEGAME_KERNELS=numpy``: numba is not imported)."""
    out: dict[str, list[tuple[float, float]]] = {"cold_cache": [], "warm_cache": [],
                                                 "numpy_reference": []}
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache, LANEGAME_KERNELS="numba")
            out["cold_cache"].append(command_seconds(DEMO, env))
            out["warm_cache"].append(command_seconds(DEMO, env))
        out["numpy_reference"].append(command_seconds(DEMO, dict(os.environ,
                                                                  LANEGAME_KERNELS="numpy")))
    return {"command": "lanegame " + " ".join(DEMO), "runs": runs,
            **{k: {"wall_s": [w for w, _ in v], "cpu_s": [c for _, c in v],
                   "best_wall_s": min(w for w, _ in v), "best_cpu_s": min(c for _, c in v)}
               for k, v in out.items()}}


def main() -> None:
    a = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    a.add_argument("--sizes", default="5x5,6x6", help="LANESxREGION_LENGTH, comma-separated")
    a.add_argument("--repeats", type=int, default=5)
    a.add_argument("--compile-runs", type=int, default=2)
    a.add_argument("--pythran", action="store_true",
                   help="also time the kernels compiled by pythran (needs pythran and g++)")
    a.add_argument("--smoke", action="store_true")
    args = a.parse_args()
    sizes = [(4, 4)] if args.smoke else [tuple(int(v) for v in s.lower().split("x"))
                                         for s in args.sizes.split(",")]
    with tempfile.TemporaryDirectory() as work, limit_blas_threads(1):
        pyk, pythran_s = pythran_module(Path(work)) if args.pythran else (None, None)
        rows = measure_shapes(sizes, SMOKE_SHAPES if args.smoke else SHAPES,
                              1 if args.smoke else args.repeats, pyk)
    compile_ = measure_compile(1 if args.smoke else args.compile_runs)
    print(json.dumps({"sizes": [f"{lanes}x{d}" for lanes, d in sizes], "rows": rows,
                      "pythran": pyk is not None, "pythran_compile_s": pythran_s,
                      "compile": compile_, "load": [round(v, 2) for v in os.getloadavg()]}))


if __name__ == "__main__":
    main()
