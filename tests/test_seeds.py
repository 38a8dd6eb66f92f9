"""The one seed scheme (lanegame.seeds): replicate j of (seed, road, traffic) is seeded the same
whatever the policy, so policies driven on a road meet common random numbers and their
differences are paired (docs/model.md section 9)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from lanegame.adapters.registry import get_backend
from lanegame.batch.tasks import drive_metrics
from lanegame.grid import Policy, expert_policy
from lanegame.pipeline.evaluate import replicate_rows
from lanegame.scenarios import load_road
from lanegame.seeds import replicate_seed, replicate_seeds
from lanegame.stats import paired, t_half


def test_scheme_is_stable_and_keyed_by_road_traffic_replicate():
    s = replicate_seeds(0, "road1", "thesis", 5)
    assert s == replicate_seeds(0, "road1", "thesis", 5)
    assert replicate_seeds(0, "road1", "thesis", 3) == s[:3]  # 20 drives extend 4
    assert len(set(s)) == 5 and all(0 <= x < 2**31 - 1 for x in s)
    assert replicate_seed(0, "road2", "thesis", 0) != s[0]
    assert replicate_seed(0, "road1", "idm", 0) != s[0]
    assert replicate_seed(1, "road1", "thesis", 0) != s[0]


def _renamed(policy, name):
    return dataclasses.replace(policy, name=name)


def test_same_policy_under_two_names_gives_identical_records():
    road = load_road("road1")
    expert = expert_policy(road.terrain, road.region_length)
    a_row, a = drive_metrics(road, expert, 80, 3, seed=7)
    b_row, b = drive_metrics(road, _renamed(expert, "twin"), 80, 3, seed=7)
    fa, fb = pd.DataFrame(a).drop(columns="policy"), pd.DataFrame(b).drop(columns="policy")
    pd.testing.assert_frame_equal(fa, fb)
    assert {k: v for k, v in a_row.items() if k != "policy"} == pytest.approx(
        {k: v for k, v in b_row.items() if k != "policy"}, nan_ok=True)


def _rewards(road, policy, seeds, steps):
    recs = get_backend("grid").drive(road, policy, steps, seeds)
    return np.array([r["reward_per_step"] for r in replicate_rows(
        recs, seeds, road=road.name, policy=policy.name, backend="grid", traffic="thesis")])


def test_pairing_shrinks_the_difference_on_the_grid():
    # two similar stochastic policies (the expert mixed with 20% and 30% uniform actions) on
    # road1: with common random numbers (same seeds: same start lanes, arrivals and action
    # draws) the paired difference's variance is well below that of the same two policies
    # driven on independent seeds (the unpaired difference carries both noises)
    road = load_road("road1")
    expert = expert_policy(road.terrain, road.region_length)
    a = Policy(0.8 * expert.table + 0.2 / 3, "a", {})
    b = Policy(0.7 * expert.table + 0.3 / 3, "b", {})
    n, steps = 40, 300
    common = replicate_seeds(0, road.name, "thesis", n)
    other = replicate_seeds(1, road.name, "thesis", n)
    x, y_same, y_other = (_rewards(road, a, common, steps), _rewards(road, b, common, steps),
                          _rewards(road, b, other, steps))
    paired_var = (x - y_same).var(ddof=1)
    unpaired_var = x.var(ddof=1) + y_other.var(ddof=1)
    assert paired_var < 0.5 * unpaired_var
    pair = paired(x, y_same)
    assert (pair.high - pair.low) / 2 < t_half(x - y_other)


@pytest.mark.highway
def test_highway_replicates_share_traffic_across_names():
    road = load_road("R1")
    expert = expert_policy(road.terrain, road.region_length)
    seeds = replicate_seeds(0, road.name, "thesis", 2)
    b = get_backend("highway")
    one = b.drive(road, expert, 40, seeds)
    two = b.drive(road, _renamed(expert, "twin"), 40, seeds)
    for x, y in zip(one, two, strict=True):
        np.testing.assert_array_equal(x.config, y.config)
        np.testing.assert_array_equal(x.terrain, y.terrain)


def test_the_named_derivations_are_the_documented_streams():
    """A basis road's stream in a batch task is its child in the whole basis; a calibration's
    episode seeds are SeedSequence(seed)'s state words mod 2**31 - 1 (the derivation the
    calibrations were seeded by before it moved here)."""
    from lanegame.seeds import calibration_seeds, child_seeds, road_seed

    roads = ["R1", "R2", "R3"]
    for i, road in enumerate(roads):
        a, b = road_seed(7, roads, road), child_seeds(7, 3)[i]
        assert (a.entropy, a.spawn_key) == (b.entropy, b.spawn_key) == (7, (i,))
    words = calibration_seeds(0, 4)
    assert words.tolist() == [int(w) % (2**31 - 1) for w in
                              np.random.SeedSequence(0).generate_state(4)]
    assert (words < 2**31 - 1).all() and len(set(words.tolist())) == 4


def test_every_seed_is_derived_in_lanegame_seeds():
    """No module but lanegame.seeds builds a SeedSequence or a generator from a seed (docs/
    model.md section 9: one scheme)."""
    import ast
    from pathlib import Path

    import lanegame

    root = Path(lanegame.__file__).resolve().parent
    found = []
    for path in sorted(root.rglob("*.py")):
        if path.name == "seeds.py" and path.parent == root:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in ("SeedSequence", "default_rng",
                                                                  "spawn"):
                found.append(f"{path.relative_to(root)}:{node.lineno} {node.attr}")
    assert found == []
