"""The cost of each road's exact front of (off-paved, collisions) (docs/model.md section 5.7;
``lanegame.pipeline.front.exact_front``, what ``lanegame evaluate`` writes as front.csv):
per road its corners, the plans it took, its certified bound and its wall time, and the
total; beside it one equal-weights oracle plan of the same road (the optimal policy
``lanegame evaluate`` already computes), so the front's cost reads as a ratio.

Prints one JSON object. Usage: ``python benchmarks/bench_front.py [--roads road1 ...]
[--smoke]`` (default the thesis roads road1..road11; ``--smoke``: road2 alone, seconds, to
check that the script works). Wall time, ``time.perf_counter``; the model is built before
the clock starts.
"""

from __future__ import annotations

import argparse
import json
import os
import time

from lanegame.grid.model import RoadModel
from lanegame.learning.planning import optimal_policy
from lanegame.pipeline.front import exact_front
from lanegame.scenarios import load_road


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--roads", nargs="+", default=[f"road{i}" for i in range(1, 12)])
    ap.add_argument("--smoke", action="store_true", help="road2 alone (seconds)")
    args = ap.parse_args()
    roads = ["road2"] if args.smoke else args.roads
    out: dict = {"roads": {}, "load_before": os.getloadavg()[0]}
    total = oracle_total = 0.0
    for name in roads:
        model = RoadModel.from_road(load_road(name))
        t = time.perf_counter()
        optimal_policy(model)
        oracle = time.perf_counter() - t
        t = time.perf_counter()
        front = exact_front(model)
        seconds = time.perf_counter() - t
        total += seconds
        oracle_total += oracle
        out["roads"][name] = {"corners": int(len(front.corners)), "plans": front.plans,
                              "bound": front.bound, "seconds": round(seconds, 3),
                              "oracle_seconds": round(oracle, 3),
                              "ratio_to_oracle": round(seconds / oracle, 2) if oracle else None}
    out.update(total_seconds=round(total, 3), oracle_total_seconds=round(oracle_total, 3),
               load_after=os.getloadavg()[0])
    print(json.dumps(out))


if __name__ == "__main__":
    main()
