"""Does composition generalise? Compose and evaluate the basis on random roads that are not in
the repository (:mod:`lanegame.scenarios.generate`: 5 lanes, 20-40 rows, regions of 5,
drifting paved corridors, diagonals, islands), with a fixed seed. Prints one JSON object:
for each composite the share of roads where its reward per step is at least every
primitive's within its 95% interval, its mean margin over the best primitive, its share of
the random-to-optimal gap (exact long-run rewards) and its collision rate, beside the
optimum's; for the better of the two state-level composites (``composite-gpi``,
``composite-gated``) on each road its gap closed (mean, least, roads at 85% or more, and
whether its worst road lies above the region assignment's); and the cost of the
assignment search and of the state-level composition per road.

    python benchmarks/bench_generalisation.py [--basis DIR] [--roads 24] [--seed 0]
        [--workers 2] [--assign-rows] [--out DIR] [--smoke [SECONDS]]

Without ``--basis`` the basis is learned first with ``lanegame basis``'s defaults. The roads
are written to ``OUT/roads/*.toml`` (``lanegame evaluate --roads OUT/roads/gen0-1.toml``
re-runs one), the rows to ``OUT/metrics.csv`` and ``OUT/gaps.csv``. ``--smoke S``: tiny
budgets (a basis of R6-R8 with 3 MWAL iterations, one road, or two when S >= 60, 10 Hedge
iterations, 100-step drives) for a run of well under a minute on a quiet machine; the figures
are then meaningless.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path


def _evaluate_job(arg):
    from lanegame.pipeline.evaluate import evaluate_road

    road, basis, cfg = arg
    return evaluate_road(road, basis, cfg, progress=False)


def summarise(metrics, gaps) -> dict:
    """Per composite: roads where it is >= every primitive within its CI, mean margin over
    the best primitive (Monte Carlo means), gap closed (exact), mean collision rate."""
    from lanegame.evaluation.thesis_targets import targets
    from lanegame.pipeline.roles import ORACLE, Role, is_primitive, role_of

    out = {}
    coll = metrics.pivot_table(index="road", columns="policy", values="collision_rate")
    for name in [p for p in dict.fromkeys(metrics.policy) if role_of(p) is Role.COMPOSITE]:
        t = targets(metrics, name, gaps)
        tab = t["table"]
        out[name] = {"roads_ok": t["reward_ok"], "roads": t["roads"],
                     "share_ok": round(t["reward_ok"] / t["roads"], 4),
                     "mean_margin": round(float(tab.margin.mean()), 5),
                     "worst_margin": round(float(tab.margin.min()), 5),
                     "exact_ok": int(tab.exact_reward_ok.fillna(False).sum()),
                     "gap_closed_mean": round(float(tab.gap_closed.mean()), 4),
                     "gap_closed_min": round(float(tab.gap_closed.min()), 4),
                     "collision_rate": round(float(coll[name].mean()), 5),
                     "roads_not_ok": tab.road[~tab.reward_ok].tolist()}
    # the better of the two state-level composites on each road (their targets are stated
    # for it), beside the region assignment's worst road
    pair = [p for p in ("composite-gpi", "composite-gated") if p in set(gaps.policy)]
    if pair:
        g = gaps.pivot_table(index="road", columns="policy", values="gap_closed", sort=False)
        best = g[pair].max(axis=1)
        out["state-level best"] = {
            "of": pair, "gap_closed_mean": round(float(best.mean()), 4),
            "gap_closed_min": round(float(best.min()), 4),
            "worst_road": str(best.idxmin()),
            "roads_at_least_85": int((best >= 0.85).sum()),
            "above_assigned_worst": (bool(best.min() > g["composite-assigned"].min())
                                     if "composite-assigned" in g else None)}
    prim = [p for p in coll.columns if is_primitive(p)]
    out["primitives"] = {"collision_rate": round(float(coll[prim].mean().mean()), 5)}
    if ORACLE in coll:
        out[ORACLE] = {"collision_rate": round(float(coll[ORACLE].mean()), 5),
                       "reward_per_step": round(float(
                           gaps[gaps.policy == ORACLE].exact_reward_per_step.mean()), 4)}
    return out


def learn_basis(dest: Path, smoke: bool, workers: int = 1) -> None:
    """A basis for a benchmark, written to ``dest``: as `lanegame basis --no-figures` (smoke:
    `lanegame basis R6 R7 R8 --iterations 3 --demos 10 --demo-steps 50 --no-figures`)."""
    from dataclasses import replace

    from lanegame.evaluation.basis_runs import learn_and_write
    from lanegame.pipeline.basis import BasisConfig, basis_roads

    bcfg = BasisConfig(workers=workers, figures=False)
    if smoke:
        bcfg = replace(bcfg, iterations=3, demos=10, demo_steps=50)
    dest.mkdir(parents=True, exist_ok=True)
    # progress goes to stderr: stdout carries the benchmark's JSON alone
    with contextlib.redirect_stdout(sys.stderr):
        learn_and_write(basis_roads(["R6", "R7", "R8"] if smoke else []), bcfg, dest,
                        time.time())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--basis", help="a lanegame basis output (default: learn one)")
    ap.add_argument("--roads", type=int, default=24, help="random roads (default 24)")
    ap.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--assign-rows", action="store_true",
                    help="also the per-row assignment (composite-assigned-rows)")
    ap.add_argument("--out", help="output directory (default: a temporary one)")
    ap.add_argument("--smoke", type=float, nargs="?", const=10.0, metavar="SECONDS",
                    help="tiny budgets: a smoke run of about this many seconds (default 10, "
                         "the convention every benchmark's --smoke follows)")
    args = ap.parse_args()
    from dataclasses import replace

    from lanegame.evaluation.runs import write_evaluation
    from lanegame.learning.composition import CompositionConfig
    from lanegame.pipeline.evaluate import EvaluateConfig, combine
    from lanegame.pipeline.reproduce import pool_map
    from lanegame.runio import atomic_write_text
    from lanegame.scenarios.generate import random_roads, road_to_toml

    t0 = time.time()
    out = Path(args.out or tempfile.mkdtemp(prefix="bench-generalisation-"))
    out.mkdir(parents=True, exist_ok=True)
    smoke = args.smoke is not None
    # a smoke run: one road (two with a budget of a minute or more) and a three-road basis
    n_roads = (1 if args.smoke < 60 else 2) if smoke else args.roads
    basis = args.basis
    if basis is None:
        basis = str(out / "basis")
        learn_basis(Path(basis), smoke, args.workers)
    basis_seconds = time.time() - t0
    comp = CompositionConfig(assign_rows=args.assign_rows)
    cfg = EvaluateConfig(nature_table=False, composition=comp)
    if smoke:
        cfg = replace(cfg, steps=100, replicates=2,
                      composition=replace(comp, iterations=10, refresh_every=5))
    roads = random_roads(n_roads, args.seed)
    (out / "roads").mkdir(exist_ok=True)
    for r in roads:
        atomic_write_text(out / "roads" / f"{r.name}.toml", road_to_toml(r))
    eval_dir = out / "evaluation"
    t1 = time.time()
    parts = pool_map(_evaluate_job, [(r, basis, cfg) for r in roads],
                      args.workers, [r.rows for r in roads])
    result = combine(parts, cfg)
    write_evaluation(result, eval_dir)
    metrics, gaps = result.metrics, result.gaps
    atomic_write_text(out / "metrics.csv", metrics.to_csv(index=False))
    atomic_write_text(out / "gaps.csv", gaps.to_csv(index=False))
    searches = [result.compositions[r.name].search for r in roads]
    states = [result.compositions[r.name].state_cost for r in roads]
    search_cost = {k: {"evaluations_mean": round(sum(s[k]["evaluations"] for s in searches)
                                                 / len(searches), 1),
                       "seconds_mean": round(sum(s[k]["seconds"] for s in searches)
                                             / len(searches), 2)}
                   for k in searches[0]}
    state_cost = {k: {"seconds_mean": round(sum(s[k]["seconds"] for s in states)
                                            / len(states), 2),
                      "seconds_max": round(max(s[k]["seconds"] for s in states), 2)}
                  for k in states[0]}
    if states[0]:
        first = next(iter(states[0]))
        state_cost["peak_memory_mb_max"] = max(s[first]["peak_memory_mb"] for s in states)
        state_cost["evaluations_mean"] = round(sum(s[first]["exact_evaluations"]
                                                   for s in states) / len(states), 1)
    result = {"benchmark": "generalisation", "smoke": smoke, "seed": args.seed,
              "roads": n_roads, "rows": [r.rows for r in roads],
              "settings": {"composition": {"iterations": cfg.composition.iterations,
                                           "step_size": cfg.composition.step_size,
                                           "values": cfg.composition.values},
                           "steps": cfg.steps, "replicates": cfg.replicates,
                           "basis": basis},
              "composites": summarise(metrics, gaps), "assignment_search": search_cost,
              "state_composition": state_cost,
              "seconds": {"basis": round(basis_seconds, 1),
                          "compose_and_evaluate": round(time.time() - t1, 1),
                          "total": round(time.time() - t0, 1)},
              "out": str(out)}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
