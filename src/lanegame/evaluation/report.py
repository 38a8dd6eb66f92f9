"""``lanegame report DIR``: a report built from a run's outputs only (no recomputation).

Reads ``DIR/metrics.parquet`` (or ``DIR/metrics.csv``; the columns of ``lanegame evaluate``,
plus the settings columns of ``lanegame batch``), every ``calibration.json`` under ``DIR``
(``lanegame calibrate``) and ``DIR/manifest.json``, and writes

- ``DIR/report.md`` with its figures in ``DIR/report/*.png``;
- ``DIR/report.html``: one self-contained file, the same figures embedded as base64 PNG.

Contents:

1. a computed summary: each composite (every policy named ``composite*``, thesis Algorithm 3)
   against the best primitive on each road and backend by reward per step, within the 95% CI
   of the difference; which composite is the headline and why (at least as good as the best
   primitive in the most cells, then the larger mean margin); the oracle ``optimal`` (the
   exact best response, a reference row, never counted as a learner or a primitive); how
   each backend's rates agree with the grid's; where the backends' policy orderings agree;
2. the settings that produced the numbers, from ``manifest.json``;
3. the composites against the best primitive, at a glance (road x backend) and in detail;
4. grid against the simulators: per rate (off-paved, collisions, reward) a scatter of the grid
   (x) against each other backend (y), one point per (road, policy) with 95% CI bars and
   y = x, its agreement statistics (bias, Pearson r, Spearman rho, share within CI) beside it;
5. the roads' terrain (paved/unpaved legend, region boundaries);
6. per road, small multiples of the three rates (thesis 4.5, docs/model.md section 5) with
   the policies as rows and one marker per backend, and the numbers behind them;
7. the rank correlation (Spearman's rho, ``scipy.stats.spearmanr``) of the policies' ordering
   between each pair of backends, per road and metric;
8. the calibrated traffic parameters, with their 95% intervals;
9. the thesis's Appendix C numbers (Tables C.1, C.2; reference data shipped in
   ``lanegame.evaluation.reference``) beside ours on the grid.

A backend column is the ``backend`` value, with ``@<simulator>`` appended for the grid run
with traffic calibrated on that simulator (``calibrated_on``). When a run holds several
learners, seeds or settings, each distinct combination becomes its own "variant".
"""

from __future__ import annotations

import base64
import html
import itertools
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import UserError
from ..runio import atomic_write_bytes, atomic_write_text

__all__ = ["Report", "agreement", "build_report", "composite_comparison", "grid_pairs",
           "headline_composite", "load_run", "rank_correlations", "reference_tables",
           "role", "write_report"]

METRICS = (  # column, its CI column, label, lower is better
    ("off_paved_rate", "off_paved_ci95", "off-paved rate", True),
    ("collision_rate", "collision_ci95", "collision rate", True),
    ("reward_per_step", "reward_ci95", "reward per step", False),
)
# Columns that identify a row's cell apart from road, policy and backend.
_VARIANT_CANDIDATES = ("learner", "seed", "kind")
_NOT_VARIANT = {"road", "policy", "backend", "task", "calibrated_on", "steps", "replicates",
                "off_paved_rate", "off_paved_ci95", "collision_rate", "collision_ci95",
                "reward_per_step", "reward_ci95", "exact_off_paved_rate",
                "exact_collision_rate"}
COMPOSITE = "composite"
ORACLE = "optimal"
BASELINES = ("expert", "random", "keep-lane")


# ----------------------------------------------------------------------------------------------
# Loading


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


def _labels(table: pd.DataFrame) -> pd.DataFrame:
    """Add ``label`` (backend, with ``@sim`` for calibrated grid) and ``variant``."""
    t = table.copy()
    on = t["calibrated_on"].fillna("").astype(str) if "calibrated_on" in t else ""
    t["label"] = t["backend"].astype(str) + np.where(on != "", "@" + on, "")
    cols = [c for c in t.columns if c not in _NOT_VARIANT and c not in ("label",)
            and t[c].nunique(dropna=False) > 1]
    cols = [c for c in _VARIANT_CANDIDATES if c in cols] + sorted(
        c for c in cols if c not in _VARIANT_CANDIDATES)
    if cols:
        t["variant"] = t[cols].astype(str).apply(
            lambda r: ", ".join(f"{c}={v}" for c, v in zip(cols, r, strict=True)), axis=1)
    else:
        t["variant"] = ""
    return t


def _natural(s: str) -> tuple:
    import re

    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", str(s)))


def role(policy: str) -> str:
    """A policy's part in the comparison: ``"composite"`` (every name starting with
    ``composite``: the Phase 2 strategies, thesis Algorithm 3), ``"oracle"`` (``optimal``, the
    exact best response on the road: a reference, never a learner), ``"baseline"`` (the
    expert, random and keep-lane policies) or ``"primitive"`` (a basis policy, Phase 1)."""
    p = str(policy)
    if p.startswith(COMPOSITE):
        return "composite"
    if p == ORACLE:
        return "oracle"
    if p in BASELINES:
        return "baseline"
    return "primitive"


_ROLE_ORDER = {"composite": 0, "primitive": 1, "baseline": 2, "oracle": 3}


def _policy_order(policies) -> list[str]:
    """Composites (``composite`` first), primitives, baselines, then the oracle."""
    return sorted(set(policies), key=lambda p: (_ROLE_ORDER[role(p)], p != COMPOSITE,
                                                 _natural(p)))


def _display(policy: str) -> str:
    return f"{policy} (oracle)" if role(policy) == "oracle" else str(policy)


def _backend_order(labels) -> list[str]:
    first = ["grid", "highway", "sumo"]
    ls = set(labels)
    return [b for b in first if b in ls] + sorted(ls - set(first))


def reference_tables() -> dict[str, pd.DataFrame]:
    """The thesis's Appendix C tables shipped in ``lanegame.evaluation.reference`` (CSV, one
    row per policy, one column per road), keyed by our metric column; ``{}`` if absent."""
    from importlib import resources

    out: dict[str, pd.DataFrame] = {}
    try:
        folder = resources.files("lanegame.evaluation").joinpath("reference")
        entries = [e for e in folder.iterdir() if e.name.endswith(".csv")]
    except (FileNotFoundError, NotADirectoryError, ModuleNotFoundError, OSError):
        return out
    for entry in entries:
        name = entry.name.lower()
        key = ("off_paved_rate" if ("c1" in name or "off" in name) else
               "collision_rate" if ("c2" in name or "coll" in name) else None)
        if key is None or key in out:
            continue
        with entry.open("r") as fh:
            df = pd.read_csv(fh, comment="#")
        if "policy" in df.columns:
            out[key] = df.set_index("policy")
    return out


# ----------------------------------------------------------------------------------------------
# Computation (of the report only: orderings and comparisons of numbers already in the run)


def rank_correlations(t: pd.DataFrame) -> pd.DataFrame:
    """Spearman's rho of the policies' ordering between each pair of backends, per variant,
    road and metric. Rows: ``variant, road, metric, a, b, rho, policies``; ``rho`` is NaN when
    fewer than 3 policies are shared or one ordering is constant."""
    from scipy.stats import spearmanr

    rows = []
    for (variant, road), g in t.groupby(["variant", "road"], sort=False):
        labels = _backend_order(g["label"])
        for metric, _ci, _name, _low in METRICS:
            wide = g.pivot_table(index="policy", columns="label", values=metric,
                                 aggfunc="mean")
            for a, b in itertools.combinations(labels, 2):
                pair = wide[[a, b]].dropna() if a in wide and b in wide else pd.DataFrame()
                rho = float("nan")
                if len(pair) >= 3 and pair[a].nunique() > 1 and pair[b].nunique() > 1:
                    rho = float(spearmanr(pair[a], pair[b]).statistic)
                rows.append({"variant": variant, "road": road, "metric": metric, "a": a,
                             "b": b, "rho": rho, "policies": len(pair)})
    return pd.DataFrame(rows, columns=["variant", "road", "metric", "a", "b", "rho",
                                       "policies"])


def _half(*h) -> float:
    """The 95% half-width of a difference of independent means from theirs (NaN counts as 0:
    a run without replicates has no interval)."""
    return float(np.hypot.reduce([0.0 if (x is None or math.isnan(float(x))) else float(x)
                                  for x in h]))


def _verdict(d: float, half: float) -> str:
    return "better" if d > half else ("worse" if d < -half else "within CI")


def composite_comparison(t: pd.DataFrame) -> pd.DataFrame:
    """Each composite against the primitives, per variant, road and backend, by reward per
    step (the thesis's evaluation reward, docs/model.md section 5).

    Rows: ``variant, road, backend, composite, reward, reward_ci95, best_primitive,
    best_reward, best_ci95, diff, diff_ci95, verdict, rank, learners, oracle_reward,
    oracle_ci95``. ``verdict`` is ``better`` / ``within CI`` / ``worse`` as ``diff`` (composite
    minus best primitive) exceeds, stays within or falls below its 95% half-width
    ``diff_ci95`` (the half-widths combined in quadrature); ``rank`` is among the learners
    (composites and primitives; the oracle and the baselines are not counted)."""
    cols = ["variant", "road", "backend", "composite", "reward", "reward_ci95",
            "best_primitive", "best_reward", "best_ci95", "diff", "diff_ci95", "verdict",
            "rank", "learners", "oracle_reward", "oracle_ci95"]
    rows = []
    for (variant, road, label), g in t.groupby(["variant", "road", "label"], sort=False):
        m = g.groupby("policy")[["reward_per_step", "reward_ci95"]].mean()
        order = _policy_order(m.index)
        comps = [p for p in order if role(p) == "composite"]
        prims = [p for p in order if role(p) == "primitive"]
        if not comps:
            continue
        learners = m.loc[comps + prims, "reward_per_step"]
        best = m.loc[prims, "reward_per_step"].idxmax() if prims else None
        for c in comps:
            r, h = float(m.loc[c, "reward_per_step"]), float(m.loc[c, "reward_ci95"])
            row = {"variant": variant, "road": road, "backend": label, "composite": c,
                   "reward": r, "reward_ci95": h, "best_primitive": best or "",
                   "best_reward": np.nan, "best_ci95": np.nan, "diff": np.nan,
                   "diff_ci95": np.nan, "verdict": "",
                   "rank": int((learners > r).sum()) + 1, "learners": len(learners),
                   "oracle_reward": np.nan, "oracle_ci95": np.nan}
            if best is not None:
                br, bh = float(m.loc[best, "reward_per_step"]), float(m.loc[best, "reward_ci95"])
                half = _half(h, bh)
                row.update(best_reward=br, best_ci95=bh, diff=r - br, diff_ci95=half,
                           verdict=_verdict(r - br, half))
            if ORACLE in m.index:
                row.update(oracle_reward=float(m.loc[ORACLE, "reward_per_step"]),
                           oracle_ci95=float(m.loc[ORACLE, "reward_ci95"]))
            rows.append(row)
    return pd.DataFrame(rows, columns=cols)


def headline_composite(comp: pd.DataFrame) -> tuple[str | None, pd.DataFrame]:
    """The composite to lead with, and the per-composite score behind the choice: the one at
    least as good as the best primitive (``better`` or ``within CI``) in the most (road,
    backend) cells; ties go to the larger mean margin over the best primitive. Score columns:
    ``composite, cells, better, within, worse, at_least, mean_diff``."""
    cols = ["composite", "cells", "better", "within", "worse", "at_least", "mean_diff"]
    c = comp[comp.verdict != ""]
    if c.empty:
        names = list(comp["composite"].unique())
        return (names[0] if names else None), pd.DataFrame(columns=cols)
    rows = []
    for name, g in c.groupby("composite", sort=False):
        v = g["verdict"]
        rows.append({"composite": name, "cells": len(g), "better": int((v == "better").sum()),
                     "within": int((v == "within CI").sum()),
                     "worse": int((v == "worse").sum()),
                     "at_least": int((v != "worse").sum()), "mean_diff": float(g["diff"].mean())})
    score = pd.DataFrame(rows, columns=cols)
    score = score.iloc[sorted(range(len(score)), key=lambda i: (
        -score["at_least"].iloc[i], -score["mean_diff"].iloc[i],
        _policy_order(score["composite"]).index(score["composite"].iloc[i])))]
    return str(score["composite"].iloc[0]), score.reset_index(drop=True)


def grid_pairs(t: pd.DataFrame) -> pd.DataFrame:
    """The grid's rate beside every other backend's, one row per (variant, road, policy,
    backend, metric): ``x``/``x_ci95`` on the grid, ``y``/``y_ci95`` on the other backend (a
    simulator, or the grid with traffic calibrated on one)."""
    cols = ["variant", "road", "policy", "backend", "metric", "x", "x_ci95", "y", "y_ci95"]
    keys = ["variant", "road", "policy"]
    m = t.groupby(keys + ["label"], as_index=False).mean(numeric_only=True)
    grid = m[m.label == "grid"].set_index(keys)
    rows = []
    for label in _backend_order(m["label"]):
        if label == "grid":
            continue
        other = m[m.label == label].set_index(keys)
        shared = grid.index.intersection(other.index)
        for metric, ci, _name, _low in METRICS:
            for k in shared:
                rows.append({"variant": k[0], "road": k[1], "policy": k[2], "backend": label,
                             "metric": metric, "x": grid.loc[k, metric],
                             "x_ci95": grid.loc[k, ci], "y": other.loc[k, metric],
                             "y_ci95": other.loc[k, ci]})
    return pd.DataFrame(rows, columns=cols)


def agreement(pairs: pd.DataFrame) -> pd.DataFrame:
    """Agreement of each backend with the grid per metric, over the (road, policy) points:
    ``points``, ``bias`` (mean of y - x), ``mean |y - x|``, ``RMSE``, Pearson ``r`` and
    Spearman ``rho`` (``scipy.stats``; NaN when a side is constant or fewer than 3 points),
    ``within CI`` (the share of points whose difference is within its 95% half-width)."""
    from scipy.stats import pearsonr, spearmanr

    cols = ["metric", "backend", "points", "bias", "mean |y - x|", "RMSE", "r", "rho",
            "within CI"]
    rows = []
    for (metric, label), g in pairs.groupby(["metric", "backend"], sort=False):
        g = g.dropna(subset=["x", "y"])
        if g.empty:
            continue
        d = g["y"] - g["x"]
        half = [_half(a, b) for a, b in zip(g["x_ci95"], g["y_ci95"], strict=True)]
        r = rho = float("nan")
        if len(g) >= 3 and g["x"].nunique() > 1 and g["y"].nunique() > 1:
            r = float(pearsonr(g["x"], g["y"]).statistic)
            rho = float(spearmanr(g["x"], g["y"]).statistic)
        rows.append({"metric": metric, "backend": label, "points": len(g),
                     "bias": float(d.mean()), "mean |y - x|": float(d.abs().mean()),
                     "RMSE": float(np.sqrt((d ** 2).mean())), "r": r, "rho": rho,
                     "within CI": float(np.mean(d.abs().to_numpy() <= np.array(half)))})
    return pd.DataFrame(rows, columns=cols)


def _pct(x: float) -> str:
    return f"{x:.3f}"


def composite_lines(comp: pd.DataFrame, labels: list[str]) -> list[str]:
    """The summary's sentences on the composites: each against the best primitive per
    backend, which one is the headline and why, and the oracle's distance."""
    if comp.empty:
        return ["No composite in this run: nothing to compare with the primitives."]
    lines = []
    headline, score = headline_composite(comp)
    for name in _policy_order(comp["composite"]):
        c = comp[comp.composite == name]
        parts = []
        for label in labels:
            g = c[(c.backend == label) & (c.verdict != "")]
            if g.empty:
                continue
            v = g["verdict"]
            parts.append(f"{label} {int((v != 'worse').sum())} of {len(g)} "
                         f"(better {int((v == 'better').sum())}, "
                         f"within CI {int((v == 'within CI').sum())})")
        if parts:
            lines.append(f"{name} against the best primitive on each road, by reward per step "
                         f"(at least as good within the 95% CI of the difference): "
                         + "; ".join(parts) + ".")
        else:
            lines.append(f"{name}: no primitive in this run to compare it with.")
    if headline is not None:
        if len(score) > 1:
            first, rest = score.iloc[0], score.iloc[1:]
            others = "; ".join(f"{r.composite} {r.at_least} of {r.cells}, mean margin "
                               f"{r.mean_diff:+.3f}" for r in rest.itertuples())
            lines.append(f"Headline: {headline}, because it is at least as good as the best "
                         f"primitive in the most (road, backend) cells: {first.at_least} of "
                         f"{first.cells}, mean margin {first.mean_diff:+.3f} reward per step "
                         f"(the others: {others}).")
        elif len(score) == 1:
            first = score.iloc[0]
            lines.append(f"Headline: {headline}, the run's only composite: at least as good as "
                         f"the best primitive in {first.at_least} of {first.cells} (road, "
                         f"backend) cells, mean margin {first.mean_diff:+.3f} reward per step.")
    o = comp[(comp.composite == headline) & comp["oracle_reward"].notna()]
    if len(o):
        gap = o["oracle_reward"] - o["reward"]
        within = int(sum(g <= _half(a, b) for g, a, b in zip(gap, o["reward_ci95"],
                                                             o["oracle_ci95"], strict=True)))
        lines.append(f"Oracle {ORACLE} (the exact best response on each road: a reference, "
                     f"not a learner or a primitive): {headline} is within the 95% CI of its "
                     f"reward per step in {within} of {len(o)} cells; mean gap "
                     f"{gap.mean():.3f}.")
    return lines


def agreement_lines(agree: pd.DataFrame) -> list[str]:
    """One sentence per backend compared with the grid: its rates' agreement statistics."""
    lines = []
    short = {"off_paved_rate": "off-paved", "collision_rate": "collisions",
             "reward_per_step": "reward"}
    for label, g in agree.groupby("backend", sort=False):
        parts = [f"{short[r['metric']]} bias {r['bias']:+.3f}, r {r['r']:+.2f}, within CI "
                 f"{r['within CI']:.0%}" for r in g.to_dict("records")]
        lines.append(f"{label} against grid ({int(g['points'].max())} (road, policy) points): "
                     + "; ".join(parts) + ".")
    return lines


def summary_lines(t: pd.DataFrame, rho: pd.DataFrame, over: pd.DataFrame,
                  reference: dict[str, pd.DataFrame],
                  agree: pd.DataFrame | None = None) -> list[str]:
    """Sentences computed from the tables: the composites against the primitives (``over``,
    :func:`composite_comparison`), and where the backends agree and where they differ."""
    if agree is None:
        agree = agreement(grid_pairs(t))
    lines = []
    labels = _backend_order(t["label"])
    roads = sorted(t["road"].unique(), key=_natural)
    lines.append(f"{len(t)} rows: {len(roads)} road(s), {t['policy'].nunique()} policies, "
                 f"backend(s) {', '.join(labels)}"
                 + (f", {t['variant'].nunique()} variants" if t["variant"].nunique() > 1 else "")
                 + ".")
    lines += composite_lines(over, labels)
    lines += agreement_lines(agree)
    scored = []
    for a, b in itertools.combinations(labels, 2):
        if "@" in a or "@" in b:  # the calibrated grid's agreement line above covers it
            continue
        r = rho[(rho.a == a) & (rho.b == b)]
        parts, n_roads = [], 0
        for metric, _ci, name, _low in METRICS:
            vals = r[r.metric == metric]["rho"].dropna()
            if len(vals):
                parts.append(f"{name.split()[0]} {vals.mean():+.2f}")
                n_roads = max(n_roads, len(vals))
        agree = []
        for (_variant, _road), g in t[t.label.isin([a, b])].groupby(["variant", "road"]):
            g = g[g.policy.map(role) != "oracle"]  # the oracle is best by construction
            w = g.pivot_table(index="policy", columns="label", values="reward_per_step")
            if a in w and b in w and len(w[[a, b]].dropna()) >= 2:
                w = w[[a, b]].dropna()
                agree.append(w[a].idxmax() == w[b].idxmax())
        # differences beyond both confidence intervals, and the largest one
        w = t[t.label.isin([a, b])].pivot_table(
            index=["variant", "road", "policy"], columns="label",
            values=["off_paved_rate", "off_paved_ci95", "collision_rate", "collision_ci95"])
        beyond, largest = [], None
        for metric, ci, name in (("off_paved_rate", "off_paved_ci95", "off-paved"),
                                 ("collision_rate", "collision_ci95", "collisions")):
            try:
                d = (w[(metric, a)] - w[(metric, b)]).dropna()
                half = (w[(ci, a)].fillna(0) + w[(ci, b)].fillna(0)).reindex(d.index)
            except KeyError:
                continue
            if d.empty:
                continue
            beyond.append(f"{name} {int((d.abs() > half).sum())}/{len(d)}")
            k = d.abs().idxmax()
            if largest is None or abs(d[k]) > largest[0]:
                largest = (abs(d[k]), (f"{name} of {k[2]} on {k[1]}: "
                                      f"{_pct(w.loc[k, (metric, a)])} vs "
                                      f"{_pct(w.loc[k, (metric, b)])}"))
        if not parts and not beyond:
            continue
        text = f"{a} vs {b}:"
        if parts:
            text += f" Spearman rho of the policy orderings (mean over {n_roads} road(s)) " \
                    + ", ".join(parts) + ";"
        if agree:
            text += f" same best policy by reward on {sum(agree)} of {len(agree)} road(s);"
        if beyond:
            text += (" rates that differ by more than their combined 95% half-widths: "
                     + ", ".join(beyond) + f" (largest: {largest[1]})")
        lines.append(text.rstrip(";") + ".")
        reward_rho = r[r.metric == "reward_per_step"]["rho"].dropna()
        if len(reward_rho):
            scored.append((float(reward_rho.mean()), a, b))
    if len(scored) > 1:
        hi, lo = max(scored), min(scored)
        lines.append(f"Closest policy orderings: {hi[1]} and {hi[2]} (reward rho {hi[0]:+.2f}); "
                     f"furthest apart: {lo[1]} and {lo[2]} (reward rho {lo[0]:+.2f}).")
    grid = t[t.label == "grid"]
    for metric, name in (("off_paved_rate", "off-paved rate"), ("collision_rate",
                                                                 "collision rate")):
        ref = reference.get(metric)
        if ref is None or grid.empty:
            continue
        pairs = _thesis_pairs(grid, ref, metric)
        comp = pairs[pairs.policy == COMPOSITE]
        if len(comp):
            lower = int((comp["ours"] < comp["thesis"]).sum())
            lines.append(f"Thesis vs ours (grid), {name}: our composite is lower than the "
                         f"thesis's on {lower} of {len(comp)} road(s); mean |difference| over "
                         f"all {len(pairs)} (road, policy) pairs "
                         f"{(pairs['ours'] - pairs['thesis']).abs().mean():.3f}.")
    return lines


def _thesis_pairs(grid: pd.DataFrame, ref: pd.DataFrame, metric: str) -> pd.DataFrame:
    g = grid.groupby(["road", "policy"], as_index=False)[metric].mean()
    rows = []
    for _, r in g.iterrows():
        if r["policy"] in ref.index and r["road"] in ref.columns:
            rows.append({"road": r["road"], "policy": r["policy"], "ours": r[metric],
                         "thesis": float(ref.loc[r["policy"], r["road"]])})
    return pd.DataFrame(rows, columns=["road", "policy", "ours", "thesis"])


# ----------------------------------------------------------------------------------------------
# Figures


_ROLE_STYLE = {  # marker, colour, label of each policy role in the scatter figures
    "composite": ("D", "tab:red", "composites"),
    "primitive": ("o", "tab:blue", "primitives"),
    "baseline": ("s", "tab:gray", "baselines"),
    "oracle": ("*", "goldenrod", "oracle (optimal)"),
}


def road_figure(g: pd.DataFrame, road: str) -> bytes:
    """Small multiples of one road: a panel per rate (off-paved, collisions, reward), the
    policies as rows (composites on top, the oracle at the bottom), one marker per backend with
    its 95% half-width as a horizontal bar."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .figures import png_bytes

    policies = _policy_order(g["policy"])
    labels = _backend_order(g["label"])
    P = len(policies)
    fig = Figure(figsize=(11.0, 0.3 * P * max(1.0, len(labels) / 4) + 1.6),
                 layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3, sharey=True)
    y = np.arange(P)
    offsets = (np.arange(len(labels)) - (len(labels) - 1) / 2) * (0.7 / max(1, len(labels)))
    markers = "osD^vP*X"
    for ax, (metric, ci, name, low) in zip(axes, METRICS, strict=True):
        for k, label in enumerate(labels):
            m = g[g.label == label].groupby("policy")[[metric, ci]].mean().reindex(policies)
            ax.errorbar(m[metric], y + offsets[k], xerr=m[ci].fillna(0), fmt=markers[k % 8],
                        markersize=4, capsize=2, linewidth=1, label=label)
        for i, p in enumerate(policies):  # shade the composites' rows
            if role(p) == "composite":
                ax.axhspan(i - 0.45, i + 0.45, color="tab:red", alpha=0.07, linewidth=0)
        ax.set_title(f"{name} ({'lower' if low else 'higher'} is better)", fontsize=9)
        ax.grid(axis="x", alpha=0.3)
        ax.tick_params(labelsize=8)
    axes[0].set_yticks(y, [_display(p) for p in policies])
    for tick, p in zip(axes[0].get_yticklabels(), policies, strict=False):
        if role(p) == "composite":
            tick.set_fontweight("bold")
    axes[0].set_ylim(P - 0.5, -0.5)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center",
               ncol=len(labels), fontsize=8, frameon=False)
    fig.suptitle(road, fontsize=10)
    return png_bytes(fig)


def scatter_figure(pairs: pd.DataFrame, metric: str, stats: pd.DataFrame) -> bytes:
    """Grid (x) against each other backend (y) for one rate: a panel per backend, one point
    per (road, policy) with 95% half-widths on both axes, the line y = x, and the panel's
    agreement statistics (:func:`agreement`) in its corner."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .figures import png_bytes

    name = next(n for m, _c, n, _l in METRICS if m == metric)
    p = pairs[pairs.metric == metric]
    labels = list(_backend_order(p["backend"]))
    ncols = min(2, len(labels))
    nrows = -(-len(labels) // ncols)
    fig = Figure(figsize=(3.3 * ncols + 0.3, 3.2 * nrows + 0.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    lo = float(np.nanmin(np.r_[p["x"] - p["x_ci95"].fillna(0), p["y"] - p["y_ci95"].fillna(0)]))
    hi = float(np.nanmax(np.r_[p["x"] + p["x_ci95"].fillna(0), p["y"] + p["y_ci95"].fillna(0)]))
    pad = 0.05 * max(hi - lo, 1e-3)
    lim = (lo - pad, hi + pad)
    seen = set()
    for ax, label in zip(axes.ravel(), labels, strict=False):
        q = p[p.backend == label]
        ax.plot(lim, lim, color="grey", linewidth=0.8, linestyle="--", zorder=0)
        for r, (marker, colour, text) in _ROLE_STYLE.items():
            sel = q[q.policy.map(role) == r]
            if sel.empty:
                continue
            ax.errorbar(sel["x"], sel["y"], xerr=sel["x_ci95"].fillna(0),
                        yerr=sel["y_ci95"].fillna(0), fmt=marker, color=colour,
                        markersize=6 if r == "oracle" else 4, elinewidth=0.6, capsize=1.5,
                        alpha=0.85, label=None if r in seen else text)
            seen.add(r)
        st = stats[(stats.metric == metric) & (stats.backend == label)]
        if len(st):
            st = st.iloc[0]
            ax.text(0.03, 0.97, f"n = {st['points']}\nbias {st['bias']:+.3f}\n"
                    f"r = {st['r']:.2f}, rho = {st['rho']:.2f}\n"
                    f"within CI {st['within CI']:.0%}", transform=ax.transAxes, va="top",
                    ha="left", fontsize=7, bbox={"facecolor": "white", "alpha": 0.8,
                                                 "edgecolor": "none"})
        ax.set_xlim(lim)
        ax.set_ylim(lim)
        ax.set_aspect("equal")
        ax.set_xlabel(f"grid {name}", fontsize=8)
        ax.set_ylabel(f"{label}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(f"{label} against grid", fontsize=9)
    for ax in axes.ravel()[len(labels):]:
        ax.set_axis_off()
    handles, texts = [], []
    for ax in axes.ravel():
        for h, t_ in zip(*ax.get_legend_handles_labels(), strict=True):
            if t_ not in texts:
                handles.append(h)
                texts.append(t_)
    fig.legend(handles, texts, loc="outside lower center", ncol=len(texts), fontsize=8,
               frameon=False)
    fig.suptitle(f"{name}: grid (x) against each backend (y)", fontsize=9)
    return png_bytes(fig)


def thesis_figure(pairs: dict[str, pd.DataFrame]) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .figures import png_bytes

    fig = Figure(figsize=(7.0, 3.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(pairs), squeeze=False)[0]
    for ax, (metric, p) in zip(axes, pairs.items(), strict=True):
        comp = p.policy == COMPOSITE
        ax.scatter(p.loc[~comp, "thesis"], p.loc[~comp, "ours"], s=12, label="primitives")
        ax.scatter(p.loc[comp, "thesis"], p.loc[comp, "ours"], s=24, marker="D",
                   label="composite")
        hi = max(float(p[["thesis", "ours"]].max().max()), 1e-3) * 1.05
        ax.plot([0, hi], [0, hi], color="grey", linewidth=0.8)
        ax.set_xlabel("thesis (Appendix C)")
        ax.set_ylabel("lanegame (grid)")
        ax.set_title(metric.replace("_", " "), fontsize=9)
        ax.legend(fontsize=7)
    return png_bytes(fig)


# ----------------------------------------------------------------------------------------------
# Rendering


@dataclass
class Section:
    """``figures`` (name, PNG) then ``tables`` (name, frame); ``beside``: (figure name, PNG,
    table name, frame) shown side by side (the figure's numbers next to it)."""

    title: str
    text: list[str]
    tables: list[tuple[str, pd.DataFrame]]
    figures: list[tuple[str, bytes]]
    beside: list[tuple[str, bytes, str, pd.DataFrame]] = field(default_factory=list)
    details: list[tuple[str, pd.DataFrame]] = field(default_factory=list)  # folded in HTML


@dataclass
class Report:
    title: str
    sections: list[Section]


def _fmt_cell(v) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.4f}"
    return str(v)


def md_table(df: pd.DataFrame, index: bool = False) -> str:
    """A Markdown table of ``df`` (floats to 4 decimals, NaN blank, ``|`` escaped); with
    ``index`` the (named) index is the first column. Shared by report, reproduce and evaluate's
    ``tables.md``."""
    d = df.reset_index() if index else df
    cols = [str(c) for c in d.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in d.itertuples(index=False):
        lines.append("| " + " | ".join(_fmt_cell(v).replace("|", "\\|") for v in row) + " |")
    return "\n".join(lines)


def html_table(df: pd.DataFrame, index: bool = False) -> str:
    """The HTML table of :func:`md_table`'s cells."""
    d = df.reset_index() if index else df
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in d.columns)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt_cell(v))}</td>" for v in row)
                   + "</tr>" for row in d.itertuples(index=False))
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _pm(v: float, h: float) -> str:
    """``value ± half-width`` (just the value when the half-width is unknown)."""
    v, h = float(v), float(h)
    if math.isnan(v):
        return ""
    return f"{v:.4f}" if math.isnan(h) else f"{v:.4f} ± {h:.4f}"


def _flatten(d: dict, prefix: str = "") -> list[tuple[str, str]]:
    out = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _flatten(v, key + ".")
        elif isinstance(v, list | tuple):
            out.append((key, " ".join(map(str, v))))
        else:
            out.append((key, "" if v is None else str(v)))
    return out


def settings_section(manifest: dict, t: pd.DataFrame) -> Section:
    """The settings that produced the numbers, from the run's ``manifest.json`` (its
    command, configuration, budgets, seed and package versions)."""
    if not manifest:
        return Section("Settings", ["The run has no manifest.json: its settings are unknown."],
                       [], [])
    rows = []
    if "argv" in manifest:
        rows.append(("command line", " ".join(map(str, manifest["argv"]))))
    for k in ("suite", "suite_source", "seed"):
        if k in manifest:
            rows.append((k, str(manifest[k])))
    if isinstance(manifest.get("settings"), dict):
        rows += _flatten(manifest["settings"], "settings.")
    if isinstance(manifest.get("config"), dict):
        rows.append(("config", ", ".join(f"{k}={v}" for k, v in _flatten(manifest["config"])
                                         if k not in ("suite", "out"))))
    run = [f"{k} {manifest[k]}" for k in ("started", "seconds", "tasks", "done", "failed")
           if k in manifest]
    if run:
        rows.append(("run", ", ".join(run)))
    if isinstance(manifest.get("versions"), dict):
        rows.append(("versions", ", ".join(f"{k} {v}" for k, v in manifest["versions"].items())))
    if "platform" in manifest:
        rows.append(("platform", str(manifest["platform"])))
    text = ["From the run's manifest.json: the budgets under settings.* produced every number "
            "below (steps and replicates per policy, Phase 1/Phase 2 iterations, demonstrations, "
            "calibration steps)."]
    per_row = [c for c in ("steps", "replicates", "learner", "seed") if c in t]
    if per_row:
        text.append("Per row of the metrics table: " + "; ".join(
            f"{c} {', '.join(map(str, sorted(t[c].dropna().unique(), key=_natural)))}"
            for c in per_row) + ".")
    return Section("Settings", text, [("manifest", pd.DataFrame(rows, columns=["setting",
                                                                              "value"]))], [])


def overview_section(comp: pd.DataFrame, t: pd.DataFrame) -> Section:
    """Each composite against the best primitive, per road and backend (the summary's
    numbers)."""
    if comp.empty:
        return Section("Composites against the primitives",
                       ["No policy named composite* in this run."], [], [])
    ov = comp.copy()
    ov["reward ± CI"] = [_pm(v, h) for v, h in zip(ov.reward, ov.reward_ci95, strict=True)]
    ov["best primitive ± CI"] = [_pm(v, h)
                                 for v, h in zip(ov.best_reward, ov.best_ci95, strict=True)]
    ov["difference ± CI"] = [_pm(v, h) for v, h in zip(ov["diff"], ov.diff_ci95, strict=True)]
    ov["rank"] = [f"{r} of {n}" for r, n in zip(ov["rank"], ov["learners"], strict=True)]
    cols = (["variant"] if t["variant"].nunique() > 1 else []) + [
        "road", "backend", "composite", "reward ± CI", "best_primitive",
        "best primitive ± CI", "difference ± CI", "verdict", "rank"]
    if ov["oracle_reward"].notna().any():
        ov["oracle ± CI"] = [_pm(v, h)
                             for v, h in zip(ov.oracle_reward, ov.oracle_ci95, strict=True)]
        cols.append("oracle ± CI")
    order = _backend_order(t["label"])
    comps = _policy_order(ov["composite"])
    ov = ov.iloc[sorted(range(len(ov)), key=lambda i: (
        str(ov["variant"].iloc[i]), _natural(ov["road"].iloc[i]),
        order.index(ov["backend"].iloc[i]), comps.index(ov["composite"].iloc[i])))]
    ov = ov[cols].rename(columns={"best_primitive": "best primitive"})
    # at a glance: one row per (road, composite), one column per backend
    mark = {"better": "better", "within CI": "≈ within CI", "worse": "worse", "": ""}
    glance = comp.assign(cell=[f"{mark[v]} ({d:+.3f})" if v else ""
                               for v, d in zip(comp.verdict, comp["diff"], strict=True)])
    index = (["variant"] if t["variant"].nunique() > 1 else []) + ["road", "composite"]
    glance = glance.pivot_table(index=index, columns="backend", values="cell",
                                aggfunc="first").reindex(columns=[
                                    b for b in order if b in set(comp.backend)])
    glance = glance.reset_index()
    glance = glance.iloc[sorted(range(len(glance)), key=lambda i: (
        _natural(glance["road"].iloc[i]), comps.index(glance["composite"].iloc[i])))]
    glance.columns.name = None
    return Section(
        "Composites against the primitives",
        ["Per road and backend, each composite's reward per step against the best primitive's "
         "(mean ± 95% half-width over replicates; the difference's half-width combines both in "
         "quadrature): better / ≈ within CI / worse, with the difference in brackets. The "
         "detailed table gives both rewards, the best primitive's name and the rank among the "
         "learners (composites and primitives; the oracle and baselines are not counted)."],
        [("at a glance: verdict (composite - best primitive)", glance)], [],
        details=[("composites against the best primitive, in detail", ov)])


def grid_vs_simulators_section(pairs: pd.DataFrame, agree: pd.DataFrame,
                               t: pd.DataFrame) -> Section:
    """Does a policy's rate on a simulator match its rate on the grid? One scatter figure per
    rate, its agreement statistics beside it."""
    title = "Grid against the simulators"
    if pairs.empty:
        return Section(title, ["Needs the grid and at least one other backend; this run has "
                               + ", ".join(_backend_order(t.label)) + "."], [], [])
    beside = []
    for metric, _ci, name, _low in METRICS:
        st = agree[agree.metric == metric].drop(columns="metric")
        if st.empty:
            continue
        beside.append((f"grid-vs-{metric}", scatter_figure(pairs, metric, agree),
                       f"{name}: agreement with the grid", st))
    return Section(title, [
        "x: the policy's rate on the grid; y: the same policy on the same road on each other "
        "backend (highway-env, SUMO, and the grid driven with traffic calibrated on each). Points "
        "on the dashed line y = x agree; bars are 95% half-widths. Statistics: bias = mean of "
        "y - x, r = Pearson, rho = Spearman, within CI = share of points whose difference lies "
        "within its 95% half-width."], [], [], beside)


def roads_section(t: pd.DataFrame, manifest: dict) -> Section:
    """The terrain of the run's roads (the suite's road files, else the built-in roads)."""
    roads, missing = _run_roads(sorted(t["road"].unique(), key=_natural), manifest)
    if not roads:
        return Section("Roads", [f"Terrain not available for {', '.join(missing)}."], [], [])
    from .figures import png_bytes, roads_figure

    text = ["Terrain per road (rows in driving order, lanes 1..L left to right), region "
            "boundaries dashed (docs/model.md section 7)."]
    if missing:
        text.append(f"Not drawn (road file not found): {', '.join(missing)}.")
    return Section("Roads", text, [], [("roads", png_bytes(roads_figure(roads)))])


def _run_roads(names: list[str], manifest: dict):
    """The roads the run names: from its suite (``manifest["suite_source"]``) when it can be
    read, else the built-in road of that name. Reading the road definitions is not a
    recomputation: the terrain is an input."""
    from ..scenarios import builtin_road_names, load_road, load_suite

    by_name = {}
    source = str(manifest.get("suite_source", ""))
    if source:
        try:
            suite = load_suite(source.removeprefix("builtin:"))
            for road in suite.evaluation_roads() + suite.basis_roads():
                by_name.setdefault(road.name, road)
        except (UserError, OSError):
            pass
    builtin = set(builtin_road_names())
    roads, missing = [], []
    for n in names:
        if n not in by_name and n in builtin:
            by_name[n] = load_road(n)
        (roads.append(by_name[n]) if n in by_name else missing.append(n))
    return roads, missing


def _rates_long(g: pd.DataFrame) -> pd.DataFrame:
    """Rows: (policy, backend) in the figure's order; columns: the three rates, ``value ±
    ci95``."""
    m = g.groupby(["policy", "label"]).mean(numeric_only=True)
    rows = []
    for p in _policy_order(g["policy"]):
        for label in _backend_order(g["label"]):
            if (p, label) not in m.index:
                continue
            row = {"policy": _display(p), "backend": label}
            for metric, ci, name, _low in METRICS:
                row[name] = _pm(m.loc[(p, label), metric], m.loc[(p, label), ci])
            rows.append(row)
    return pd.DataFrame(rows)


def build_report(run_dir: Path) -> Report:
    """Everything the report shows, computed from ``run_dir``'s files."""
    table, calibrations, manifest = load_run(run_dir)
    if table.empty:
        raise UserError(f"{run_dir}: metrics: no rows (did every task fail? see ledger.sqlite)")
    t = _labels(table)
    reference = reference_tables()
    rho = rank_correlations(t)
    comp = composite_comparison(t)
    pairs = grid_pairs(t)
    agree = agreement(pairs)
    sections = []
    title = f"lanegame report: {manifest.get('suite', Path(run_dir).name)}"
    sections.append(Section("Summary", summary_lines(t, rho, comp, reference, agree), [], []))
    sections.append(settings_section(manifest, t))
    sections.append(overview_section(comp, t))
    sections.append(grid_vs_simulators_section(pairs, agree, t))
    sections.append(roads_section(t, manifest))

    for (variant, road), g in sorted(t.groupby(["variant", "road"], sort=False),
                                     key=lambda kv: (kv[0][0], _natural(kv[0][1]))):
        name = road + (f" ({variant})" if variant else "")
        steps = sorted(g["steps"].unique()) if "steps" in g else []
        reps = sorted(g["replicates"].unique()) if "replicates" in g else []
        text = [(f"{len(g['policy'].unique())} policies on {', '.join(_backend_order(g.label))}; "
                f"steps {', '.join(map(str, steps))}; replicates {', '.join(map(str, reps))}. "
                 "Composites (shaded, bold) on top; the oracle, when present, at the bottom.")]
        tables = [("rates (the figure's numbers)", _rates_long(g))]
        exact = [c for c in ("exact_off_paved_rate", "exact_collision_rate") if c in g]
        if exact and g[exact].notna().any().any():
            e = g.dropna(subset=exact).groupby(["policy", "label"], as_index=False)[exact].mean()
            tables.append(("exact long-run rates (road model)", e))
        sections.append(Section(f"Road {name}", text, [],
                                [(f"{road}-{variant}" if variant else road,
                                  road_figure(g, name))], details=tables))

    r = rho.copy()
    if not r.empty and r["rho"].notna().any():
        r["pair"] = r["a"] + " vs " + r["b"]
        wide = r.pivot_table(index=["variant", "road"], columns=["metric", "pair"],
                             values="rho", aggfunc="mean", dropna=False)
        wide.columns = [f"{m.split('_')[0]} {p}" for m, p in wide.columns]
        wide = wide.reset_index()
        wide = wide.iloc[sorted(range(len(wide)), key=lambda i: _natural(wide["road"].iloc[i]))]
        if t["variant"].nunique() <= 1:
            wide = wide.drop(columns="variant")
        # one row per pair of backends, a column per rate (and how many roads it averages)
        agg = r.groupby(["pair", "metric"])["rho"].agg(["mean", "count"])
        mean = agg["mean"].unstack("metric")
        mean = mean[[m for m, *_ in METRICS if m in mean.columns]]
        mean.columns = [f"{n.split(' rate')[0].split(' per')[0]} rho" for m, _c, n, _l in METRICS
                        if m in mean.columns]
        mean["roads"] = agg["count"].groupby(level="pair").max()
        pairs_order = [f"{a} vs {b}" for a, b in itertools.combinations(
            _backend_order(t["label"]), 2)]
        mean = mean.reindex([p for p in pairs_order if p in mean.index]).reset_index()
        sections.append(Section(
            "Rank correlation between backends",
            [("Spearman's rho of the policies' ordering on each road (1: the same order; "
             "-1: reversed; blank: fewer than 3 shared policies or a constant column).")],
            [("mean over roads", mean)], [], details=[("per road", wide)]))
    else:
        sections.append(Section("Rank correlation between backends",
                                ["Needs at least two backends with 3 or more shared policies; "
                                 "this run has " + ", ".join(_backend_order(t.label)) + "."],
                                [], []))

    if calibrations:
        rows = []
        for c in calibrations:
            lo, hi = c.get("spawn_ci95", [float("nan")] * 2)
            row = {"backend": c.get("backend", ""), "file": c["_file"],
                   "spawn p": _pm(c.get("spawn_probability", float("nan")), float("nan")),
                   "spawn p 95% CI": f"[{lo:.4f}, {hi:.4f}]",
                   "configured p": c.get("configured", {}).get("spawn_probability", "")}
            for j, (w, ci) in enumerate(zip(c.get("lane_weights", []),
                                            c.get("lane_weights_ci95", []), strict=False)):
                row[f"lane {j + 1}"] = f"{w:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]"
            row["arrivals"] = c.get("arrivals", "")
            rows.append(row)
        sections.append(Section("Calibrated traffic",
                                [("Grid traffic estimated from each simulator's observed "
                                 "arrivals (maximum likelihood, Wilson 95% intervals); the "
                                 "grid@<simulator> rows are driven with it.")],
                                [("calibration", pd.DataFrame(rows))], []))
    else:
        sections.append(Section("Calibrated traffic", ["This run holds no calibration."],
                                [], []))

    grid = t[t.label == "grid"]
    pairs = {m: _thesis_pairs(grid, ref, m) for m, ref in reference.items()}
    pairs = {m: p for m, p in pairs.items() if len(p)}
    if pairs:
        tables = []
        for metric, p in pairs.items():
            wide = p.assign(diff=p["ours"] - p["thesis"])
            wide = wide.iloc[sorted(range(len(wide)), key=lambda i: (
                _natural(wide["road"].iloc[i]), _policy_order(p.policy).index(
                    wide["policy"].iloc[i])))]
            tables.append((metric.replace("_", " "), wide))
        sections.append(Section(
            "Thesis beside ours",
            [("Thesis Appendix C (Table C.1 off-paved, C.2 collisions; 4,500 steps per policy) "
             "beside our grid rates (means over replicates).")],
            [], [("thesis-vs-ours", thesis_figure(pairs))], details=tables))
    else:
        why = ("the reference tables are not installed" if not reference else
               "no grid rows with the thesis's roads and policies")
        sections.append(Section("Thesis beside ours", [f"Nothing to compare: {why}."], [], []))
    from .robustness import robustness_sections  # traffic modes: their own module

    sections.extend(robustness_sections(table))
    return Report(title, sections)


_CSS = """body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.6em 0 1.2em;font-size:0.85em}
th,td{border:1px solid #bbb;padding:2px 6px;text-align:right}th{background:#eee}
td:first-child{text-align:left}img{max-width:100%;display:block;margin:0.5em 0}
h2{border-bottom:1px solid #ccc;margin-top:1.6em}
.beside{display:flex;gap:1.2em;align-items:flex-start}.beside img{max-width:60%}
.scroll{overflow-x:auto;max-width:100%}summary{cursor:pointer;margin:0.4em 0}"""


def _slug(s: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in s)


def write_report(report: Report, run_dir: Path) -> tuple[Path, Path]:
    """Write ``report.md`` (+ ``report/*.png``) and the self-contained ``report.html``."""
    run_dir = Path(run_dir)
    md = [f"# {report.title}", ""]
    body = [f"<h1>{html.escape(report.title)}</h1>"]
    for sec in report.sections:
        md += [f"## {sec.title}", ""]
        body.append(f"<h2>{html.escape(sec.title)}</h2>")
        if sec.title == "Summary":
            md += [f"- {x}" for x in sec.text] + [""]
            body.append("<ul>" + "".join(f"<li>{html.escape(x)}</li>" for x in sec.text)
                        + "</ul>")
        else:
            md += [*sec.text, ""]
            body += [f"<p>{html.escape(x)}</p>" for x in sec.text]
        for name, fig in sec.figures:
            fname = f"report/{_slug(name)}.png"
            atomic_write_bytes(run_dir / fname, fig)
            md += [f"![{name}]({fname})", ""]
            data = base64.b64encode(fig).decode("ascii")
            body.append(f'<img alt="{html.escape(name)}" src="data:image/png;base64,{data}">')
        for name, df in sec.tables:
            md += [f"*{name}*", "", md_table(df), ""]
            body += [f"<p><em>{html.escape(name)}</em></p>",
                     f'<div class="scroll">{html_table(df)}</div>']
        for name, df in sec.details:
            md += [f"*{name}*", "", md_table(df), ""]
            body.append(f"<details><summary><em>{html.escape(name)}</em> ({len(df)} rows)"
                        f'</summary><div class="scroll">{html_table(df)}</div></details>')
        for name, fig, tname, df in sec.beside:
            fname = f"report/{_slug(name)}.png"
            atomic_write_bytes(run_dir / fname, fig)
            md += [f"![{name}]({fname})", "", f"*{tname}*", "", md_table(df), ""]
            data = base64.b64encode(fig).decode("ascii")
            body.append(f'<div class="beside"><img alt="{html.escape(name)}" '
                        f'src="data:image/png;base64,{data}"><div><p><em>'
                        f'{html.escape(tname)}</em></p>{html_table(df)}</div></div>')
    stamp = time.strftime("%Y-%m-%d %H:%M:%S")
    md += [f"Built by `lanegame report` on {stamp} from the run's files only.", ""]
    body.append(f"<p><small>Built by lanegame report on {stamp} from the run's files "
                f"only.</small></p>")
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(report.title)}</title><style>{_CSS}</style></head>"
            "<body>\n" + "\n".join(body) + "\n</body></html>\n")
    md_path, html_path = run_dir / "report.md", run_dir / "report.html"
    atomic_write_text(md_path, "\n".join(md))
    atomic_write_text(html_path, page)
    return md_path, html_path
