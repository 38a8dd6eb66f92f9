"""lanegame batch task kinds: drive_metrics against the exact model, run_task's determinism
and atomic result files."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lanegame.batch import METRIC_COLUMNS, TaskSpec, drive_metrics, run_task
from lanegame.grid import RoadModel, expert_policy
from lanegame.scenarios import load_road


def test_drive_metrics_match_exact_rates():
    """Monte Carlo rates of the expert on R2 agree with the road model's exact long-run rates
    within a few CI half-widths (the drive starts in a random lane, so the first steps bias
    it a little; 2,000 steps make that negligible)."""
    road = load_road("R2")
    pi = expert_policy(road.terrain, road.region_length)
    row, reps = drive_metrics(road, pi, 2000, 8, 0, horizon=True)
    exact = RoadModel.from_road(road).long_run_rates(pi)
    assert len(reps) == 8 and [r["replicate"] for r in reps] == list(range(8))
    assert row["reward_per_step"] == pytest.approx(np.mean([r["reward_per_step"] for r in reps]))
    # the exact expectation of a 2,000-step drive from the start (finite horizon)
    fh = RoadModel.from_road(road).finite_horizon(pi, 2000)
    assert row["horizon_off_paved_rate"] == pytest.approx(fh["off_paved"])
    assert row["horizon_reward_per_step"] == pytest.approx(fh["rates"].sum())
    gap = abs(row["reward_per_step"] - row["horizon_reward_per_step"])
    assert gap <= 3 * row["reward_ci95"] + 1e-9
    assert set(row) == set(METRIC_COLUMNS)
    assert row["exact_off_paved_rate"] == pytest.approx(exact["off_paved"])
    assert abs(row["collision_rate"] - exact["collisions"]) < 4 * row["collision_ci95"] + 1e-3
    assert abs(row["off_paved_rate"] - exact["off_paved"]) < 4 * row["off_paved_ci95"] + 2e-3
    # reward = terrain + collision feature, so on R2 (+0.5 paved, -1 unpaved) it is
    # 0.5 - 1.5 * off_paved + 0.5 - 1.5 * collisions
    expect = 1.0 - 1.5 * row["off_paved_rate"] - 1.5 * row["collision_rate"]
    assert row["reward_per_step"] == pytest.approx(expect)


def test_run_task_is_deterministic_and_atomic(tmp_path):
    spec = TaskSpec("grid-expert", "R2", "grid", "expert", 0, (("replicates", 2), ("steps", 50)))
    a = run_task(spec, tmp_path / "a")
    b = run_task(spec, tmp_path / "b")
    assert a.read_bytes() == b.read_bytes()
    df = pd.read_csv(a)
    assert list(df["policy"]) == ["expert", "random"] and list(df.columns) == list(METRIC_COLUMNS)
    reps = pd.read_csv(a.with_name(a.stem + ".replicates.csv"))
    assert len(reps) == 4 and set(reps.policy) == {"expert", "random"}
    # common random numbers: both policies' replicate j share one seed
    assert (reps.groupby("replicate").seed.nunique() == 1).all()
    assert not [p for p in a.parent.iterdir() if p.name.endswith(".tmp")]




def test_a_task_carries_its_traffic_as_a_value_and_writes_its_spec_at_the_edge():
    """The traffic settings of a task are Traffic values, parsed once; its JSON (the ledger,
    the task id) holds the spec, exactly as a task of that text did before."""
    import dataclasses
    import hashlib
    import json

    from lanegame.traffic import Traffic, parse_traffic

    spec = TaskSpec("evaluate", "R1", "sumo", "mwal", 0,
                    (("demo_traffic", "idm"), ("steps", 60), ("traffic", "krauss:sigma=0.3")))
    assert spec.traffic == Traffic("krauss", 0.3, 0.2) == parse_traffic("krauss:sigma=0.3")
    assert isinstance(spec.setting("demo_traffic"), Traffic)
    assert dict(spec.plain_settings) == {"demo_traffic": "idm", "steps": 60,
                                         "traffic": "krauss:sigma=0.3"}
    text = spec.to_json()
    assert json.loads(text)["settings"] == [["demo_traffic", "idm"], ["steps", 60],
                                            ["traffic", "krauss:sigma=0.3"]]
    back = TaskSpec.from_json(text)
    assert back == spec and back.id == spec.id and back.traffic == spec.traffic
    # the id hashes the same JSON as the text-carrying task of before
    plain = dataclasses.asdict(spec) | {"settings": spec.plain_settings}
    digest = hashlib.sha1(json.dumps(plain, sort_keys=True).encode()).hexdigest()[:8]
    assert spec.id.endswith(digest)
    assert TaskSpec("calibrate", "", "sumo", "", 0).traffic == Traffic()
