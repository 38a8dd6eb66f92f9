"""The native thesis road: observation space, exact model, its operators (the one home of the
exact numerics, :mod:`lanegame.grid.operators`), batched simulator and expert."""

from . import operators
from .model import GAMMA, RoadModel, traffic_matrix
from .simulator import Drive, Records, expert_policy, simulate, simulate_road
from .space import (
    ACTIONS,
    LEFT,
    N_ACTIONS,
    RIGHT,
    STAY,
    CarSpace,
    Policy,
    car_space,
    collision_value,
    feature_names,
    mix_policies,
    next_lane_map,
    step_reward,
    uniform_policy,
)

__all__ = [
    "ACTIONS",
    "GAMMA",
    "LEFT",
    "N_ACTIONS",
    "RIGHT",
    "STAY",
    "CarSpace",
    "Drive",
    "Policy",
    "Records",
    "RoadModel",
    "car_space",
    "collision_value",
    "expert_policy",
    "feature_names",
    "mix_policies",
    "next_lane_map",
    "operators",
    "simulate",
    "simulate_road",
    "step_reward",
    "traffic_matrix",
    "uniform_policy",
]
