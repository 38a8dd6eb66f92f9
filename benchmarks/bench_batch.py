"""Wall time of ``lanegame batch`` with 1 and 2 workers; prints one JSON object.

    python benchmarks/bench_batch.py [--suite compare] [--full] [--workers 1,2] [--dask]
        [--smoke]

For each worker count: the wall seconds of ``lanegame batch SUITE [--quick]`` run as a
subprocess (what a user waits, process start-up included), tasks done/failed, the summed task
seconds from the manifest (the work itself) and the speed-up over the first worker count. Also
times a runner-only batch (kind ``grid-expert``, 16 small tasks) to show the runner's overhead.
``--smoke`` checks that the script works in seconds: one worker, a runner-only batch of two
tiny tasks, and no suite run (``runs`` is empty).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run(suite: str, out: Path, workers: int, quick: bool, dask: bool) -> dict:
    cmd = [sys.executable, "-m", "lanegame.cli", "batch", suite, "--out", str(out),
           "--workers", str(workers)]
    if quick:
        cmd.append("--quick")
    if dask:
        cmd += ["--executor", "dask"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    res = {"workers": workers, "wall_s": round(wall, 2), "exit": r.returncode}
    manifest = out / "manifest.json"
    if manifest.is_file():
        m = json.loads(manifest.read_text())
        res.update(tasks=m.get("tasks"), done=m.get("done"), failed=m.get("failed"),
                   task_seconds=m.get("task_seconds"))
    if r.returncode not in (0, 1):
        res["error"] = r.stderr.strip().splitlines()[-1:] if r.stderr else ""
    return res


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--suite", default="compare")
    ap.add_argument("--full", action="store_true", help="the suite's full budget, not --quick")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--dask", action="store_true", help="--executor dask (LocalCluster)")
    ap.add_argument("--smoke", action="store_true", help="tiny budget: check the script runs")
    args = ap.parse_args()
    if args.smoke:
        args.workers = "1"
    counts = [int(x) for x in args.workers.split(",")]
    out: dict = {"suite": args.suite, "quick": not args.full, "smoke": args.smoke,
                 "executor": "dask" if args.dask else "local"}
    roads, seeds, steps = ('["R1", "R2", "road6", "road9"]', "[0, 1, 2, 3]", 200)
    if args.smoke:
        roads, seeds, steps = '["R1", "R2"]', "[0]", 20
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        suite = tmp / "runner.toml"
        suite.write_text(f'name = "runner"\nbasis = ["R1"]\nroads = {roads}\n[batch]\n'
                         f'kind = "grid-expert"\nbackends = ["grid"]\nseeds = {seeds}\n'
                         f'[batch.settings]\nsteps = {steps}\nreplicates = 2\n')
        out["runner_only"] = [run(str(suite), tmp / f"r{w}", w, False, args.dask)
                              for w in counts]
        out["runs"] = [] if args.smoke else [
            run(args.suite, tmp / f"s{w}", w, not args.full, args.dask) for w in counts]
    base = out["runs"][0]["wall_s"] if out["runs"] else None
    for r in out["runs"]:
        r["speedup"] = round(base / r["wall_s"], 2) if base and r["wall_s"] else None
    print(json.dumps(out))


if __name__ == "__main__":
    main()
