"""Short highway-env and SUMO drives pinned to the figures the adapters gave before their
drivers were merged into adapters.base (same seeds, same records): road6, 60 decisions, seed 7,
the expert and the random policy; 3 expert demonstrations of 40 steps, seed 11; 80 steps of
observed arrivals, seed 5. A change here means the backends' numbers moved."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from lanegame.grid import car_space, expert_policy, uniform_policy
from lanegame.scenarios import load_road

FIELDS = ("lane", "prev_lane", "row", "config", "action", "terrain", "collision", "region")

HIGHWAY = {
  "drive_expert": {
    "lane": "1642de2a2a83c4f7",
    "prev_lane": "881998ff06909518",
    "row": "68d4fb9d0b586061",
    "config": "8da9c58e15e9372b",
    "action": "bc8d4691a03e1743",
    "terrain": "8e5686296c9d04ae",
    "collision": "5dcc1b5872dd9ff1",
    "region": "54c261f0737706b9",
    "lanes": "333333333333333333333333222223211112222222222333333322211111",
    "actions": "111111111111111111111111011112001112111111111211111101101111",
    "collisions": 0,
    "configs_sum": 40214
  },
  "drive_random": {
    "lane": "48732195429e237b",
    "prev_lane": "834302fb51e1c3db",
    "row": "68d4fb9d0b586061",
    "config": "8da9c58e15e9372b",
    "action": "cecffbd3c8395cb9",
    "terrain": "7405989d85918e4b",
    "collision": "097e427c8e112072",
    "region": "54c261f0737706b9",
    "lanes": "344323234432111123343221000111100010001001122322233322101122",
    "actions": "122002022100011122120010011211100020102002121201121101002121",
    "collisions": 6,
    "configs_sum": 40214
  },
  "demo_features": [
    [
      0.0,
      6.370702276638432,
      10.180709794877542,
      0.0,
      0.0,
      16.55141207151597
    ],
    [
      0.0,
      1.812633919435549,
      2.8559138694356117,
      11.882864282644809,
      0.0,
      16.55141207151597
    ],
    [
      0.0,
      1.4427837327414088,
      0.9840964481061649,
      13.014981330585973,
      0.0,
      16.55141207151597
    ]
  ],
  "arrivals": {
    "arrived": "01110100111100111110010100001010011000010001101111001111101011001111010000001100",
    "lanes": [
      0,
      2,
      0,
      2,
      3,
      2,
      4,
      3,
      3,
      2,
      1,
      4,
      0,
      3,
      0,
      3,
      1,
      3,
      1,
      3,
      0,
      3,
      4,
      4,
      2,
      4,
      2,
      4,
      2,
      0,
      1,
      2,
      3,
      2,
      0,
      1,
      0,
      3,
      2,
      2,
      0
    ]
  }
}

SUMO = {
  "drive_expert": {
    "lane": "cc76c8d2e03e86f0",
    "prev_lane": "8a02f582f979d69c",
    "row": "68d4fb9d0b586061",
    "config": "c1163ec90a7c2a1f",
    "action": "e52b8c5f044a4628",
    "terrain": "9d94720265518e52",
    "collision": "5dcc1b5872dd9ff1",
    "region": "54c261f0737706b9",
    "lanes": "333333333333333333333332222234332112222222222333333222333333",
    "actions": "111111111111111111111110111122010012111111111211111011211111",
    "collisions": 0,
    "configs_sum": 41342
  },
  "drive_random": {
    "lane": "48732195429e237b",
    "prev_lane": "834302fb51e1c3db",
    "row": "68d4fb9d0b586061",
    "config": "c1163ec90a7c2a1f",
    "action": "cecffbd3c8395cb9",
    "terrain": "7405989d85918e4b",
    "collision": "ba273e3415868745",
    "region": "54c261f0737706b9",
    "lanes": "344323234432111123343221000111100010001001122322233322101122",
    "actions": "122002022100011122120010011211100020102002121201121101002121",
    "collisions": 4,
    "configs_sum": 41342
  },
  "demo_features": [
    [
      0.0,
      4.263131424435549,
      7.021327275197633,
      5.266953371882789,
      0.0,
      16.55141207151597
    ],
    [
      0.0,
      0.0,
      0.33786452453014154,
      14.696408926142084,
      1.5171386208437438,
      16.55141207151597
    ],
    [
      0.0,
      0.0,
      0.0,
      15.807975837656029,
      -0.36611432622248213,
      16.55141207151597
    ]
  ],
  "arrivals": {
    "arrived": "11101001111001111100101000010100110000100011011110011111010110011110100000011000",
    "lanes": [
      0,
      2,
      0,
      2,
      3,
      2,
      4,
      3,
      3,
      2,
      1,
      4,
      0,
      3,
      0,
      3,
      1,
      3,
      1,
      3,
      0,
      3,
      4,
      4,
      2,
      4,
      2,
      4,
      2,
      0,
      1,
      2,
      3,
      2,
      0,
      1,
      0,
      3,
      2,
      2,
      0
    ]
  }
}


def _digest(rec) -> dict:
    out = {f: hashlib.sha256(np.ascontiguousarray(getattr(rec, f)).tobytes()).hexdigest()[:16]
           for f in FIELDS}
    out["lanes"] = "".join(str(int(x)) for x in rec.lane[:, 0])
    out["actions"] = "".join(str(int(x)) for x in rec.action[:, 0])
    out["collisions"] = int(rec.collision.sum())
    out["configs_sum"] = int(rec.config.sum())
    return out


def _check(adapter, pinned: dict) -> None:
    road = load_road("road6")
    C = car_space(road.lanes, road.region_length).size
    policies = {"expert": expert_policy(road.terrain, road.region_length),
                "random": uniform_policy(road.lanes, road.rows, C)}
    for name, pol in policies.items():
        assert _digest(adapter.drive_records(road, pol, 60, 7)) == pinned[f"drive_{name}"], name
    feats = adapter.demo_features(road, policies["expert"], 3, 40, 11)
    np.testing.assert_allclose(feats, pinned["demo_features"], rtol=0, atol=1e-12)
    arrived, lanes = adapter.observed_arrivals(road, 80, 5)
    assert "".join(str(int(x)) for x in arrived) == pinned["arrivals"]["arrived"]
    assert lanes.tolist() == pinned["arrivals"]["lanes"]


@pytest.mark.highway
def test_highway_drive_is_pinned():
    from lanegame.adapters import highway

    assert HIGHWAY["drive_random"]["collisions"] > 0  # the pin covers crash restarts
    _check(highway, HIGHWAY)


@pytest.mark.sumo
def test_sumo_drive_is_pinned():
    from lanegame.adapters import sumo

    assert SUMO["drive_random"]["collisions"] > 0
    _check(sumo, SUMO)
