"""Benchmark of the highway-env backend; prints one JSON object.

- raw ``highway-fast-v0`` steps/s: its defaults (3 lanes, 20 cars, Kinematics observation)
  and with 5 lanes and 20 cars (a reference of about 45 steps/s), random lateral actions;
- the adapter (``lanegame/TerrainHighway-v0`` on ``--road``) with the cheap grid observation
  and with highway-env's Kinematics observation, driven by the expert through the
  discretiser (``drive`` loop, policy sampling included);
- the adapter's overhead in the same run: the time spent in lanegame's own code per step
  (traffic maintenance incl. creating the new cars, the observation type's ``observe``
  with the discretiser, features, reward, info and termination tests, the drive loop)
  relative to the highway-env work of the same steps (simulation, collision checks,
  observation), and relative to one raw highway-fast step; in wall time and (``_cpu``) in this
  thread's CPU time, the figure to read on a loaded machine (``load_1min`` before and after).
  Target: at most 10%.

Usage: python benchmarks/bench_highway.py [--steps 1500] [--road road6] [--smoke]
       python benchmarks/bench_highway.py --transfer --steps 1000 [--mobil]

``--smoke`` drives 30 steps of each kind (seconds) to check that the script works.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import time
import warnings

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
warnings.filterwarnings("ignore")


def raw_sps(steps: int, lanes: int | None, cars: int | None, seed: int = 0) -> float:
    import gymnasium as gym

    importlib.import_module("highway_env")  # registers highway-fast-v0 with gymnasium
    cfg = {}
    if lanes is not None:
        cfg["lanes_count"] = lanes
    if cars is not None:
        cfg["vehicles_count"] = cars
    env = gym.make("highway-fast-v0", config=cfg).unwrapped
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(int(rng.integers(3)))  # LANE_LEFT / IDLE / LANE_RIGHT
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


class _Timer:
    """Wall (``total``) and this thread's CPU time (``cpu``) spent inside wrapped calls."""

    def __init__(self):
        self.total = 0.0
        self.cpu = 0.0

    def wrap(self, fn):
        def timed(*a, **k):
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                return fn(*a, **k)
            finally:
                self.cpu += time.thread_time() - c0
                self.total += time.perf_counter() - t0
        return timed


def adapter_run(road, steps: int, observation: str, seed: int = 0) -> dict:
    from lanegame.adapters import highway as hw
    from lanegame.adapters.base import drive
    from lanegame.grid import expert_policy

    policy = expert_policy(road.terrain, road.region_length)
    env = hw.make_env(road, hw.HighwayOptions(observation=observation))
    lg, step_t = _Timer(), _Timer()
    # lanegame's own work inside env.step (none of these call each other): the traffic
    # (arrivals, new cars, removals), the observation type's observe (the grid state and
    # its array), the features, reward and info, the termination tests
    for name in ("_maintain_traffic", "_info", "_reward", "_is_terminated", "_is_truncated"):
        setattr(env, name, lg.wrap(getattr(env, name)))
    env.observation_type.observe = lg.wrap(env.observation_type.observe)
    env.step = step_t.wrap(env.step)
    backend = hw.HighwaySession(env)
    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.thread_time()
    rec = drive(backend, policy, road.terrain, road.region_length, steps, seed)
    total, cpu = time.perf_counter() - t0, time.thread_time() - c0
    loop = total - step_t.total  # the drive loop: discretiser -> config, policy, records
    lanegame = lg.total + loop
    highway = total - lanegame
    lanegame_cpu = lg.cpu + cpu - step_t.cpu
    highway_cpu = cpu - lanegame_cpu
    return {"steps_per_s": steps / total, "collisions_per_step": float(rec.collision.mean()),
            "lanegame_ms_per_step": 1e3 * lanegame / steps,
            "highway_env_ms_per_step": 1e3 * highway / steps,
            "overhead_vs_own_highway_env_work": lanegame / highway,
            "lanegame_cpu_ms_per_step": 1e3 * lanegame_cpu / steps,
            "highway_env_cpu_ms_per_step": 1e3 * highway_cpu / steps,
            "overhead_cpu_vs_own_highway_env_work": lanegame_cpu / highway_cpu,
            "load_1min": [round(load, 2), round(os.getloadavg()[0], 2)]}


def transfer_figures(roads, steps: int, episodes: int, horizon: int, seed: int = 0,
                     mobil: bool = False) -> dict:
    """Grid vs highway-env per-step off-paved and collision rates (expert and random policy,
    ``steps`` decisions in highway-env; the grid's exact long-run rates) and the gap between
    the grid's exact discounted feature expectations of the expert and highway-env's Monte
    Carlo estimate (``episodes`` episodes of ``horizon`` decisions, 95% half-width)."""
    from lanegame.adapters import highway as hw
    from lanegame.grid import RoadModel, car_space, expert_policy, uniform_policy
    from lanegame.road import off_paved
    from lanegame.scenarios import load_road

    opts = hw.HighwayOptions(mobil=mobil)
    out = {}
    for name in roads:
        road = load_road(name)
        model = RoadModel.from_road(road)
        pols = {"expert": expert_policy(road.terrain, road.region_length),
                "random": uniform_policy(road.lanes, road.region_length,
                                         car_space(road.lanes, road.region_length).size)}
        row = {}
        for pname, pol in pols.items():
            exact = model.long_run_rates(pol)
            rec = hw.drive_records(road, pol, steps, seed, opts)
            row[pname] = {"grid_off_paved": exact["off_paved"],
                          "grid_collisions": exact["collisions"],
                          "highway_off_paved": float(np.mean(off_paved(rec.terrain))),
                          "highway_collisions": float(rec.collision.mean())}
        # the grid's exact expectation of the same truncated drive (horizon decisions)
        mu_grid = np.asarray(model.finite_horizon(pols["expert"], horizon)["features"])
        demos = hw.demo_features(road, pols["expert"], episodes, horizon, seed + 1, opts)
        mu_hw = demos.mean(axis=0)
        half = 1.96 * demos.std(axis=0, ddof=1) / np.sqrt(episodes)
        row["expert_mu_grid"] = mu_grid.tolist()
        row["expert_mu_highway"] = mu_hw.tolist()
        row["expert_mu_highway_halfwidth"] = half.tolist()
        row["expert_mu_max_abs_gap"] = float(np.max(np.abs(mu_hw - mu_grid)))
        row["expert_mu_gap_over_halfwidth"] = (np.abs(mu_hw - mu_grid)
                                               / np.maximum(half, 1e-12)).tolist()
        out[name] = row
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--road", default="road6")
    ap.add_argument("--transfer", action="store_true",
                    help="print only the grid-vs-highway transfer figures")
    ap.add_argument("--mobil", action="store_true", help="transfer figures with MOBIL traffic")
    ap.add_argument("--smoke", action="store_true", help="tiny budget: check the script runs")
    args = ap.parse_args()
    if args.smoke:
        args.steps, args.transfer = 30, False
    if args.transfer:
        print(json.dumps({"benchmark": "highway_transfer", "mobil": args.mobil,
                          "steps": args.steps, "episodes": 40, "horizon": 700,
                          "roads": transfer_figures(["R1", "R3", "road6"], args.steps, 40, 700,
                                                    mobil=args.mobil)}, indent=1))
        return
    import highway_env

    from lanegame.scenarios import load_road

    road = load_road(args.road)
    out = {"benchmark": "highway", "smoke": args.smoke, "road": road.name, "steps": args.steps,
           "highway_env": highway_env.__version__, "python": platform.python_version(),
           "cpu_count": os.cpu_count()}
    out["raw_highway_fast_default_steps_per_s"] = raw_sps(args.steps, None, None)
    out["raw_highway_fast_5lanes_20cars_steps_per_s"] = raw_sps(args.steps, 5, 20)
    grid = adapter_run(road, args.steps, "grid")
    kin = adapter_run(road, args.steps, "kinematics")
    out["adapter_grid_obs"] = grid
    out["adapter_kinematics_obs"] = kin
    raw5 = out["raw_highway_fast_5lanes_20cars_steps_per_s"]
    out["adapter_grid_obs_speedup_vs_raw_5lanes_20cars"] = grid["steps_per_s"] / raw5
    # lanegame's per-step work against a raw highway-fast step (same run)
    out["overhead_vs_raw_highway_fast_step"] = (
        grid["lanegame_ms_per_step"] / 1e3 * out["raw_highway_fast_default_steps_per_s"])
    out["overhead_target"] = 0.10
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
