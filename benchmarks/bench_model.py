"""Building the exact model of road11 (45 rows) from scratch, and one Bellman backup on it
(targets: build < 0.5 s, < 200 MiB, backup < 5 ms; traffic nnz about 9,300).

Prints one JSON object. Usage: ``python benchmarks/bench_model.py [--road road11] [--smoke]``
(``--smoke``: basis road R1 and two repeats, seconds, to check that the script works).
The build clears the traffic-matrix and car-space caches first, and is measured once in wall
time (``time.perf_counter``) and once under ``tracemalloc`` (peak Python allocations); the
resident-set growth (``resource.getrusage`` maxrss delta) is taken over both. The backup is
``RoadModel.q_values(V, R)`` (the full Q array, as policy iteration's greedy step reads it) and
its maximum over the actions (the optimal backup) (median and best of ``--repeats``), checked
against the layer operator of :mod:`lanegame.grid.operators` (``back`` with one action's
blocks per action) and with a breakdown of its parts so that a slow backup can be traced;
``R`` is used both as ``RoadModel.reward`` returns it and as a C-contiguous copy. One exact
``evaluate`` and ``feature_expectations`` of the expert are timed too.
"""

from __future__ import annotations

import argparse
import json
import resource
import time
import tracemalloc

import numpy as np

import lanegame.grid.model as model_mod
from lanegame.grid import operators as ops
from lanegame.grid.model import RoadModel
from lanegame.grid.simulator import expert_policy
from lanegame.grid.space import car_space
from lanegame.scenarios import load_road


def clear_caches() -> None:
    model_mod._traffic_matrix_cached.cache_clear()
    car_space.cache_clear()


def timed(fn, repeats: int) -> dict:
    fn()  # warm up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return {"median_ms": round(1e3 * float(np.median(times)), 3),
            "best_ms": round(1e3 * min(times), 3)}


def one_take_backup(P, V, flat_idx, gamma, R):
    """The candidate faster backup: one gather straight into a C-contiguous (C, L, N, 3) array
    (``flat_idx[l, n, a] = next_lane[l, a] * N + next_row[n]``), then in-place scale and add."""
    C = V.shape[0]
    Q = np.take(P @ V.reshape(C, -1), flat_idx, axis=1)
    Q *= gamma
    Q += R
    return Q


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--road", default="road11")
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--smoke", action="store_true", help="tiny budget: check the script runs")
    args = ap.parse_args()
    if args.smoke:
        args.road, args.repeats = "R1", 2
    road = load_road(args.road)

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    clear_caches()
    t = time.perf_counter()
    model = RoadModel.from_road(road)
    build_s = time.perf_counter() - t
    clear_caches()
    tracemalloc.start()
    RoadModel.from_road(road)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

    C, L, N = model.shape
    V = np.random.default_rng(0).random(model.shape)
    R = model.reward(np.full(L + 1, 1.0 / (L + 1)))
    Rc = np.ascontiguousarray(R)
    P = model.traffic
    EV2 = P @ V.reshape(C, L * N)
    EV = EV2.reshape(C, L, N)[:, :, model.next_row]
    gathered = EV[:, model.next_lane, :].transpose(0, 1, 3, 2)
    flat_idx = model.next_lane[:, None, :] * N + model.next_row[None, :, None]  # (L, N, 3)
    np.testing.assert_allclose(one_take_backup(P, V, flat_idx, model.gamma, Rc),
                               model.q_values(V, R), rtol=1e-12)
    backup = timed(lambda: model.q_values(V, R), args.repeats)
    # Q checked against the layer operator: action a's column is R_a + gamma B_a V(next row),
    # B_a the operators' back with all of the policy's mass on a (every row at once)
    V_next = np.ascontiguousarray(V[:, :, model.next_row])
    for a in range(3):
        one_hot = np.zeros((3, C, L, N))
        one_hot[a] = 1.0
        np.testing.assert_allclose(model.q_values(V, R)[..., a],
                                   R[..., a] + model.gamma * ops.back(model, V_next, one_hot),
                                   rtol=1e-12)
    # the optimal backup (max over the actions)
    bellman = timed(lambda: model.q_values(V, R).max(-1), args.repeats)
    stay = np.zeros((3, C, L, N))
    stay[1] = 1.0
    profile = {
        "q_values_contiguous_R": timed(lambda: model.q_values(V, Rc), args.repeats),
        "sparse_product": timed(lambda: P @ V.reshape(C, L * N), args.repeats),
        "operators_back_stay": timed(lambda: ops.back(model, V_next, stay), args.repeats),
        "lane_gather_transposed": timed(
            lambda: EV[:, model.next_lane, :].transpose(0, 1, 3, 2), args.repeats),
        "add_R_as_returned": timed(lambda: R + model.gamma * gathered, args.repeats),
        "add_R_contiguous": timed(lambda: Rc + model.gamma * gathered, args.repeats),
        "alternative_one_take_inplace_contiguous_R": timed(
            lambda: one_take_backup(P, V, flat_idx, model.gamma, Rc), args.repeats),
        "reward_strides": list(R.strides),
    }

    expert = expert_policy(road.terrain, road.region_length)
    pi = model.table(expert)
    r_pi = (pi * R).sum(-1)
    evaluate = timed(lambda: model.evaluate(expert, r_pi), 3)
    fe = timed(lambda: model.feature_expectations(expert), 3)
    result = {
        "benchmark": "model",
        "smoke": args.smoke,
        "road": road.name,
        "shape_CLN": [C, L, N],
        "states": model.n_states,
        "traffic_nnz": int(P.nnz),
        "build_s": round(build_s, 4),
        "build_peak_tracemalloc_MiB": round(peak / 2**20, 2),
        "maxrss_delta_MiB": round((rss1 - rss0) / 1024, 2),
        "backup_bellman_max": bellman,
        "backup_q_values": backup,
        "evaluate_expert": evaluate,
        "feature_expectations_expert": fe,
        "targets": {"build_s": 0.5, "memory_MiB": 200, "backup_ms": 5},
        "meets_targets": {"build": build_s < 0.5, "memory": peak / 2**20 < 200,
                          "backup": bellman["median_ms"] < 5},
        "backup_profile": profile,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
