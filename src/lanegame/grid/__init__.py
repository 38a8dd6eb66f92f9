"""The native thesis road: observation space, exact model, batched simulator and expert."""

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
    feature_names,
    mix_policies,
    next_lane_map,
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
    "expert_policy",
    "feature_names",
    "mix_policies",
    "next_lane_map",
    "simulate",
    "simulate_road",
    "traffic_matrix",
    "uniform_policy",
]
