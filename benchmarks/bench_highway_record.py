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

``record_over_env_cpu`` is the median over repeats of the ratio of their CPU times (1.0 =
highway-env's own speed; ``_wall``: the wall clock, which other work on the machine disturbs).
Every path builds its env (``make_env``) inside the timing.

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

    def timed(fn) -> tuple[float, float]:
        """(wall, CPU) seconds of ``fn()``: the CPU time of this process is less disturbed by
        other work on a shared machine than the wall clock."""
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        return time.perf_counter() - w0, time.process_time() - c0

    def run_env() -> None:
        # make_env is part of every path: the recording path builds its session the same way
        env = hw.make_env(road)
        env.reset(seed=env_seed)
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        env.close()

    def run_adapter() -> None:
        hw.drive_records(road, policy, steps, 0)

    def run_record() -> None:
        record(road, RecordConfig(episodes=1, steps=steps, seed=0, keys=keys))

    wall: dict[str, list[float]] = {"env": [], "adapter": [], "record": []}
    cpu: dict[str, list[float]] = {"env": [], "adapter": [], "record": []}
    run_record()  # warm-up: pygame and highway-env's first imports
    for _ in range(repeats):
        for name, fn in (("env", run_env), ("record", run_record), ("adapter", run_adapter)):
            w, c = timed(fn)
            wall[name].append(w)
            cpu[name].append(c)

    def ratio(times, a, b) -> float:
        return round(statistics.median(x / y for x, y in zip(times[a], times[b], strict=True)),
                     3)

    print(json.dumps({
        "benchmark": "highway_record", "road": args.road, "steps": steps, "repeats": repeats,
        "wall_seconds": {k: [round(x, 3) for x in v] for k, v in wall.items()},
        "cpu_seconds": {k: [round(x, 3) for x in v] for k, v in cpu.items()},
        "steps_per_cpu_second": {k: round(steps / statistics.median(v), 1)
                                 for k, v in cpu.items()},
        "record_over_env_wall": ratio(wall, "record", "env"),
        "record_over_env_cpu": ratio(cpu, "record", "env"),
        "record_over_adapter_cpu": ratio(cpu, "record", "adapter"),
        "load": os.getloadavg(), "platform": platform.platform(),
    }))


if __name__ == "__main__":
    main()
