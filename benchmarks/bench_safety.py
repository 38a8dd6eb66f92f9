"""Which reward should the state-level composites and the oracle optimise? A sweep of the
collision weight (the factor on ``no_collision``, docs/model.md section 4.9) and the
lexicographic criterion (the best equal-weights reward, then the fewest collisions), on the
thesis's evaluation roads and on random roads that are not in the repository
(:mod:`lanegame.scenarios.generate`, as ``bench_generalisation.py``). Prints one JSON object.

Per road the basis is composed once (Hedge and the region assignment keep the thesis's
reward); then for each criterion ``composite-gpi``, ``composite-gated`` and ``optimal`` are
computed under it, and every policy's exact long-run rates on the grid (docs/model.md section
5.3) are measured beside the demonstrator's (``expert``, the thesis's heuristic) and the
random policy's: the equal-weights reward per step, the gap closed on it (against the
equal-weights oracle), the collision and off-paved rates, and whether the policy is as good
as the demonstrator in both criteria (off-paved within 0.005 and collisions within 0.0005
per step of the demonstrator's).

The default criterion (``default``: weight 4, doubled while the policy collides more than
0.0005 per step in the long run, :func:`lanegame.learning.planning.weight_ladder`) is
measured beside the fixed weights; ``collision_weight`` in the rows is the weight each policy
ended with. The lexicographic criterion is computed exactly for the oracle (the equal-weights
optimum, then the fewest discounted collisions among the actions that keep it, by policy
iteration on that restricted MDP: ``lex-exact``) and, for all three, as a collision weight
``1 + 1e-4`` (``lex``; the JSON gives how far that oracle's rates are from the exact one's).

    python benchmarks/bench_safety.py [--basis DIR] [--random 24] [--seed 0]
        [--weights 1,2,4,8,16|none] [--no-thesis] [--out DIR] [--smoke [SECONDS]]

Without ``--basis`` the basis is learned first (``lanegame basis``'s defaults, or tiny ones
with ``--smoke``). ``--out`` also writes every (road, criterion, policy) row as
``OUT/safety.csv``. ``--smoke``: a three-road basis with 3 MWAL iterations, road1 alone, 10
Hedge iterations, weight 1 and the default: the figures are then meaningless.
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

LEX_EPSILON = 1e-4
DEFAULT = "default"
OFF_PAVED_TOL, COLLISION_TOL = 0.005, 0.0005


def lexicographic_oracle(model, tol: float = 1e-9):
    """The exact lexicographic optimum: the equal-weights optimum's actions within ``tol``
    (relative) of the best in each state, and among them the ones with the fewest discounted
    collisions (policy iteration on the restricted MDP, from the equal-weights optimum)."""
    from lanegame.learning.planning import best_response, deterministic_table, greedy_actions

    k = model.n_features
    br = best_response(model, np.ones(k))
    Q = model.q_values(br.values, model.reward(np.ones(k)))
    best = Q.max(-1, keepdims=True)
    allowed = np.greater_equal(Q, best - tol * np.maximum(1.0, np.abs(best)))
    e = np.zeros(k)
    e[-1] = 1.0
    Rc = np.where(allowed, model.reward(e), -1e6)  # no_collision: -1 a collision, +0.5 not
    actions = br.actions
    V = None
    for _ in range(100):
        r = np.take_along_axis(Rc, actions[..., None].astype(np.int64), -1)[..., 0]
        V = model.evaluate(deterministic_table(actions), r, V0=V)
        new = greedy_actions(model.q_values(V, Rc), actions, 1e-9)
        if np.array_equal(new, actions):
            break
        actions = new
    return deterministic_table(actions)


def road_rows(road, basis_dir: str, comp_cfg, criteria: dict[str, tuple]) -> list[dict]:
    """Every (criterion, policy) row of one road; ``criteria[name] = (weight, budget)``."""
    from lanegame.evaluation.basis_runs import load_basis
    from lanegame.grid import RoadModel, expert_policy
    from lanegame.learning.apprenticeship import random_policy
    from lanegame.learning.composition import compose, long_run_many
    from lanegame.learning.planning import optimal_policy, safe_optimal_policy
    from lanegame.learning.state_composition import StateCompositionConfig, state_compositions
    from lanegame.pipeline.compose import assignment_search, state_inputs

    primitives = load_basis(basis_dir)
    names, basis = list(primitives.names), list(primitives.policies)
    model = RoadModel.from_road(road)
    t0 = time.perf_counter()
    res = compose(road, basis, comp_cfg, names=names, progress=False)
    assigned, _, _ = assignment_search(model, basis, names, res, comp_cfg)
    comps, pref = state_inputs(res, assigned[0][0], road.region_length)
    compose_seconds = time.perf_counter() - t0
    tables = {("-", "expert"): model.table(expert_policy(road.terrain, road.region_length)),
              ("-", "random"): model.table(random_policy(model)),
              ("-", "composite-assigned"): model.table(assigned[0][0])}
    if "lex" in criteria:
        tables[("lex-exact", "optimal")] = lexicographic_oracle(model)
    seconds = {}
    used = {}
    for crit, (w, budget) in criteria.items():
        t1 = time.perf_counter()
        sc = state_compositions(model, basis, comps, pref, names=names,
                                config=StateCompositionConfig(collision_weight=w,
                                                              collision_budget=budget))
        t2 = time.perf_counter()
        opt = safe_optimal_policy(model, w, budget)
        tables[(crit, "composite-gpi")] = sc.gpi.table
        tables[(crit, "composite-gated")] = sc.gated.table
        tables[(crit, "optimal")] = opt.table
        used[(crit, "optimal")] = opt.meta["collision_weight"]
        for key, cw in sc.collision_weights.items():
            used[(crit, key)] = cw
        seconds[crit] = {"state": t2 - t1, "oracle": time.perf_counter() - t2}
    keys = list(tables)
    lr = long_run_many(model, np.stack([tables[k] for k in keys]))
    rate = {k: {"reward": float(lr["reward"][i]), "off_paved": float(lr["off_paved"][i]),
                "collisions": float(lr["collisions"][i])} for i, k in enumerate(keys)}
    rnd = rate[("-", "random")]["reward"]
    # the equal-weights optimum: gap closed's ceiling and "today's" oracle
    opt = (rate[("1", "optimal")]["reward"] if ("1", "optimal") in rate else
           float(long_run_many(model, optimal_policy(model).table[None])["reward"][0]))
    ex = rate[("-", "expert")]
    rows = []
    for (crit, pol), r in rate.items():
        rows.append({"road": road.name, "criterion": crit, "policy": pol,
                     "collision_weight": used.get((crit, pol), float("nan")),
                     "reward_per_step": r["reward"], "off_paved_rate": r["off_paved"],
                     "collision_rate": r["collisions"],
                     "gap_closed": (r["reward"] - rnd) / (opt - rnd),
                     "reward_vs_today_oracle": r["reward"] - opt,
                     "expert_off_paved": ex["off_paved"], "expert_collisions": ex["collisions"],
                     "as_good_as_expert": bool(r["off_paved"] <= ex["off_paved"] + OFF_PAVED_TOL
                                               and r["collisions"]
                                               <= ex["collisions"] + COLLISION_TOL),
                     "seconds": round(seconds.get(crit, {}).get(
                         "oracle" if pol == "optimal" else "state", float("nan")), 3),
                     "compose_seconds": round(compose_seconds, 3)})
    return rows


def _job(arg):
    return road_rows(*arg)


def summary(df, criteria: list[str]) -> dict:
    """Per criterion: the better state-level composite per road (larger equal-weights gap
    closed) and the oracle, against the targets."""
    out = {}
    roads = list(dict.fromkeys(df.road))
    for crit in criteria:
        d = df[df.criterion == crit]
        g = d[d.policy.isin(["composite-gpi", "composite-gated"])]
        best = g.loc[g.groupby("road", sort=False).gap_closed.idxmax()]
        o = d[d.policy == "optimal"]
        entry: dict = {}
        for label, part in (("gpi", g[g.policy == "composite-gpi"]),
                            ("gated", g[g.policy == "composite-gated"]), ("better", best)):
            if not len(part):
                continue
            entry[label] = {
                "as_good_as_expert": int(part.as_good_as_expert.sum()), "roads": len(part),
                "collisions_max": round(float(part.collision_rate.max()), 6),
                "roads_collisions_le_0.0005": int((part.collision_rate <= 0.0005).sum()),
                "gap_closed_mean": round(float(part.gap_closed.mean()), 4),
                "gap_closed_min": round(float(part.gap_closed.min()), 4),
                "off_paved_mean": round(float(part.off_paved_rate.mean()), 5)}
        if len(best):
            entry["better"]["which"] = dict(zip(best.road, best.policy, strict=True))
        if len(o):
            loss = -o.reward_vs_today_oracle
            entry["optimal"] = {
                "collisions_max": round(float(o.collision_rate.max()), 6),
                "roads_collisions_le_0.0002": int((o.collision_rate <= 0.0002).sum()),
                "reward_loss_max": round(float(loss.max()), 6),
                "roads_loss_le_0.001": int((loss <= 0.001).sum()),
                "roads_loss_le_0.005": int((loss <= 0.005).sum()),
                "as_good_as_expert": int(o.as_good_as_expert.sum()), "roads": len(o)}
        out[crit] = entry
    e = df[(df.criterion == "-") & (df.policy == "expert")]
    out["expert"] = {"collisions_max": round(float(e.collision_rate.max()), 6),
                     "gap_closed_min": round(float(e.gap_closed.min()), 4),
                     "gap_closed_mean": round(float(e.gap_closed.mean()), 4),
                     "roads": len(roads)}
    lex = df[(df.policy == "optimal") & df.criterion.isin(["lex", "lex-exact"])]
    if set(lex.criterion) == {"lex", "lex-exact"}:
        p = lex.pivot_table(index="road", columns="criterion", values="collision_rate")
        q = lex.pivot_table(index="road", columns="criterion", values="reward_per_step")
        out["lex_against_exact"] = {
            "collisions_max_diff": float((p["lex"] - p["lex-exact"]).abs().max()),
            "reward_max_diff": float((q["lex"] - q["lex-exact"]).abs().max())}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--basis", help="a lanegame basis output (default: learn one)")
    ap.add_argument("--random", type=int, default=24, help="random roads (default 24)")
    ap.add_argument("--no-thesis", action="store_true", help="the random roads only")
    ap.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    ap.add_argument("--weights", default="1,2,4,8,16",
                    help="collision weights to sweep (none: the default criterion alone)")
    ap.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    ap.add_argument("--out", help="also write OUT/safety.csv")
    ap.add_argument("--smoke", type=float, nargs="?", const=10.0, metavar="SECONDS",
                    help="tiny budgets (the convention every benchmark's --smoke follows)")
    args = ap.parse_args()
    import pandas as pd

    from lanegame.learning.composition import CompositionConfig
    from lanegame.pipeline.reproduce import pool_map
    from lanegame.scenarios import load_road, load_suite
    from lanegame.scenarios.generate import random_roads

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_generalisation import learn_basis  # the benchmarks' one basis learner

    t0 = time.time()
    smoke = args.smoke is not None
    tmp = Path(tempfile.mkdtemp(prefix="bench-safety-"))
    basis = args.basis
    if basis is None:
        basis = str(tmp / "basis")
        learn_basis(Path(basis), smoke)
    from lanegame.learning.planning import COLLISION_BUDGET, COLLISION_WEIGHT

    weights = ([1.0] if smoke else [] if args.weights == "none"
               else [float(w) for w in args.weights.split(",")])
    criteria: dict[str, tuple] = {f"{w:g}": (w, None) for w in weights}
    if args.weights != "none" and not smoke:
        criteria["lex"] = (1.0 + LEX_EPSILON, None)
    criteria[DEFAULT] = (COLLISION_WEIGHT, COLLISION_BUDGET)
    comp = CompositionConfig()
    thesis = ([] if args.no_thesis else
              [load_road(r) for r in (["road1"] if smoke else load_suite("thesis").roads)])
    rand = [] if smoke else random_roads(args.random, args.seed)
    if smoke:
        comp = replace(comp, iterations=10, refresh_every=5)
    roads = [*thesis, *rand]
    parts = pool_map(_job, [(r, basis, comp, criteria) for r in roads], args.workers,
                     [r.rows for r in roads])
    df = pd.DataFrame([row for p in parts for row in p])
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        df.to_csv(Path(args.out) / "safety.csv", index=False)
    crits = [*criteria, *(["lex-exact"] if "lex" in criteria else [])]
    tn = {r.name for r in thesis}
    result = {"benchmark": "safety", "smoke": smoke, "seed": args.seed, "basis": basis,
              "criteria": {k: {"collision_weight": w, "collision_budget": b}
                           for k, (w, b) in criteria.items()},
              "default_weights": {f"{r}/{p}": float(w) for (r, p), w in
                                  df[df.criterion == DEFAULT].set_index(["road", "policy"])
                                  .collision_weight.dropna().items()},
              "tolerances": {"off_paved": OFF_PAVED_TOL,
                                                   "collisions": COLLISION_TOL},
              "thesis": summary(df[df.road.isin(tn)], crits) if tn else None,
              "random": summary(df[~df.road.isin(tn)], crits) if len(rand) else None,
              "seconds": {"state_mean": round(float(df[df.policy == "composite-gpi"]
                                                    .seconds.mean()), 3),
                          "oracle_mean": round(float(df[(df.policy == "optimal")
                                                        & (df.criterion != "lex-exact")]
                                                     .seconds.mean()), 3),
                          "total": round(time.time() - t0, 1)}}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
