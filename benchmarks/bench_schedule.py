"""Hedge's refresh schedules and the assignment search's two methods, road by road (the
acceptance measurements of docs/model.md sections 4.2 and 4.8). Prints one JSON object.

    python benchmarks/bench_schedule.py [--basis DIR] [--roads 24] [--seed 0]
        [--schedules drift,drift:1e-4,geometric] [--no-thesis] [--only-thesis]
        [--only ROAD,...] [--no-assign] [--smoke]

On the 11 thesis roads and ``--roads`` random roads (:func:`lanegame.scenarios.generate.
random_roads` with ``--seed``, the roads of ``bench_generalisation.py``), each composition is
run with the default :class:`~lanegame.learning.composition.CompositionConfig` (refresh
every 10 iterations) and with each schedule of ``--schedules``. Per road and schedule: the
number of refreshes, whether every region's largest-weight primitive is unchanged, the
largest change of a final weight, of the game-value curve (``game_values``), of a region's
LP game value and of its composition payoff (``mw_value``), and the seconds. Then the exact
assignment search of both methods (``sweep``, the reference, and ``screened``) from the
default run's purified composite: assignments, exact rewards, evaluations and seconds.
``--only`` keeps the named roads, ``--no-assign`` skips the assignment searches. A schedule
``drift:EPS`` sets ``refresh_drift`` to EPS. ``--basis`` is a ``lanegame basis`` output
(default: each basis road's expert, as ``bench_reproduce.py`` builds it). ``--smoke``: road1
only, 30 Hedge iterations.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--basis")
    ap.add_argument("--roads", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--schedules", default="drift,drift:1e-4,geometric")
    ap.add_argument("--only-thesis", action="store_true")
    ap.add_argument("--only", default="")
    ap.add_argument("--no-assign", action="store_true")
    ap.add_argument("--no-thesis", action="store_true")
    ap.add_argument("--smoke", action="store_true")
    args = ap.parse_args()
    from lanegame.evaluation.basis_runs import load_basis
    from lanegame.grid import RoadModel
    from lanegame.learning.assignment import assign_primitives
    from lanegame.learning.composition import CompositionConfig, compose
    from lanegame.scenarios import load_road, load_suite
    from lanegame.scenarios.generate import random_roads

    sys.path.insert(0, str(Path(__file__).parent))
    from bench_reproduce import standin_basis

    basis_dir = Path(args.basis) if args.basis else standin_basis(
        Path(tempfile.mkdtemp(prefix="bench-schedule-basis-")))
    basis = list(load_basis(basis_dir).policies)
    base = CompositionConfig(iterations=30) if args.smoke else CompositionConfig()
    roads = [] if args.no_thesis else [load_road(r) for r in load_suite("thesis").roads]
    if args.smoke:
        roads = roads[:1]
    elif not args.only_thesis:
        roads += random_roads(args.roads, args.seed)
    if args.only:
        roads = [r for r in roads if r.name in args.only.split(",")]
    schedules = [s for s in args.schedules.split(",") if s]
    rows = []
    for road in roads:
        t0 = time.perf_counter()
        ref = compose(road, basis, base)
        row: dict = {"road": road.name, "rows": road.rows, "regions": road.n_regions,
                     "fixed": {"seconds": round(time.perf_counter() - t0, 2),
                               "refreshes": ref.extra.get("refreshes")}}
        pure = ref.final_weights.argmax(axis=1)
        for sch in schedules:
            t0 = time.perf_counter()
            kind, _, eps = sch.partition(":")
            alt = compose(road, basis, replace(base, refresh_schedule=kind,
                                               **({"refresh_drift": float(eps)} if eps else {})))
            sec = time.perf_counter() - t0
            row[sch] = {
                "seconds": round(sec, 2), "refreshes": alt.extra.get("refreshes"),
                "primitives_same": bool((alt.final_weights.argmax(axis=1) == pure).all()),
                "weights_dmax": float(np.abs(alt.final_weights - ref.final_weights).max()),
                "game_values_dmax": float(np.abs(alt.game_values - ref.game_values).max()),
                "lp_value_dmax": max(abs(a["lp_value"] - b["lp_value"])
                                     for a, b in zip(alt.games, ref.games, strict=True)),
                "mw_value_dmax": max(abs(a["mw_value"] - b["mw_value"])
                                     for a, b in zip(alt.games, ref.games, strict=True))}
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
        if args.no_assign:
            continue
        model = RoadModel.from_road(road)
        for method in ("sweep", "screened"):
            a = assign_primitives(model, basis, start=pure, method=method)
            row[f"assign_{method}"] = {"assignment": a.assignment.tolist(), "reward": a.reward,
                                       "evaluations": a.evaluations, "rounds": a.sweeps,
                                       "seconds": round(a.seconds, 2)}
        sw, sc = row["assign_sweep"], row["assign_screened"]
        row["assign_same"] = sw["assignment"] == sc["assignment"]
        row["assign_reward_diff"] = sc["reward"] - sw["reward"]
        print(json.dumps(row), file=sys.stderr, flush=True)
    summary: dict = {}
    for sch in schedules:
        rs = [r[sch] for r in rows]
        summary[sch] = {
            "roads": len(rs), "primitives_same": sum(r["primitives_same"] for r in rs),
            "weights_dmax": max(r["weights_dmax"] for r in rs),
            "game_values_dmax": max(r["game_values_dmax"] for r in rs),
            "lp_value_dmax": max(r["lp_value_dmax"] for r in rs),
            "mw_value_dmax": max(r["mw_value_dmax"] for r in rs),
            "refreshes": sum(r["refreshes"] or 0 for r in rs),
            "seconds": round(sum(r["seconds"] for r in rs), 1)}
    summary["fixed"] = {"refreshes": sum(r["fixed"]["refreshes"] or 0 for r in rows),
                        "seconds": round(sum(r["fixed"]["seconds"] for r in rows), 1)}
    done = [r for r in rows if "assign_same" in r]
    summary["assignment"] = {} if not done else {
        "same": sum(r["assign_same"] for r in done), "roads": len(done),
        "reward_diff_min": min(r["assign_reward_diff"] for r in done),
        "reward_diff_max": max(r["assign_reward_diff"] for r in done),
        "sweep_seconds": round(sum(r["assign_sweep"]["seconds"] for r in done), 2),
        "screened_seconds": round(sum(r["assign_screened"]["seconds"] for r in done), 2)}
    print(json.dumps({"benchmark": "schedule", "smoke": args.smoke, "basis": str(basis_dir),
                      "iterations": base.iterations, "summary": summary, "roads": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
