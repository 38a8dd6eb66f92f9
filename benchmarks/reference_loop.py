"""The reference for ``bench_simulator.py``: the thesis road driven one episode and one step at
a time in plain Python (the shape of thesis Appendix A ``simulate``), with per-step numpy
scalars for the random draws and the policy-table lookups.

Same dynamics as :func:`lanegame.grid.simulator.simulate` (docs/model.md section 1.2): cars move one
row nearer and the car in row D leaves; with probability p a car spawns in row 1 in a lane
drawn from the lane weights; the agent observes the nearest car per lane, draws an action from
the same policy table (``table[config, lane, row % R]``), moves (clamped), collides with a car
in row D of its new lane, and advances one terrain row cyclically. The random draws are made in
a different order, so the numbers differ from the batched simulator's; their distribution is
the same.
"""

from __future__ import annotations

import numpy as np

from lanegame.grid.model import GAMMA
from lanegame.grid.space import COLLISION_VALUE, NO_COLLISION_VALUE, car_space, next_lane_map


def reference_drive(terrain: np.ndarray, region_length: int, spawn_probability: float,
                    lane_weights, policy, episodes: int, steps: int,
                    rng: np.random.Generator, gamma: float = GAMMA) -> np.ndarray:
    """Discounted feature sums, shape (episodes, L + 1), one step at a time."""
    terrain = np.asarray(terrain, dtype=np.float64)
    N, L = terrain.shape
    D = int(region_length)
    space = car_space(L, D)
    table, R = policy.table, policy.period
    w = np.ones(L) if lane_weights is None else np.asarray(lane_weights, dtype=np.float64)
    cum_w = np.cumsum(w / w.sum())
    next_lane = next_lane_map(L)
    out = np.zeros((episodes, L + 1))
    for e in range(episodes):
        lane = int(rng.integers(0, L))
        row = 0
        window = [-1] * D  # window[r]: lane of the car in row r + 1, -1 for none
        g = 1.0
        for _ in range(steps):
            window.pop()  # the car in row D leaves
            if rng.random() < spawn_probability:
                window.insert(0, min(int(np.searchsorted(cum_w, rng.random(), side="right")),
                                     L - 1))
            else:
                window.insert(0, -1)
            cars = np.zeros(L, dtype=np.int64)
            for r, car_lane in enumerate(window):
                if car_lane >= 0:
                    cars[car_lane] = r + 1  # later rows are nearer
            config = space.lookup[int(cars @ space.powers)]
            probs = table[config, lane, row % R]
            u = rng.random()
            action = 0 if u < probs[0] else (1 if u < probs[0] + probs[1] else 2)
            new_lane = int(next_lane[lane, action])
            collision = cars[new_lane] == D
            out[e, new_lane] += g * terrain[row, new_lane]
            out[e, L] += g * (COLLISION_VALUE if collision else NO_COLLISION_VALUE)
            lane = new_lane
            row = (row + 1) % N
            g *= gamma
    return out
