"""Benchmark of the recording path (``lanegame record --keys``); prints one JSON object.

The expert's actions on ``--road`` (highway-env, one episode of ``--steps`` decisions) are
written as a key file, then timed, alternately and ``--repeats`` times each in this process:

- ``env``: highway-env's own speed: ``TerrainHighwayEnv.step`` with those actions, nothing
  else (the simulator's work per decision);
- ``adapter``: the adapter's drive loop (``drive_records``) with the expert's policy
  (observation, discretiser, policy sampling);
- ``record``: :func:`lanegame.demos.record.record` with the key file (pygame's event queue
  under ``SDL_VIDEODRIVER=dummy``, highway-env's ``EventHandler``, the observation and the
  discretiser, the session's restarts), i.e. the recording path headless.

``record_over_env`` is the median ratio of their times (1.0 = highway-env's own speed).

Usage: python benchmarks/bench_highway_record.py [--steps 1500] [--road R3] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
import warnings

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
warnings.filterwarnings("ignore")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--road", default="R3")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--smoke", action="store_true")
    args = ap.parse_args()
    steps, repeats = (30, 1) if args.smoke else (args.steps, args.repeats)

    from lanegame.adapters import highway as hw
    from lanegame.demos.drive import DriveConfig, drive_demos, episode_seeds
    from lanegame.demos.record import RecordConfig, keys_from_actions, record
    from lanegame.grid import expert_policy
    from lanegame.scenarios import load_road

    road = load_road(args.road)
    expert = drive_demos(road, DriveConfig(backend="highway", episodes=1, steps=steps))
    actions = expert.action.tolist()
    keys = os.path.join(tempfile.mkdtemp(prefix="lanegame-bench-"), "keys.txt")
    with open(keys, "w") as fh:
        fh.write(keys_from_actions(actions))
    import numpy as np

    env_seed = int(np.random.default_rng([int(episode_seeds(0, 1)[0]), 1]).integers(2**31 - 1))
    policy = expert_policy(road.terrain, road.region_length)

    def run_env() -> float:
        env = hw.make_env(road)
        t0 = time.perf_counter()
        env.reset(seed=env_seed)
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        dt = time.perf_counter() - t0
        env.close()
        return dt

    def run_adapter() -> float:
        t0 = time.perf_counter()
        hw.drive_records(road, policy, steps, 0)
        return time.perf_counter() - t0

    def run_record() -> float:
        t0 = time.perf_counter()
        record(road, RecordConfig(episodes=1, steps=steps, seed=0, keys=keys))
        return time.perf_counter() - t0

    times: dict[str, list[float]] = {"env": [], "adapter": [], "record": []}
    run_record()  # warm-up: pygame and highway-env's first imports
    for _ in range(repeats):
        for name, fn in (("env", run_env), ("record", run_record), ("adapter", run_adapter)):
            times[name].append(fn())
    ratio = [r / e for r, e in zip(times["record"], times["env"], strict=True)]
    print(json.dumps({
        "benchmark": "highway_record", "road": args.road, "steps": steps, "repeats": repeats,
        "seconds": {k: [round(x, 3) for x in v] for k, v in times.items()},
        "steps_per_second": {k: round(steps / statistics.median(v), 1)
                             for k, v in times.items()},
        "record_over_env": round(statistics.median(ratio), 3),
        "record_over_adapter": round(statistics.median(times["record"])
                                     / statistics.median(times["adapter"]), 3),
        "load": os.getloadavg(), "platform": platform.platform(),
    }))


if __name__ == "__main__":
    main()
