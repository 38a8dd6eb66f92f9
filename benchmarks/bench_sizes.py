"""Reachable sizes of the exact model: lanes x region_length -> car configurations, peak
memory, and the seconds to build the model and to learn one basis road with MWAL.

Each size runs in a fresh subprocess (so its peak resident set, ``VmHWM``, is its own):
a one-region basis road of ``L`` lanes and ``D`` rows (paved centre, unpaved edges), the exact
model built (thesis 4.2; docs/model.md section 1, "the exact model"), then ``learn_road`` with
MWAL (thesis Algorithm 2) on a small budget (``--demos``, ``--iterations``). The estimate of
:mod:`lanegame.grid.size` is printed beside the measurement so the guard can be checked.

``build_s`` / ``learn_s`` are wall seconds, ``build_cpu_s`` / ``learn_cpu_s`` the process's CPU
seconds (all its threads): on a loaded machine the wall clock also counts the time other
processes hold the cores, so read the CPU figures there. Prints one JSON object.
Usage: ``python benchmarks/bench_sizes.py [--sizes 5x5,6x6] [--smoke]``
(``--smoke``: 3x3 and 4x4 only). The machine's load changes the times; say so when quoting.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

_CHILD = r"""
import json, sys, time
def own_peak_kib():
    # VmHWM, not ru_maxrss: ru_maxrss keeps the parent's peak across fork and exec
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
import numpy as np
from lanegame.road import Road
from lanegame.grid.model import RoadModel
from lanegame.grid.size import estimate
from lanegame.pipeline.basis import BasisConfig, learn_road

L, D, demos, iters = (int(v) for v in sys.argv[1:5])
terrain = np.full((D, L), 0.5)
terrain[:, 0] = terrain[:, -1] = -1.0
road = Road(name=f"L{L}xD{D}", terrain=terrain, region_length=D, spawn_probability=0.5)
est = estimate(L, D, D)
t, c = time.perf_counter(), time.process_time()
model = RoadModel.from_road(road)
build, build_cpu = time.perf_counter() - t, time.process_time() - c
t, c = time.perf_counter(), time.process_time()
learn_road(road, BasisConfig(demos=demos, demo_steps=700, iterations=iters, figures=False),
           np.random.SeedSequence(0))
learn, learn_cpu = time.perf_counter() - t, time.process_time() - c
print(json.dumps({"lanes": L, "region_length": D, "configurations": model.n_configs,
                  "states": model.n_states, "traffic_nnz": int(model.traffic.nnz),
                  "build_s": round(build, 2), "learn_s": round(learn, 2),
                  "build_cpu_s": round(build_cpu, 2), "learn_cpu_s": round(learn_cpu, 2),
                  "peak_rss_mib": round(own_peak_kib() / 1024, 1),
                  "estimate_mib": round(est.bytes / 2**20, 1),
                  "estimate_build_s": round(est.seconds, 2)}))
"""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="5x5,6x5,5x6,6x6,7x6,6x7,7x7",
                   help="LANESxREGION_LENGTH, comma-separated")
    p.add_argument("--demos", type=int, default=20)
    p.add_argument("--iterations", type=int, default=10)
    p.add_argument("--smoke", action="store_true")
    a = p.parse_args()
    sizes = "3x3,4x4" if a.smoke else a.sizes
    rows = []
    for item in sizes.split(","):
        L, D = (int(v) for v in item.lower().split("x"))
        out = subprocess.run([sys.executable, "-c", _CHILD, str(L), str(D), str(a.demos),
                              str(a.iterations)], capture_output=True, text=True, check=True)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), file=sys.stderr)
    print(json.dumps({"demos": a.demos, "iterations": a.iterations, "sizes": rows}))


if __name__ == "__main__":
    main()
