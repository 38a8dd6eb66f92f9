"""A batch with a traffic sweep runs end to end on both executors: the ``traffic`` setting reaches
the simulators' drives (baseline kind: no learning), each mode on its own simulator, and the
``traffic`` column of ``metrics.csv`` says which mode drove each row."""

from __future__ import annotations

import pandas as pd
import pytest
from batch_helpers import write_suite

from lanegame.batch import BatchConfig, run_batch

SWEEP = """
[batch]
kind = "baseline"
backends = ["highway", "sumo"]
[batch.settings]
traffic = ["thesis", "mobil", "krauss-lc"]
steps = 30
replicates = 2
"""


def _check(table: pd.DataFrame) -> None:
    cells = set(zip(table.backend, table.traffic, strict=True))
    assert cells == {("highway", "thesis"), ("sumo", "thesis"), ("highway", "mobil"),
                     ("sumo", "krauss-lc")}
    assert set(table.policy) == {"expert", "random", "keep-lane"}
    assert list(table.columns).index("traffic") == 3  # beside road, policy, backend


@pytest.mark.highway
@pytest.mark.sumo
def test_traffic_sweep_local(tmp_path):
    suite = write_suite(tmp_path, SWEEP, roads='["R1"]')
    res = run_batch(BatchConfig(str(suite), str(tmp_path / "run"), workers=2), progress=False)
    assert res.failed == 0
    _check(pd.read_csv(tmp_path / "run" / "metrics.csv"))


@pytest.mark.dask
@pytest.mark.highway
@pytest.mark.sumo
def test_traffic_sweep_dask(tmp_path):
    suite = write_suite(tmp_path, SWEEP, roads='["R1"]')
    res = run_batch(BatchConfig(str(suite), str(tmp_path / "run"), workers=2, executor="dask"),
                    progress=False)
    assert res.failed == 0
    _check(res.table)
