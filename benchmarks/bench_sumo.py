"""SUMO backend speed: bare ``simulationStep`` against the adapter's decision step, and the cost
of an episode reset (``simulation.load``). Prints one JSON object.

- ``bare_steps_per_s``: libsumo simulation steps per second with the adapter's own traffic
  (time spent inside the compiled step, ``libsumo._libsumo.simulation_step``, during the
  adapter's drives, same run);
- ``bare_loop_steps_per_s``: a loop of nothing but that step on episodes holding the
  adapter's traffic (``bare_loop_cars`` vehicles on average besides the ego, the parked cars
  of the pool edge included), for reference;
- ``adapter_steps_per_s``: full decisions per second of ``drive_records`` (observation,
  discretiser, policy draw, lane move, arrivals, step, collision latch);
- ``slowdown``: bare / adapter in wall time (target: at most 1.5); ``slowdown_cpu`` the same in
  this thread's CPU time (libsumo runs in-process), the figure to read on a loaded machine,
  where the wall clock also counts the time other processes hold the core (``load_1min``
  before and after the drives). The adapter is timed on a drive with nothing wrapped, the
  bare stepping on the same drive again (same seed, the same SUMO work) with
  ``simulationStep`` timed (``--repeats`` drives of each, alternately, the fastest kept),
  its CPU figure less the timer's own cost (``timer_cost_us``, measured on a timed call of
  nothing: ``thread_time`` is a system call, microseconds on a loaded machine);
  ``slowdown_step_timed`` / ``slowdown_cpu_step_timed`` are the figures of earlier versions
  of this script: the adapter timed on the drive whose steps were timed, the timer's whole
  cost counted as lanegame's (and part of it as the step's);
- ``per_step_us`` / ``per_step_cpu_us``: where a decision's time goes (one more drive with
  every compiled libsumo call timed; CPU figures less the timers' cost):
  ``simulationStep``, the other libsumo calls (vehicle add/remove/moveTo/getters, the
  collision list) and lanegame's own Python (drive loop, discretiser, arrivals, records;
  libsumo's Python wrappers of the calls count here);
- ``cars_created``: SUMO vehicles the drive added (passed cars are recycled, so about the
  most that were on the road at once);
- ``reset_ms``: mean wall time of ``SumoSession.reset`` (load + ego insertion), milliseconds.

With ``--compare``, also ``grid_vs_sumo``: per-step off-paved and collision rates of the
expert and the random policy on R1, R3 and road6, exact on the grid (``finite_horizon`` of a
``--compare-steps`` drive) and measured in SUMO (two drives, seeds 0 and 1, with 95%
half-widths).

Usage: ``python benchmarks/bench_sumo.py [--road road6] [--steps 2000] [--resets 20]
[--repeats 3] [--compare [--compare-steps 1000]] [--smoke]``; ``--smoke`` drives 30 steps and
two resets (seconds) to check that the script works.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from lanegame.adapters import sumo as S
from lanegame.grid.model import RoadModel
from lanegame.grid.simulator import expert_policy
from lanegame.grid.space import car_space, uniform_policy
from lanegame.road import off_paved
from lanegame.scenarios import load_road


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--road", default="road6")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--resets", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3,
                    help="drives of each timing kind; the fastest is kept")
    ap.add_argument("--compare", action="store_true")
    ap.add_argument("--compare-steps", type=int, default=1000)
    ap.add_argument("--smoke", action="store_true", help="tiny budget: check the script runs")
    args = ap.parse_args()
    if args.smoke:
        args.steps, args.resets, args.compare, args.repeats = 30, 2, False, 1
    road = load_road(args.road)
    policy = expert_policy(road.terrain, road.region_length)
    traci = S.libsumo_module()
    S.drive_records(road, policy, 50, seed=0)  # warm up: start SUMO, build the net

    # adapter drives, timing simulationStep (and, in a second drive, the other SUMO calls)
    # inside them, in wall time and in this thread's CPU time (libsumo runs in-process, in
    # this thread): on a loaded machine the wall clock also counts the time other processes
    # hold the core, the CPU clock does not
    clock = {"t": 0.0, "c": 0.0, "n": 0, "other_t": 0.0, "other_c": 0.0, "other_n": 0}
    c_api = traci._libsumo  # the compiled functions the session binds at each reset
    real_step = c_api.simulation_step

    def timer(fn, key: str = ""):
        def call(*a, **k):
            # the CPU clock outside the wall clock: the wall window holds only perf_counter
            c0 = time.thread_time()
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                t1 = time.perf_counter()
                clock[key + "c"] += time.thread_time() - c0
                clock[key + "t"] += t1 - t0
                clock[key + "n"] += 1
        return call

    timed_step = timer(real_step)

    def timed(fn):
        return timer(fn, "other_")

    # the timer's own CPU cost (thread_time is a system call: microseconds on a loaded
    # machine), from a timed call of nothing: what one timed call adds inside its CPU window
    # (``inside_c``, taken off the timed calls) and in all (``outer_c``, taken off lanegame's
    # share). The wall figures are not corrected: their window holds only perf_counter (a
    # fraction of a microsecond), and on a loaded machine a calibration of the wall clock
    # measures the other processes
    probe = timer(lambda *a: None)
    for k in clock:
        clock[k] = 0
    calls = 2000 if args.smoke else 20000
    t0, c0 = time.perf_counter(), time.thread_time()
    for _ in range(calls):
        probe(0.0)
    timer_cost = {"inside_t": clock["t"] / calls, "inside_c": clock["c"] / calls,
                  "outer_t": (time.perf_counter() - t0) / calls,
                  "outer_c": (time.thread_time() - c0) / calls}

    # libsumo's Python wrappers (traci.vehicle.add, ...) call these at call time
    patched = [(c_api, "vehicle_" + name) for name in (
        "add", "remove", "moveTo", "getLanePosition", "getLaneIndex", "getIDList",
        "setLaneChangeMode", "setMaxSpeed", "setPreviousSpeed", "getSecureGap", "getSpeed",
        "getDecel")]
    patched.append((c_api, "simulation_getCollidingVehiclesIDList"))
    originals = [(mod, name, getattr(mod, name)) for mod, name in patched]

    def adapter_drive(seed: int, timing: str) -> dict:
        """One drive; ``timing``: "none" (nothing wrapped: the adapter's own speed), "step"
        (simulationStep timed) or "all" (every SUMO call timed)."""
        for k in clock:
            clock[k] = 0
        if timing != "none":
            c_api.simulation_step = timed_step
        if timing == "all":
            for mod, name, fn in originals:
                setattr(mod, name, timed(fn))
        try:
            t0, c0 = time.perf_counter(), time.thread_time()
            rec = S.drive_records(road, policy, args.steps, seed=seed)
            c, t = time.thread_time() - c0, time.perf_counter() - t0
        finally:
            c_api.simulation_step = real_step
            for mod, name, fn in originals:
                setattr(mod, name, fn)
        created = len(getattr(S.session(road), "_slot", ()))
        return {"wall": t, "cpu": c, "rec": rec, "created": created, **clock}

    load_before = os.getloadavg()[0]
    # the same drive (same seed: SUMO does the same work in each) unwrapped for the adapter's
    # speed (a timer around every step would add its own cost to it) and with simulationStep
    # timed for the bare stepping, --repeats times each, alternately; the fastest of each
    # kind is kept (other processes only ever add time); then once with every SUMO call
    # timed for the split
    owns, runs = [], []
    for _ in range(args.repeats):
        owns.append(adapter_drive(1, "none"))
        runs.append(adapter_drive(1, "step"))
    own = min(owns, key=lambda r: r["cpu"])
    own["wall"] = min(r["wall"] for r in owns)
    run = min(runs, key=lambda r: r["c"])
    run_wall = min(runs, key=lambda r: r["t"])
    run["t"], run["wall"] = run_wall["t"], run_wall["wall"]
    parts = adapter_drive(1, "all")
    rec = own["rec"]
    bare_in_run = run["n"] / run["t"]
    bare_in_run_cpu = run["n"] / (run["c"] - run["n"] * timer_cost["inside_c"])
    adapter = args.steps / own["wall"]
    adapter_cpu = args.steps / own["cpu"]
    # the figures of earlier versions of this script: the speed of the drive whose steps
    # were timed (the timer's own cost counted as the adapter's, and partly as the step's)
    timed_adapter, timed_adapter_cpu = args.steps / run["wall"], args.steps / run["cpu"]
    timed_bare, timed_bare_cpu = run["n"] / run["t"], run["n"] / run["c"]

    # a bare loop: episodes with the adapter's traffic (50 adapter steps), then nothing but
    # simulationStep for 100 steps (before the ego reaches the end of the driving edge)
    s = S.session(road)
    bare_t, bare_n, cars = 0.0, 0, []
    while bare_n < args.steps:
        s.reset(seed=2 + bare_n)
        for _ in range(50):
            s.advance(1)
        cars.append(len(traci.vehicle.getIDList()) - 1)
        t0 = time.perf_counter()
        for _ in range(100):
            real_step(0.0)
        bare_t += time.perf_counter() - t0
        bare_n += 100
    bare_loop = bare_n / bare_t

    # resets
    times = []
    for i in range(args.resets):
        t0 = time.perf_counter()
        s.reset(seed=100 + i)
        times.append(time.perf_counter() - t0)

    result = {
        "benchmark": "sumo",
        "smoke": args.smoke,
        "road": road.name,
        "steps": args.steps,
        "bare_steps_per_s": round(bare_in_run, 1),
        "bare_loop_steps_per_s": round(bare_loop, 1),
        "bare_loop_cars": round(float(np.mean(cars)), 2),
        "adapter_steps_per_s": round(adapter, 1),
        "slowdown": round(bare_in_run / adapter, 3),
        "bare_steps_per_cpu_s": round(bare_in_run_cpu, 1),
        "adapter_steps_per_cpu_s": round(adapter_cpu, 1),
        "slowdown_cpu": round(bare_in_run_cpu / adapter_cpu, 3),
        "slowdown_step_timed": round(timed_bare / timed_adapter, 3),
        "slowdown_cpu_step_timed": round(timed_bare_cpu / timed_adapter_cpu, 3),
        "per_step_us": _split(parts, args.steps, "t", "wall", timer_cost),
        "per_step_cpu_us": _split(parts, args.steps, "c", "cpu", timer_cost),
        "timer_cost_us": {k: round(1e6 * v, 2) for k, v in timer_cost.items()},
        "load_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "slowdown_vs_bare_loop": round(bare_loop / adapter, 3),
        "target_slowdown": 1.5,
        "cars_created": own["created"],
        "reset_ms": round(1000 * float(np.mean(times)), 2),
        "reset_ms_max": round(1000 * float(np.max(times)), 2),
        "collision_rate": float(rec.collision.mean()),
        "off_paved_rate": float(off_paved(rec.terrain).mean()),
    }
    if args.compare:
        result["grid_vs_sumo"] = compare(args.compare_steps)
    print(json.dumps(result))


def _split(run: dict, steps: int, key: str, total: str, cost: dict) -> dict:
    """Per decision [us]: simulationStep, the other libsumo calls, lanegame's own Python, and
    the total; CPU figures without the timer's own cost (``cost``: per timed call, inside its
    window and in all)."""
    inside, outer = (cost["inside_c"], cost["outer_c"]) if key == "c" else (0.0, 0.0)
    step = run[key] - run["n"] * inside
    other = run["other_" + key] - run["other_n"] * inside
    whole = run[total] - (run["n"] + run["other_n"]) * outer
    return {"simulationStep": round(1e6 * step / steps, 1),
            "other_sumo_calls": round(1e6 * other / steps, 1),
            "lanegame": round(1e6 * (whole - step - other) / steps, 1),
            "total": round(1e6 * whole / steps, 1)}


def _rate(x: np.ndarray) -> tuple[float, float]:
    m = float(x.mean())
    return round(m, 4), round(1.96 * float(np.sqrt(m * (1 - m) / x.size)), 4)


def compare(steps: int) -> list[dict]:
    rows = []
    for name in ("R1", "R3", "road6"):
        road = load_road(name)
        model = RoadModel.from_road(road)
        C = car_space(road.lanes, road.region_length).size
        for pname, pol in (("expert", expert_policy(road.terrain, road.region_length)),
                           ("random", uniform_policy(road.lanes, road.rows, C))):
            exact = model.finite_horizon(pol, steps)
            recs = [S.drive_records(road, pol, steps, seed) for seed in (0, 1)]
            off, off_hw = _rate(np.concatenate([off_paved(r.terrain)[:, 0] for r in recs]))
            col, col_hw = _rate(np.concatenate([r.collision[:, 0] for r in recs]))
            rows.append({"road": name, "policy": pname,
                         "grid_off_paved": round(float(exact["off_paved"]), 4),
                         "sumo_off_paved": off, "sumo_off_paved_hw95": off_hw,
                         "grid_collisions": round(float(exact["collisions"]), 4),
                         "sumo_collisions": col, "sumo_collisions_hw95": col_hw})
    return rows


if __name__ == "__main__":
    main()
