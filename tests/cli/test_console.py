"""Console tables (lanegame.cli.console): at most 100 characters a line, no column that is
blank in every row, the shared settings said once."""

from __future__ import annotations

import numpy as np
import pandas as pd

from lanegame.cli.console import WIDTH, metrics_text


def metrics(policies=("composite", "composite-purified", "optimal", "R1", "R2")) -> pd.DataFrame:
    """A metrics table as lanegame evaluate writes it: 17 columns, the horizon_* ones blank
    (no calibrated grid in the run)."""
    rows = []
    for k, p in enumerate(policies):
        rows.append({"road": "road10", "policy": p, "backend": "grid", "traffic": "thesis",
                     "steps": 200, "replicates": 3, "off_paved_rate": 0.1 * k,
                     "off_paved_ci95": 0.01, "collision_rate": 0.002 * k,
                     "collision_ci95": 0.0005, "reward_per_step": 1 - 0.15 * k,
                     "reward_ci95": 0.02, "exact_off_paved_rate": 0.1 * k + 0.001,
                     "exact_collision_rate": 0.002 * k, "horizon_off_paved_rate": np.nan,
                     "horizon_collision_rate": np.nan, "horizon_reward_per_step": np.nan})
    return pd.DataFrame(rows)


def test_metrics_fit_100_characters_without_blank_columns():
    m = metrics()
    assert max(len(x) for x in m.to_string(index=False).splitlines()) > 150  # as it was
    text = metrics_text(m)
    lines = text.splitlines()
    assert max(map(len, lines)) <= WIDTH
    assert "NaN" not in text and "horizon" not in text
    # the settings every row shares, once, above the table
    assert lines[0] == "every row: backend grid, traffic thesis, steps 200, replicates 3"
    assert lines[1].split() == ["road", "policy", "off-paved", "collisions", "reward/step",
                                "exact", "off-paved", "exact", "coll."]
    # each rate beside its 95% half-width
    r2 = next(x for x in lines if " R2 " in f" {x} ")
    assert "0.4000 ±0.0100" in r2 and "0.0080 ±0.0005" in r2 and r2.endswith("0.0080")


def test_a_table_too_wide_drops_its_right_columns_and_says_so():
    m = metrics().assign(policy=lambda d: d.policy + "-with-a-very-long-name-indeed")
    text = metrics_text(m, width=90)
    lines = text.splitlines()
    assert max(map(len, lines[:-1])) <= 90
    assert lines[-1].startswith("(not shown here: ") and "every column is in metrics.csv" in \
        lines[-1]
    assert "road" in lines[1] and "policy" in lines[1]
