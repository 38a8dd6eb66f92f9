"""Phase 1 learning benchmarks; prints one JSON object.

    python benchmarks/bench_learning.py [--road R3] [--roads R1,...,R8] [--workers 2]
        [--mc-iterations 10] [--mc-episodes 100] [--mc-steps 100] [--mc-epsilon 0.01]
        [--mc-batch 1] [--convergence] [--lpal-seeds N] [--skip-one] [--skip-all] [--skip-mc]
        [--iterations 100] [--smoke]

- ``mwal_exact_one_road``: exact MWAL, T = ``--iterations`` (100), on one basis road
  (target < 10 s);
- ``mwal_exact_all``: the same on all eight basis roads in a process pool (target < 60 s);
- ``lpal_one_road``: LPAL (column generation) on one basis road;
- ``mc_mwal``: MWAL with Monte Carlo best responses with the thesis's settings (100 episodes
  of 100 steps, epsilon 0.01) per road, for ``--mc-iterations`` iterations (default 10, to
  finish in minutes; the thesis's T = 100 takes ~10x as long), its game value and gap to
  exact MWAL at the same T;
- ``--convergence``: per road, v* and the MWAL gap at T = 100 and 1,000 for the thesis and
  the tuned step sizes beside the regret bound in feature units.
- ``--lpal-seeds N``: per road, the long-run equal-weights reward per step of the LPAL and
  MWAL apprentices beside the expert's, with the exact mu_E and with mu_E estimated as
  ``lanegame basis --seed s`` estimates it (seeds 0..N-1, same demonstrations), and the
  seeds where an apprentice scores below the expert's minus 0.01 (the Phase 1 long-run
  criterion of docs/pipeline.md, "Phase 1").
- ``--smoke``: R1 only, T = 3, one Monte Carlo iteration of 2 episodes, one worker: seconds,
  to check that the script works (the figures mean nothing).
mu_E is the expert's exact feature expectations here (no demonstration noise), so v* >= 0,
except in ``--lpal-seeds``.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from lanegame.grid import RoadModel, expert_policy
from lanegame.learning import MCConfig, MCResponder, game_value, lpal, mwal, mwal_regret_bound
from lanegame.pipeline.basis import GridSampler
from lanegame.scenarios import load_road


def _setup(name):
    road = load_road(name)
    model = RoadModel.from_road(road)
    expert = expert_policy(road.terrain, road.region_length)
    return road, model, model.feature_expectations(expert)


def mwal_one(name, T=100, step="thesis"):
    _, model, mu_E = _setup(name)
    t0 = time.perf_counter()
    res = mwal(model, mu_E, T, step_size=step)
    return {"road": name, "T": T, "step_size": step,
            "seconds": round(time.perf_counter() - t0, 3), "evaluations": res.evaluations,
            "game_value": game_value(res.mu, mu_E)}


def lpal_one(name):
    _, model, mu_E = _setup(name)
    t0 = time.perf_counter()
    lp = lpal(model, mu_E)
    return {"road": name, "seconds": round(time.perf_counter() - t0, 3), "v_star": lp.value,
            "upper": lp.upper, "status": lp.status}


def mc_one(name, T, cfg: MCConfig, seed=0):
    road, model, mu_E = _setup(name)
    resp = MCResponder(GridSampler(road, model.gamma), model.shape, model.gamma, cfg,
                       np.random.default_rng(seed))
    t0 = time.perf_counter()
    res = mwal(model, mu_E, T, resp)
    seconds = time.perf_counter() - t0
    exact = mwal(model, mu_E, T)
    v = lpal(model, mu_E).value
    return {"road": name, "T": T, "seconds": round(seconds, 2),
            "seconds_per_iteration": round(seconds / T, 3),
            "game_value": game_value(res.mu, mu_E),
            "exact_game_value": game_value(exact.mu, mu_E), "v_star": v,
            "gap_to_exact": game_value(exact.mu, mu_E) - game_value(res.mu, mu_E),
            "equal_weights_reward": model.long_run_rates(res.policy)["reward"],
            "exact_equal_weights_reward": model.long_run_rates(exact.policy)["reward"]}


def convergence_one(name):
    _, model, mu_E = _setup(name)
    v = lpal(model, mu_E).value
    out = {"road": name, "v_star": v}
    for step in ("thesis", "tuned"):
        for T in (100, 1000):
            res = mwal(model, mu_E, T, step_size=step)
            out[f"gap_{step}_T{T}"] = v - game_value(res.mu, mu_E)
    out["bound_T100"] = mwal_regret_bound(model.n_features, 100, model.gamma)
    out["bound_T1000"] = mwal_regret_bound(model.n_features, 1000, model.gamma)
    return out


def long_run_one(name, seeds: int):
    from lanegame.pipeline.basis import BasisConfig, demonstrations
    from lanegame.scenarios import resolve_roads

    road, model, mu_exact = _setup(name)
    expert = expert_policy(road.terrain, road.region_length)
    basis = [r.name for r in resolve_roads(["basis"])]
    ref = model.long_run_rates(expert)["reward"]

    def rewards(mu_E):
        return {"lpal": model.long_run_rates(lpal(model, mu_E).policy)["reward"],
                "mwal": model.long_run_rates(mwal(model, mu_E, 100).policy)["reward"]}

    out = {"road": name, "expert_reward": ref, "exact_mu_E": rewards(mu_exact),
           "seeds": {}, "below_expert_minus_0.01": {"lpal": [], "mwal": []}}
    for s in range(seeds):
        # the road's child of SeedSequence(s) among the eight basis roads: lanegame basis --seed s
        rng = np.random.default_rng(np.random.SeedSequence(s).spawn(len(basis))[
            basis.index(name)])
        feats, _ = demonstrations(road, expert, BasisConfig(seed=s), rng)
        got = rewards(feats.mean(axis=0))
        out["seeds"][s] = got
        for who, r in got.items():
            if r < ref - 0.01:
                out["below_expert_minus_0.01"][who].append(s)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--road", default="R3")
    ap.add_argument("--roads", default="R1,R2,R3,R4,R5,R6,R7,R8")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--mc-iterations", type=int, default=10)
    ap.add_argument("--mc-episodes", type=int, default=100)
    ap.add_argument("--mc-steps", type=int, default=100)
    ap.add_argument("--mc-epsilon", type=float, default=0.01)
    ap.add_argument("--mc-batch", type=int, default=1, help="episodes per improvement")
    ap.add_argument("--mc-roads", default=None, help="roads for mc (default: --roads)")
    ap.add_argument("--convergence", action="store_true")
    ap.add_argument("--lpal-seeds", type=int, default=0, metavar="N",
                    help="long-run reward of LPAL/MWAL vs the expert over N demo seeds")
    ap.add_argument("--skip-all", action="store_true")
    ap.add_argument("--skip-mc", action="store_true")
    ap.add_argument("--skip-one", action="store_true")
    ap.add_argument("--iterations", type=int, default=100, help="MWAL's T (thesis 100)")
    ap.add_argument("--smoke", action="store_true", help="tiny budget: check the script runs")
    args = ap.parse_args()
    mu_episodes, mu_steps = 100, 2500  # MCConfig's defaults
    if args.smoke:
        args.road, args.roads, args.workers, args.iterations = "R1", "R1", 1, 3
        args.mc_iterations, args.mc_episodes, args.mc_steps = 1, 2, 10
        args.convergence, args.lpal_seeds = False, 0
        mu_episodes, mu_steps = 2, 50
    roads = args.roads.split(",")
    T = args.iterations
    out: dict = {"smoke": args.smoke, "iterations": T}
    if not args.skip_one:
        out["mwal_exact_one_road"] = mwal_one(args.road, T)
        out["lpal_one_road"] = lpal_one(args.road)
    with ProcessPoolExecutor(args.workers) as pool:
        if not args.skip_all:
            t0 = time.perf_counter()
            per = list(pool.map(mwal_one, roads, [T] * len(roads)))
            out["mwal_exact_all"] = {"seconds": round(time.perf_counter() - t0, 2),
                                     "workers": args.workers, "roads": per}
        if not args.skip_mc:
            cfg = MCConfig(args.mc_episodes, args.mc_steps, args.mc_epsilon, args.mc_batch,
                           mu_episodes, mu_steps)
            mc_roads = (args.mc_roads or args.roads).split(",")
            out["mc_mwal"] = {"config": cfg.__dict__, "roads": list(pool.map(
                mc_one, mc_roads, [args.mc_iterations] * len(mc_roads),
                [cfg] * len(mc_roads)))}
        if args.convergence:
            out["convergence"] = list(pool.map(convergence_one, roads))
        if args.lpal_seeds:
            out["long_run_reward"] = list(pool.map(long_run_one, roads,
                                                   [args.lpal_seeds] * len(roads)))
    print(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
