"""The run directory of ``lanegame batch`` (:mod:`lanegame.batch`): the one writer of its
task results and its combined table. The batch computes them (its tasks call the pipeline,
its runner combines their rows) and writes nothing itself.

- a driving task's rows, ``DIR/tasks/<task id>.csv``, and its drives beside them,
  ``DIR/tasks/<task id>.replicates.csv`` (:func:`write_rows`); a basis task's primitive,
  ``DIR/basis/<learner>-s<seed>/policies/<road>.npz``
  (:func:`lanegame.evaluation.basis_runs.write_primitive`) and its row of ``basis.csv``
  (``rows/<road>.csv``, :func:`write_rows`);
- the combined table ``DIR/metrics.csv`` and ``DIR/metrics.parquet``, the drives' tables
  (:func:`lanegame.evaluation.runs.write_stat_tables`) and ``DIR/manifest.json``
  (:func:`write_batch_results`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..runio import atomic_write_text, write_manifest
from .runs import write_stat_tables, write_table

if TYPE_CHECKING:
    import pandas as pd

    from ..pipeline.verdicts import Verdicts

__all__ = ["write_batch_results", "write_rows"]


def write_rows(path: Path, rows: list[dict], replicates: list[dict] | None = None,
               replicates_path: Path | None = None) -> Path:
    """A batch task's rows into the CSV ``path``; with ``replicates`` its per-replicate rows
    (columns :data:`lanegame.pipeline.evaluate.REPLICATE_COLUMNS`) into ``replicates_path``,
    written first, so a result file never lacks them. Returns ``path``."""
    import pandas as pd

    from ..pipeline.evaluate import REPLICATE_COLUMNS

    if replicates is not None:
        if replicates_path is None:
            raise ValueError("replicates need the path of their file")
        atomic_write_text(replicates_path, pd.DataFrame(
            replicates, columns=list(REPLICATE_COLUMNS)).to_csv(index=False))
    atomic_write_text(path, pd.DataFrame(rows).to_csv(index=False))
    return path


def write_batch_results(out: Path, table: pd.DataFrame, replicates: pd.DataFrame,
                        verdicts: Verdicts | None, config: Any, started: float,
                        extra: dict) -> None:
    """A batch's combined results into its run directory ``out``: ``metrics.csv`` and
    ``metrics.parquet`` (``table``, every task's rows in plan order), the drives and their
    verdicts when there are drives (``replicates``, ``verdicts``:
    :func:`lanegame.evaluation.runs.write_stat_tables`) and ``manifest.json`` (``config``,
    ``started`` a ``time.time()``, the run's counts in ``extra``)."""
    write_table(out, "metrics", table, parquet=True)
    if verdicts is not None:
        write_stat_tables(out, replicates, verdicts)
    write_manifest(out, "batch", config, None, started, extra)
