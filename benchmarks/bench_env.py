"""Steps per second of ``lanegame/GridRoad-v0``: the native vectorised environment (the id's
``vector_entry_point``) against gymnasium's ``SyncVectorEnv`` of the single environment, and
against the highway-env environment ``lanegame/TerrainHighway-v0``, in the same run (target:
the native one at least 100x ``SyncVectorEnv`` at N = 1,024).

Prints one JSON object. Usage: ``python benchmarks/bench_env.py [--road road6] [--envs 1024]
[--smoke]``; ``--smoke`` runs a tiny budget (seconds) to check that the script works, its
figures mean nothing. A step is one environment step (a vector step of N roads counts N);
every environment is built by ``gymnasium.make`` / ``gymnasium.make_vec`` as a user builds it
(wrappers included) and driven by uniformly random actions drawn from one generator per run.
Each rate is the best of ``--repeats`` timed runs of at least ``--seconds`` seconds each.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import lanegame
from lanegame.envs import GRID_ROAD_ID, TERRAIN_HIGHWAY_ID


def rate(step_fn, per_call: int, seconds: float, repeats: int) -> dict:
    """Best steps/s over ``repeats`` runs; each run calls ``step_fn`` until ``seconds`` pass
    (at least 3 calls)."""
    best = 0.0
    calls_done = 0
    for _ in range(repeats):
        calls = 0
        t0 = time.perf_counter()
        while True:
            step_fn()
            calls += 1
            elapsed = time.perf_counter() - t0
            if calls >= 3 and elapsed >= seconds:
                break
        best = max(best, calls * per_call / elapsed)
        calls_done += calls
    return {"steps_per_s": round(best), "timed_steps": calls_done * per_call}


def native_vector(road: str, n: int, seconds: float, repeats: int) -> dict:
    envs = gym.make_vec(GRID_ROAD_ID, num_envs=n, vectorization_mode="vector_entry_point",
                        road=road)
    envs.reset(seed=0)
    rng = np.random.default_rng(1)
    out = rate(lambda: envs.step(rng.integers(0, 3, size=n)), n, seconds, repeats)
    envs.close()
    return out


def sync_vector(road: str, n: int, seconds: float, repeats: int) -> dict:
    envs = gym.make_vec(GRID_ROAD_ID, num_envs=n, vectorization_mode="sync", road=road)
    envs.reset(seed=0)
    rng = np.random.default_rng(1)
    out = rate(lambda: envs.step(rng.integers(0, 3, size=n)), n, seconds, repeats)
    envs.close()
    return out


def _one_env(env, seconds: float, repeats: int) -> dict:
    """Steps per second of one environment under a uniform random agent (reset on episode end)."""
    env.reset(seed=0)
    rng = np.random.default_rng(1)

    def one():
        _obs, _r, term, trunc, _info = env.step(int(rng.integers(0, 3)))
        if term or trunc:
            env.reset()

    out = rate(one, 1, seconds, repeats)
    env.close()
    return out


def single(road: str, seconds: float, repeats: int) -> dict:
    return _one_env(gym.make(GRID_ROAD_ID, road=road), seconds, repeats)


def highway(road: str, seconds: float, repeats: int) -> dict:
    try:
        env = gym.make(TERRAIN_HIGHWAY_ID, road=road)
    except ImportError as exc:  # highway-env is an optional extra
        return {"error": f"highway-env not installed: {exc}"}
    return _one_env(env, seconds, repeats)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--road", default="road6")
    ap.add_argument("--envs", type=int, default=1024, help="N, the number of roads")
    ap.add_argument("--scaling", default="1,64,1024,8192",
                    help="comma-separated N for the native env's scaling figures")
    ap.add_argument("--seconds", type=float, default=2.0, help="minimum time per timed run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-highway", action="store_true", help="skip highway-env")
    ap.add_argument("--smoke", action="store_true", help="tiny budget: check the script runs")
    args = ap.parse_args()
    if args.smoke:
        args.envs, args.scaling, args.seconds, args.repeats = 16, "1,16", 0.05, 1
    n = args.envs
    sec, rep = args.seconds, args.repeats

    nat = native_vector(args.road, n, sec, rep)
    syn = sync_vector(args.road, n, sec, rep)
    one = single(args.road, sec, rep)
    hw = {"skipped": True} if args.no_highway else highway(args.road, sec, rep)
    scaling = {int(k): native_vector(args.road, int(k), sec / 2, 1)["steps_per_s"]
               for k in args.scaling.split(",") if k.strip()}
    speedup = nat["steps_per_s"] / max(syn["steps_per_s"], 1)
    result = {
        "benchmark": "env",
        "smoke": args.smoke,
        "road": args.road,
        "num_envs": n,
        "gymnasium": gym.__version__,
        "lanegame": lanegame.__version__,
        "native_vector": nat,
        "sync_vector": syn,
        "single_env": one,
        "highway_env": hw,
        "native_scaling_steps_per_s": scaling,
        "speedup_vs_sync": round(speedup, 1),
        "speedup_vs_highway": (round(nat["steps_per_s"] / hw["steps_per_s"])
                               if "steps_per_s" in hw else None),
        "target_speedup_vs_sync": 100,
        "meets_target": bool(speedup >= 100),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
