"""Traffic modes' simulator cost: decisions per second of the expert's drive on a road under
every traffic mode of every simulator (lanegame.traffic), and the machine's load while
measuring. Prints one JSON object:

- ``steps_per_s``: ``{"highway": {"thesis": ..., "idm": ..., "mobil": ...}, "sumo": {"thesis":
  ..., "krauss": ..., "krauss-lc": ...}}``, full decisions per second of ``drive_records``;
- ``collision_rate``: the expert's collisions per step in the same drives (a sanity figure:
  richer traffic costs the grid's expert collisions);
- ``slowdown``: each mode's time per step over its simulator's ``thesis`` mode;
- ``load_1min``: ``os.getloadavg()[0]`` before and after (the numbers scale with it).

Usage: ``python benchmarks/bench_traffic.py [--road road6] [--steps 1000] [--smoke]``;
``--smoke`` drives 20 steps per mode (seconds).
"""

from __future__ import annotations

import argparse
import json
import os
import time

from lanegame.grid.simulator import expert_policy
from lanegame.scenarios import load_road
from lanegame.traffic import MODES, parse_traffic


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
    ap.add_argument("--road", default="road6")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--smoke", action="store_true", help="20 steps per mode")
    args = ap.parse_args()
    steps = 20 if args.smoke else args.steps
    road = load_road(args.road)
    policy = expert_policy(road.terrain, road.region_length)
    load = [os.getloadavg()[0]]
    speed: dict = {}
    coll: dict = {}
    for backend in ("highway", "sumo"):
        import importlib

        adapter = importlib.import_module(f"lanegame.adapters.{backend}")
        for mode, (sims, *_rest) in MODES.items():
            if backend not in sims:
                continue
            options = adapter.traffic_options(parse_traffic(mode))
            adapter.drive_records(road, policy, 5, 0, options)  # warm-up (imports, first load)
            t = time.perf_counter()
            rec = adapter.drive_records(road, policy, steps, 1, options)
            dt = time.perf_counter() - t
            speed.setdefault(backend, {})[mode] = round(steps / dt, 1)
            coll.setdefault(backend, {})[mode] = round(float(rec.collision.mean()), 4)
    load.append(os.getloadavg()[0])
    slowdown = {b: {m: round(v["thesis"] / s, 2) for m, s in v.items()}
                for b, v in speed.items()}
    print(json.dumps({"road": road.name, "steps": steps, "steps_per_s": speed,
                      "collision_rate": coll, "slowdown": slowdown,
                      "load_1min": [round(x, 2) for x in load]}))


if __name__ == "__main__":
    main()
