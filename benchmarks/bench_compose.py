"""Cost of ``lanegame compose`` (the full composition run: Hedge, the exact assignment
search, nature's worst-case table and the figure) against road length. Prints one JSON
object.

    python benchmarks/bench_compose.py --basis DIR [--rows 50,100,200] [--smoke]

Each road of ``rows`` rows repeats road11's terrain (45 rows, 9 regions) row by row, with
road11's traffic, so the roads differ only in length. For each length: wall and CPU seconds
of :func:`lanegame.pipeline.compose.run_composition` with the default
:class:`~lanegame.learning.composition.CompositionConfig` (target: under 20 s at 200 rows on
a quiet machine), and the seconds of its parts (``compose``: Hedge with the exact region
values; ``assignment_search``; ``worst_case_table``: the 12 processes' long-run rates;
``figure``). CPU seconds are this process's (``time.process_time``): on a loaded machine
the wall clock also counts the time other processes hold the cores (``load_1min``).
``--reference`` also times the reference assignment search (``method="sweep"``, plain
coordinate ascent, quadratic in the road) from the same start, in the same run, with the
ratio of the two and whether they found the same assignment. ``--assign-only`` times the
two assignment searches alone (no Hedge, no worst-case table): from road11's purified
composition (Hedge on road11 once) repeated along the road (``--methods`` picks the
searches). ``--basis`` is a ``lanegame basis`` output (default: each basis road's expert as
its primitive, as ``bench_reproduce.py --smoke`` builds it). ``--smoke``: one 10-row road with
20 Hedge iterations, to check that the script works.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def road_of(rows: int):
    from lanegame.road import Road
    from lanegame.scenarios import load_road

    base = load_road("road11")
    terrain = base.terrain[np.arange(rows) % base.rows]
    return Road(name=f"road11x{rows}", terrain=terrain, region_length=base.region_length,
                spawn_probability=base.spawn_probability, lane_weights=base.lane_weights)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--basis")
    ap.add_argument("--rows", default="50,100,200")
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--reference", action="store_true")
    ap.add_argument("--assign-only", action="store_true")
    ap.add_argument("--methods", default="screened,sweep",
                    help="--assign-only: the searches to time (default screened,sweep)")
    args = ap.parse_args()
    from lanegame.evaluation.runs import write_composition
    from lanegame.learning.composition import CompositionConfig
    from lanegame.pipeline import compose as pc
    from lanegame.runio import prepare_output_dir

    sys.path.insert(0, str(Path(__file__).parent))
    from bench_reproduce import standin_basis

    basis = Path(args.basis) if args.basis else standin_basis(
        Path(tempfile.mkdtemp(prefix="bench-compose-basis-")))
    cfg = CompositionConfig(iterations=20) if args.smoke else CompositionConfig()
    lengths = [10] if args.smoke else [int(r) for r in args.rows.split(",")]
    parts: dict[str, list[float]] = {}

    def timed(name: str, fn):
        def call(*a, **k):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                return fn(*a, **k)
            finally:
                parts[name] = [time.perf_counter() - t0, time.process_time() - c0]
        return call

    for name, attr in (("compose", "compose"), ("assignment_search", "assignment_search"),
                       ("worst_case_table", "worst_case_table")):
        setattr(pc, attr, timed(name, getattr(pc, attr)))
    # the writing (tables, composites, the figure) is the evaluation layer's: timed apart
    write = timed("write", write_composition)
    runs = []
    if args.assign_only:
        return assign_only(basis, cfg, lengths, args.smoke, args.methods.split(","))
    from lanegame.evaluation.basis_runs import load_basis

    primitives = load_basis(basis)
    for rows in lengths:
        road = road_of(rows)
        out = prepare_output_dir(tempfile.mkdtemp(prefix=f"bench-compose-{rows}-"))
        parts.clear()
        load = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        composed = pc.run_composition(road, primitives, cfg, progress=False)
        write(composed, out)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        run = {"rows": rows, "regions": road.n_regions, "wall_s": round(wall, 2),
               "cpu_s": round(cpu, 2),
               "parts_wall_s": {k: round(v[0], 2) for k, v in parts.items()},
               "parts_cpu_s": {k: round(v[1], 2) for k, v in parts.items()},
               "load_1min": [round(load, 2), round(os.getloadavg()[0], 2)]}
        if args.reference:
            run["reference"] = reference(road, basis, composed)
        runs.append(run)
    print(json.dumps({"benchmark": "compose", "smoke": args.smoke, "basis": str(basis),
                      "iterations": cfg.iterations, "target_s_200_rows": 20, "runs": runs}))
    return 0


def _timed_search(model, basis, start, method: str) -> tuple[object, float, float]:
    from lanegame.learning.assignment import assign_primitives

    t0, c0 = time.perf_counter(), time.process_time()
    a = assign_primitives(model, basis, start=start, method=method)
    return a, time.perf_counter() - t0, time.process_time() - c0


def reference(road, basis_dir, composed) -> dict:
    """The reference (sweep) assignment search from the run's start, beside the run's."""
    from lanegame.evaluation.basis_runs import load_basis
    from lanegame.grid import RoadModel

    basis = list(load_basis(basis_dir, list(composed.names)).policies)
    start = composed.result.final_weights.argmax(axis=1)
    model = RoadModel.from_road(road)
    ref, wall, cpu = _timed_search(model, basis, start, "sweep")
    new, wall_n, cpu_n = _timed_search(model, basis, start, "screened")
    return {"sweep_wall_s": round(wall, 2), "sweep_cpu_s": round(cpu, 2),
            "screened_wall_s": round(wall_n, 2), "screened_cpu_s": round(cpu_n, 2),
            "cpu_ratio": round(cpu / max(cpu_n, 1e-9), 2),
            "same_assignment": bool((ref.assignment == new.assignment).all()),
            "reward_diff": new.reward - ref.reward}


def assign_only(basis_dir, cfg, lengths: list[int], smoke: bool, methods: list[str]) -> int:
    """``--assign-only``: both assignment searches on each length from road11's purified
    composition repeated along the road."""
    from lanegame.evaluation.basis_runs import load_basis
    from lanegame.grid import RoadModel
    from lanegame.learning.composition import compose
    from lanegame.scenarios import load_road

    basis = list(load_basis(basis_dir).policies)
    base = load_road("road11")
    pure = compose(base, basis, cfg).final_weights.argmax(axis=1)
    runs = []
    for rows in lengths:
        road = road_of(rows)
        model = RoadModel.from_road(road)
        start = pure[np.arange(road.n_regions) % len(pure)]
        load = os.getloadavg()[0]
        run: dict = {"rows": rows, "regions": road.n_regions}
        found = {}
        for method in methods:
            a, wall, cpu = _timed_search(model, basis, start, method)
            found[method] = a
            run[method] = {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
                           "evaluations": a.evaluations, "rounds": a.sweeps,
                           "reward": a.reward}
        if len(found) == 2:
            run["cpu_ratio"] = round(run["sweep"]["cpu_s"]
                                     / max(run["screened"]["cpu_s"], 1e-9), 2)
            run["same_assignment"] = bool((found["sweep"].assignment
                                           == found["screened"].assignment).all())
        run["load_1min"] = [round(load, 2), round(os.getloadavg()[0], 2)]
        runs.append(run)
        print(json.dumps(run), file=sys.stderr, flush=True)
    print(json.dumps({"benchmark": "compose-assignment", "smoke": smoke,
                      "basis": str(basis_dir), "runs": runs}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
