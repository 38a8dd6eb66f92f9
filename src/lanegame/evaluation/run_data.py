"""Loading a run directory of ``lanegame evaluate`` or ``lanegame batch`` for its report: the
metrics table (``metrics.parquet`` or ``metrics.csv``), every ``calibration.json``, the
``manifest.json`` and the statistical tables written beside them (``comparisons.csv``,
``agreement.csv``, ``aggregates.csv``; docs/model.md section 9), each file checked with a
one-line error naming it; and the labels the report groups rows by (:func:`labels`: the
backend, ``@<simulator>`` for the calibrated grid, and the variant).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import UserError
from ..pipeline.verdicts import METRICS

__all__ = ["STAT_TABLES", "labels", "load_run", "load_stats"]

#: The tables computed from ``replicates.csv`` when the run was written
#: (lanegame.pipeline.verdicts.Verdicts; docs/model.md section 9).
STAT_TABLES = ("comparisons", "agreement", "aggregates", "expert", "model_check")

# Columns that identify a row's cell apart from road, policy and backend.
_VARIANT_CANDIDATES = ("learner", "seed", "kind")
NOT_VARIANT = {"road", "policy", "backend", "task", "calibrated_on", "steps", "replicates",
                "off_paved_rate", "off_paved_ci95", "collision_rate", "collision_ci95",
                "reward_per_step", "reward_ci95", "exact_off_paved_rate",
                "exact_collision_rate", "exact_reward_per_step", "horizon_off_paved_rate",
                "horizon_collision_rate", "horizon_reward_per_step"}


def load_run(run_dir: Path) -> tuple[pd.DataFrame, list[dict], dict]:
    """The run's metrics table, its calibrations and its manifest (``{}`` if none)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"{run_dir}: DIR: no such run directory")
    parquet, csv = run_dir / "metrics.parquet", run_dir / "metrics.csv"
    try:
        if parquet.is_file():
            table = pd.read_parquet(parquet)
        elif csv.is_file():
            if csv.stat().st_size == 0:  # not even a header: the run wrote no metrics
                raise UserError(f"{csv}: empty (0 bytes): the run wrote no metrics; run it "
                                f"again (--out {run_dir} --overwrite), then `lanegame report "
                                f"{run_dir}`")
            table = pd.read_csv(csv, keep_default_na=False, na_values=[""])
        else:
            raise UserError(f"{run_dir}: DIR: no metrics.parquet or metrics.csv (run "
                            f"lanegame batch or lanegame evaluate first)")
    except UserError:
        raise
    except Exception as exc:
        raise UserError(f"{run_dir}: metrics: cannot read: {exc}") from None
    need = {"road", "policy", "backend"} | {c for m in METRICS for c in m[:2]}
    missing = sorted(need - set(table.columns))
    if missing:
        raise UserError(f"{run_dir}: metrics: missing column(s) {', '.join(missing)}")
    source = parquet if parquet.is_file() else csv
    for col in sorted(need - {"road", "policy", "backend"}):
        values = pd.to_numeric(table[col], errors="coerce")
        bad = values.isna() & table[col].notna()
        if bad.any():  # a cell that is neither a number nor empty
            i = int(bad.to_numpy().nonzero()[0][0])
            raise UserError(f"{source}: row {i + 2}, column {col}: {table[col].iloc[i]!r} is "
                            f"not a number")
        table[col] = values
    calibrations = []
    for path in sorted(run_dir.rglob("calibration.json")):
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise UserError(f"{path}: cannot read: {exc}") from None
        _check_calibration(path, data)
        data["_file"] = str(path.relative_to(run_dir))
        calibrations.append(data)
    manifest = {}
    if (run_dir / "manifest.json").is_file():
        try:
            manifest = json.loads((run_dir / "manifest.json").read_text())
        except ValueError:
            manifest = {}
    return table, calibrations, manifest


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _check_calibration(path: Path, data) -> None:
    """The fields the report shows (written by ``lanegame calibrate``), or a one-line error
    naming the file and the field."""
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a JSON object (a lanegame calibrate result)")
    sp, ci = data.get("spawn_probability"), data.get("spawn_ci95")
    if not _number(sp):
        raise UserError(f"{path}: spawn_probability: expected a number, got {sp!r}")
    if not (isinstance(ci, list) and len(ci) == 2 and all(map(_number, ci))):
        raise UserError(f"{path}: spawn_ci95: expected [low, high], got {ci!r}")
    w, wci = data.get("lane_weights"), data.get("lane_weights_ci95")
    if not (isinstance(w, list) and w and all(map(_number, w))):
        raise UserError(f"{path}: lane_weights: expected a list of numbers, got {w!r}")
    if not (isinstance(wci, list) and len(wci) == len(w) and all(
            isinstance(c, list) and len(c) == 2 and all(map(_number, c)) for c in wci)):
        raise UserError(f"{path}: lane_weights_ci95: expected {len(w)} [low, high] pairs, "
                        f"got {wci!r}")


def load_stats(run_dir: Path) -> dict[str, pd.DataFrame]:
    """The run's ``comparisons.csv``, ``agreement.csv`` and ``aggregates.csv`` (those it has;
    a run written before them has none, and the report falls back to the unpaired
    comparison of its metrics)."""
    out = {}
    for name in STAT_TABLES:
        path = Path(run_dir) / f"{name}.csv"
        if path.is_file():
            try:
                out[name] = pd.read_csv(path, keep_default_na=False, na_values=[""])
            except Exception as exc:
                raise UserError(f"{path}: cannot read: {exc}") from None
    return out


def run_labels(table: pd.DataFrame) -> pd.DataFrame:
    """Add ``label`` (backend, with ``@sim`` for calibrated grid) and ``variant``."""
    t = table.copy()
    on = t["calibrated_on"].fillna("").astype(str) if "calibrated_on" in t else ""
    t["label"] = t["backend"].astype(str) + np.where(on != "", "@" + on, "")
    cols = [c for c in t.columns if c not in NOT_VARIANT and c not in ("label",)
            and t[c].nunique(dropna=False) > 1]
    cols = [c for c in _VARIANT_CANDIDATES if c in cols] + sorted(
        c for c in cols if c not in _VARIANT_CANDIDATES)
    if cols:
        t["variant"] = t[cols].astype(str).apply(
            lambda r: ", ".join(f"{c}={v}" for c, v in zip(cols, r, strict=True)), axis=1)
    else:
        t["variant"] = ""
    return t


labels = run_labels
