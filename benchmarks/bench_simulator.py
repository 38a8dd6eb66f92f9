"""Batched simulator steps per second against the one-step-at-a-time reference loop
(``reference_loop.py``), measured in the same run (target: at least 50x).

Prints one JSON object. Usage: ``python benchmarks/bench_simulator.py [--road road11]
[--smoke]``; ``--smoke`` runs a tiny budget (seconds) to check that the script works, its
figures mean nothing.
A step is one episode-step; the rate is episodes x steps / wall-clock seconds (best of
``--repeats``). Both drive the expert's table; the mean discounted features of both and the
exact ones are printed as a sanity check (the reference's sample is small).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from reference_loop import reference_drive

from lanegame.grid.model import RoadModel
from lanegame.grid.simulator import expert_policy, simulate_road
from lanegame.scenarios import load_road


def best_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--road", default="road11")
    ap.add_argument("--episodes", type=int, default=2000)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--ref-episodes", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--smoke", action="store_true", help="tiny budget: check the script runs")
    args = ap.parse_args()
    if args.smoke:
        args.episodes, args.steps, args.ref_episodes, args.repeats = 20, 20, 2, 1

    road = load_road(args.road)
    policy = expert_policy(road.terrain, road.region_length)
    E, T, Er = args.episodes, args.steps, args.ref_episodes
    simulate_road(road, policy, 10, 10, np.random.default_rng(0))  # warm up caches

    batched = {}

    def run_batched(record=False):
        batched[record] = simulate_road(road, policy, E, T, np.random.default_rng(1),
                                        record=record)

    t_batch = best_time(run_batched, args.repeats)
    t_batch_rec = best_time(lambda: run_batched(True), 1)
    ref = {}

    def run_ref():
        ref["f"] = reference_drive(road.terrain, road.region_length, road.spawn_probability,
                                   road.lane_weights, policy, Er, T, np.random.default_rng(2))

    t_ref = best_time(run_ref, args.repeats)
    rate_batch = E * T / t_batch
    rate_ref = Er * T / t_ref
    mu_exact = RoadModel.from_road(road).finite_horizon(policy, T)["features"]
    result = {
        "benchmark": "simulator",
        "smoke": args.smoke,
        "road": road.name,
        "policy": "expert",
        "batched": {"episodes": E, "steps": T, "seconds": round(t_batch, 4),
                    "steps_per_s": round(rate_batch),
                    "steps_per_s_with_records": round(E * T / t_batch_rec)},
        "reference_loop": {"episodes": Er, "steps": T, "seconds": round(t_ref, 4),
                           "steps_per_s": round(rate_ref)},
        "speedup": round(rate_batch / rate_ref, 1),
        "target_speedup": 50,
        "meets_target": bool(rate_batch / rate_ref >= 50),
        "mean_features": {"batched": np.round(batched[False].features.mean(0), 3).tolist(),
                          "reference_loop": np.round(ref["f"].mean(0), 3).tolist(),
                          "exact": np.round(mu_exact, 3).tolist()},
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
