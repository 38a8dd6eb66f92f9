"""The verdicts of an evaluation (docs/model.md sections 5 and 9), computed from its tables:
what a report states, as tables. From the per-replicate table (``replicates.csv``) the paired
verdicts of each composite against every primitive (:func:`comparisons`, with Holm's
correction; exact on the grid), the calibrated grid's equivalence with each simulator
(:func:`agreement_tests`, TOST against the grid's exact expectation), the aggregates across
roads (:func:`aggregates`, stratified bootstrap) and every policy against the demonstrator
(:func:`expert_comparisons`); from the metrics table the grid's exact values against its
drives (:func:`model_check`) and the descriptive comparisons (each composite against the best
primitive within the unpaired 95% CI of the difference, for runs written without replicates;
the grid against each simulator; the rank correlation of the policies' orderings between
backends). :func:`verdicts` computes the tables a run writes, one :class:`Verdicts`; the
evaluation (:func:`lanegame.pipeline.evaluate.evaluate_roads`) returns it in its result, a
batch computes it from its tasks' tables. Pure functions of tables; the evaluation layer
writes them (:func:`lanegame.evaluation.runs.write_stat_tables`) and words them
(:mod:`lanegame.evaluation.compare`). The policies' parts come from
:mod:`lanegame.pipeline.roles`. Over 500 lines on purpose: the descriptive comparisons of the
metrics table and the tests of the per-replicate table share the orderings, the grouping keys
and the column lists, and each is a short pure function of its own.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import pandas as pd

from ..seeds import generator
from .roles import EXPERT, ORACLE, Role, is_primitive, policy_order, role_of

__all__ = [
    "AGGREGATE_COLUMNS", "AGREEMENT_COLUMNS", "COMPARISON_COLUMNS", "EXACT_TIE",
    "EXPERT_COLUMNS", "MARGIN", "MARGINS", "METRICS", "MODEL_CHECK_COLUMNS", "RATES",
    "TOLERANCES", "Verdicts", "agreement", "agreement_counts", "agreement_tests", "aggregates",
    "backend_label", "backend_order", "best_rows", "comparisons", "composite_comparison",
    "diff_half", "exact_values", "exact_verdict", "expert_comparisons", "grid_pairs",
    "evaluation_verdicts", "headline_composite", "model_check", "paired_headline",
    "rank_correlations", "verdicts",
]

METRICS = (  # column, its CI column, label, lower is better
    ("off_paved_rate", "off_paved_ci95", "off-paved rate", True),
    ("collision_rate", "collision_ci95", "collision rate", True),
    ("reward_per_step", "reward_ci95", "reward per step", False),
)



def backend_order(labels) -> list[str]:
    first = ["grid", "highway", "sumo"]
    ls = set(labels)
    return [b for b in first if b in ls] + sorted(ls - set(first))


def rank_correlations(t: pd.DataFrame) -> pd.DataFrame:
    """Spearman's rho of the policies' ordering between each pair of backends, per variant,
    road and metric. Rows: ``variant, road, metric, a, b, rho, policies``; ``rho`` is NaN when
    fewer than 3 policies are shared or one ordering is constant."""
    from scipy.stats import spearmanr

    rows = []
    for (variant, road), g in t.groupby(["variant", "road"], sort=False):
        labels = backend_order(g["label"])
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


def diff_half(*h) -> float:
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
        order = policy_order(m.index)
        comps = [p for p in order if role_of(p) is Role.COMPOSITE]
        prims = [p for p in order if is_primitive(p)]
        if not comps:
            continue
        learners = m.loc[comps + prims, "reward_per_step"]
        best = m.loc[prims, "reward_per_step"].idxmax() if prims else None
        for c in comps:
            r, h = float(m["reward_per_step"].at[c]), float(m["reward_ci95"].at[c])
            row = {"variant": variant, "road": road, "backend": label, "composite": c,
                   "reward": r, "reward_ci95": h, "best_primitive": best or "",
                   "best_reward": np.nan, "best_ci95": np.nan, "diff": np.nan,
                   "diff_ci95": np.nan, "verdict": "",
                   "rank": int((learners > r).sum()) + 1, "learners": len(learners),
                   "oracle_reward": np.nan, "oracle_ci95": np.nan}
            if best is not None:
                br, bh = float(m["reward_per_step"].at[best]), float(m["reward_ci95"].at[best])
                half = diff_half(h, bh)
                row.update(best_reward=br, best_ci95=bh, diff=r - br, diff_ci95=half,
                           verdict=_verdict(r - br, half))
            if ORACLE in m.index:
                row.update(oracle_reward=float(m["reward_per_step"].at[ORACLE]),
                           oracle_ci95=float(m["reward_ci95"].at[ORACLE]))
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
        policy_order(score["composite"]).index(score["composite"].iloc[i])))]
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
    for label in backend_order(m["label"]):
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
        half = [diff_half(a, b) for a, b in zip(g["x_ci95"], g["y_ci95"], strict=True)]
        r = rho = float("nan")
        if len(g) >= 3 and g["x"].nunique() > 1 and g["y"].nunique() > 1:
            r = float(pearsonr(g["x"], g["y"]).statistic)
            rho = float(spearmanr(g["x"], g["y"]).statistic)
        rows.append({"metric": metric, "backend": label, "points": len(g),
                     "bias": float(d.mean()), "mean |y - x|": float(d.abs().mean()),
                     "RMSE": float(np.sqrt((d ** 2).mean())), "r": r, "rho": rho,
                     "within CI": float(np.mean(d.abs().to_numpy() <= np.array(half)))})
    return pd.DataFrame(rows, columns=cols)


# ---------------------------------------------------------------------------------------------
# Paired verdicts, equivalence and aggregates from the per-replicate table (docs/model.md
# section 9). ``reps`` has the columns of ``replicates.csv`` (lanegame.pipeline.evaluate
# .REPLICATE_COLUMNS), and in a batch also the task's columns (calibrated_on, learner, seed
# sweep settings); every column that is not a rate or a drive's own label is a grouping key.

RATES = ("off_paved_rate", "collision_rate", "reward_per_step")

#: Margins of the grid-vs-simulator equivalence tests, per step (docs/model.md section 9).
MARGINS = {"off_paved_rate": 0.02, "collision_rate": 0.002, "reward_per_step": 0.03}

#: Margin of the paired composite-vs-primitive verdicts, reward per step.
MARGIN = 0.01

COMPARISON_COLUMNS = ["road", "backend", "traffic", "policy", "baseline", "diff", "diff_low",
                      "diff_high", "verdict", "best", "n", "p_worse", "p_worse_holm",
                      "worse_holm", "method"]

#: A difference of exact long-run values within this is a tie (rounding of the exact
#: evaluation, docs/model.md section 5.3), per step.
EXACT_TIE = 1e-9
AGREEMENT_COLUMNS = ["road", "policy", "simulator", "traffic", "metric", "grid_exact",
                     "sim_mean", "low", "high", "margin", "verdict", "drives", "n", "p", "steps"]
AGGREGATE_COLUMNS = ["backend", "traffic", "policy", "statistic", "roads", "value", "low",
                     "high"]

_DRIVE_COLUMNS = {"policy", "replicate", "seed", "steps", "backend", "calibrated_on", "task",
                  "kind", *RATES}


def backend_label(t: pd.DataFrame) -> pd.Series:
    """``backend`` with ``@<simulator>`` for the grid driven with a simulator's calibrated
    traffic (a batch's ``grid-calibrated`` rows, ``calibrated_on`` set)."""
    on = (t["calibrated_on"].fillna("").astype(str) if "calibrated_on" in t
          else pd.Series("", index=t.index))
    return t["backend"].astype(str) + np.where(on != "", "@" + on, "")


def _keys(reps: pd.DataFrame) -> list[str]:
    """The grouping columns of a per-replicate table: backend label, traffic, road, then any
    other column (a batch's learner, seed or swept setting)."""
    rest = [c for c in reps.columns if c not in _DRIVE_COLUMNS | {"label", "road", "traffic"}]
    return ["label", "traffic", "road", *rest]


def _wide(g: pd.DataFrame, metric: str) -> pd.DataFrame:
    """policy x replicate of ``metric`` (replicates paired by index)."""
    return g.pivot_table(index="policy", columns="replicate", values=metric, aggfunc="mean")


def exact_values(metrics: pd.DataFrame | None, keys: list[str], key: dict, metric: str
                 ) -> dict[str, float]:
    """policy -> the exact long-run value of ``metric`` (``exact_<metric>`` of the metrics
    rows, docs/model.md section 5.3) in the cell ``key`` (the grouping columns ``keys`` of a
    per-replicate table, ``label`` the backend label); empty when the cell has none (a
    simulator, or a run written before the column)."""
    col = "exact_" + metric
    if metrics is None or metrics.empty or col not in metrics:
        return {}
    m = metrics
    on = m["label"] if "label" in m else backend_label(m)
    sel = on.astype(str) == str(key["label"])
    for c in keys:
        if c != "label" and c in m:
            v = key[c]
            sel &= (m[c].isna() if (isinstance(v, float) and math.isnan(v))
                    else m[c].astype(str) == str(v))
    g = m[sel & m[col].notna()]
    return {str(p): float(v) for p, v in zip(g["policy"], g[col], strict=True)}


def exact_verdict(diff: float, margin: float) -> str:
    """The verdict of an exact difference (no interval; docs/model.md section 9.3), as
    :func:`lanegame.stats.paired_verdict` words an interval shrunk to the point ``diff``:
    ``better`` / ``worse`` beyond :data:`EXACT_TIE`, else ``equivalent`` (``tied`` when
    ``margin`` is 0)."""
    if diff > EXACT_TIE:
        return "better"
    if diff < -EXACT_TIE:
        return "worse"
    return "equivalent" if margin > 0 else "tied"


def comparisons(reps: pd.DataFrame, margin: float = MARGIN, level: float = 0.95,
                metrics: pd.DataFrame | None = None) -> pd.DataFrame:
    """Each composite against every primitive, per (backend, traffic, road, ...): the paired t
    interval of the per-replicate reward-per-step differences (composite minus primitive) and
    its verdict (:func:`lanegame.stats.paired_verdict`: better / worse / tied / equivalent
    within ``margin``). ``best`` marks the row against the best primitive (highest mean
    reward); ``p_worse`` is the one-sided p-value of "the composite is worse" and
    ``p_worse_holm`` its Holm adjustment across the road's primitives, so "never worse than
    any primitive" (no ``worse_holm``) holds at 5% family-wise. Composites and primitives are
    picked by :func:`lanegame.pipeline.roles.role_of`, whatever their names.

    Where ``metrics`` holds the cell's exact long-run rewards (the grid, whose every policy's
    value is known: ``exact_reward_per_step``), the row is the exact difference instead
    (``method`` ``exact``; ``diff_low = diff_high = diff``, the verdict of
    :func:`exact_verdict`, ``p_worse`` 0 for a worse row and 1 otherwise, ``best`` the
    primitive of the highest exact reward); elsewhere ``method`` is ``paired t``."""
    from ..stats import holm, paired

    if reps.empty:
        return pd.DataFrame(columns=COMPARISON_COLUMNS)
    t = reps.copy()
    t["label"] = backend_label(t)
    keys = _keys(t)
    rows = []
    for k, g in t.groupby(keys, sort=False, dropna=False):
        key = dict(zip(keys, k, strict=True))
        w = _wide(g, "reward_per_step")
        order = policy_order(w.index)
        comps = [p for p in order if role_of(p) is Role.COMPOSITE]
        prims = [p for p in order if is_primitive(p)]
        if not comps or not prims:
            continue
        ex = exact_values(metrics, keys, key, "reward_per_step")
        exact = all(p in ex for p in comps + prims)
        best = (max(prims, key=lambda p: ex[p]) if exact
                else w.loc[prims].mean(axis=1).idxmax())
        # rows as arrays once: pandas indexing per pair was most of a run's statistics
        x = {p: w.loc[p].to_numpy(dtype=float) for p in comps + prims}
        for c in comps:
            block = []
            for p in prims:
                both = ~(np.isnan(x[c]) | np.isnan(x[p]))  # replicates both drove
                if exact:
                    d = ex[c] - ex[p]
                    v = exact_verdict(d, margin)
                    block.append({**{x: key[x] for x in keys if x != "label"},
                                  "backend": key["label"], "policy": c, "baseline": p,
                                  "diff": d, "diff_low": d, "diff_high": d, "verdict": v,
                                  "best": p == best, "n": int(both.sum()),
                                  "p_worse": 0.0 if v == "worse" else 1.0,
                                  "method": "exact"})
                    continue
                r = paired(x[c][both], x[p][both], margin, level)
                block.append({**{x: key[x] for x in keys if x != "label"},
                              "backend": key["label"], "policy": c, "baseline": p,
                              "diff": r.diff, "diff_low": r.low, "diff_high": r.high,
                              "verdict": r.verdict, "best": p == best, "n": r.n,
                              "p_worse": r.p_worse, "method": "paired t"})
            adj = holm([b["p_worse"] for b in block])
            for b, a in zip(block, adj, strict=True):
                b["p_worse_holm"] = float(a)
                b["worse_holm"] = bool(np.isfinite(a) and a < 1 - level)
            rows.extend(block)
    extra = [c for c in keys if c not in ("label", "traffic", "road")]
    return pd.DataFrame(rows, columns=COMPARISON_COLUMNS + extra)


def best_rows(comp: pd.DataFrame) -> pd.DataFrame:
    """The rows of :func:`comparisons` against each road's best primitive."""
    return comp[comp["best"].astype(bool)] if len(comp) else comp


def _se_floor(x: np.ndarray, steps: int, alpha: float) -> float:
    """The least standard error of a simulator's mean collision rate over ``n`` drives of
    ``steps`` steps (docs/model.md section 9.4). Collisions are rare events of the traffic,
    not of the terrain: the binomial standard error of the pooled rate, ``sqrt(p (1 - p) /
    (n steps))``, bounds it from below (two drives with one collision each would otherwise
    give a zero-width interval); a rate never observed gets the rule of three (``3 / (n
    steps)``, the one-sided 95% upper bound of a rate with no event) as its one-sided bound.
    (The off-paved rate has no such floor: a policy that keeps its lanes drives the same
    terrain in every drive, and its rate has no spread.)"""
    from scipy.stats import t as student

    n = x.size
    if n < 2:
        return 0.0
    p = float(np.mean(x))
    if p <= 0:
        return 3.0 / (n * steps) / float(student.ppf(1 - alpha, n - 1))
    return math.sqrt(p * (1 - p) / (n * steps))


def agreement_tests(reps: pd.DataFrame, metrics: pd.DataFrame, margins: dict | None = None,
                    alpha: float = 0.05) -> pd.DataFrame:
    """The calibrated grid against each simulator as equivalence tests (TOST at ``alpha``,
    :func:`lanegame.stats.tost`): per (road, policy, simulator, traffic, metric), the
    simulator's per-replicate rates against the calibrated grid's **exact** expectation of a
    drive of the same length (``horizon_*`` of the ``grid@<simulator>`` metrics rows: no Monte
    Carlo noise on the grid side). ``low``/``high`` is the 90% interval of the simulator's
    mean (equivalent when inside ``grid_exact +- margin``); ``different`` when the 95% one lies
    wholly outside; ``drives`` the drives that would decide an inconclusive row at the
    observed spread. ``margins`` per metric, default :data:`MARGINS`."""
    from ..stats import tost

    margins = {**MARGINS, **(margins or {})}
    if reps.empty or metrics.empty or "horizon_reward_per_step" not in metrics:
        return pd.DataFrame(columns=AGREEMENT_COLUMNS)
    m = metrics.copy()
    m["label"] = backend_label(m)
    cal = m[m["label"].str.contains("@") & m["horizon_reward_per_step"].notna()]
    t = reps.copy()
    t["label"] = backend_label(t)
    rows = []
    for r in cal.itertuples(index=False):
        sim = str(r.label).split("@", 1)[1]
        g = t[(t.label == sim) & (t.road == r.road) & (t.policy == r.policy)
              & (t.traffic.astype(str) == str(r.traffic))]
        if g.empty:
            continue
        steps = int(g["steps"].iloc[0])
        coll = _se_floor(g["collision_rate"].to_numpy(dtype=float), steps, alpha)
        # a collision moves the reward by 1.5 (from +0.5 to -1, docs/model.md section 5.1)
        floors = {"off_paved_rate": 0.0, "collision_rate": coll, "reward_per_step": 1.5 * coll}
        for metric in RATES:
            x = g[metric].to_numpy(dtype=float)
            exact = float(getattr(r, "horizon_" + metric))
            e = tost(x, exact, margins[metric], alpha, floors[metric])
            rows.append({"road": r.road, "policy": r.policy, "simulator": sim,
                         "traffic": r.traffic, "metric": metric, "grid_exact": exact,
                         "sim_mean": e.mean, "low": e.low, "high": e.high,
                         "margin": margins[metric], "verdict": e.verdict, "drives": e.drives,
                         "n": x.size, "p": e.p, "steps": steps})
    return pd.DataFrame(rows, columns=AGREEMENT_COLUMNS).drop_duplicates(
        subset=["road", "policy", "simulator", "traffic", "metric"], ignore_index=True)


def agreement_counts(agr: pd.DataFrame) -> pd.DataFrame:
    """Per simulator and traffic mode: rows, ``equivalent``, ``different``, ``inconclusive``
    and the share equivalent, the budget of the tests (``steps`` per drive and ``drives`` per
    row, medians; ``steps`` blank for an ``agreement.csv`` written without it); per metric
    beside them (``<metric>_equivalent`` etc.)."""
    cols = ["simulator", "traffic", "rows", "equivalent", "different", "inconclusive",
            "share_equivalent", "median_drives", "steps", "drives"]
    out = []
    for (sim, mode), g in agr.groupby(["simulator", "traffic"], sort=False):
        v = g["verdict"]
        inc = g.loc[v == "inconclusive", "drives"]
        row = {"simulator": sim, "traffic": mode, "rows": len(g),
               "equivalent": int((v == "equivalent").sum()),
               "different": int((v == "different").sum()),
               "inconclusive": int((v == "inconclusive").sum()),
               "share_equivalent": float((v == "equivalent").mean()),
               "median_drives": float(inc[inc > 0].median()) if (inc > 0).any() else math.nan,
               "steps": (float(g["steps"].median()) if "steps" in g and g["steps"].notna().any()
                         else math.nan),
               "drives": float(g["n"].median()) if "n" in g and len(g) else math.nan}
        for metric in RATES:
            gv = g.loc[g.metric == metric, "verdict"]
            for word in ("equivalent", "different", "inconclusive"):
                row[f"{metric}_{word}"] = int((gv == word).sum())
        out.append(row)
    extra = [f"{m}_{w}" for m in RATES for w in ("equivalent", "different", "inconclusive")]
    return pd.DataFrame(out, columns=cols + extra)


def aggregates(reps: pd.DataFrame, gaps: pd.DataFrame | None = None,
               level: float = 0.95, n_resamples: int = 2000, seed: int = 0) -> pd.DataFrame:
    """Across roads, after rliable (Agarwal et al. 2021), with stratified bootstrap intervals
    over roads and replicates (:func:`lanegame.stats.stratified_bootstrap`), per (backend,
    traffic, ...) and composite: ``mean_reward`` (reward per step, every road weighing the
    same), ``p_beats_best`` (the probability that the composite's drive beats the best
    primitive's drive of the same replicate on a random (road, replicate); ties count a half)
    and, where ``gaps`` holds each road's exact random and optimal rewards
    (:func:`lanegame.pipeline.evaluate.gap_table`), ``mean_gap_closed`` (per replicate
    ``(reward - random) / (optimal - random)``)."""
    from ..stats import stratified_bootstrap

    if reps.empty:
        return pd.DataFrame(columns=AGGREGATE_COLUMNS)
    t = reps.copy()
    t["label"] = backend_label(t)
    keys = [k for k in _keys(t) if k != "road"]
    norm = {}
    # pandas-stubs types an itertuples field as the union of every dtype's scalar
    r: Any
    if gaps is not None and len(gaps):
        for r in gaps.drop_duplicates("road").itertuples(index=False):
            span = r.optimal_reward_per_step - r.random_reward_per_step
            if span > 0:
                norm[r.road] = (r.random_reward_per_step, span)
    rng = generator(seed)
    rows = []
    for k, g in t.groupby(keys, sort=False, dropna=False):
        key = dict(zip(keys, k, strict=True))
        per_road = {road: _wide(gr, "reward_per_step") for road, gr in g.groupby("road",
                                                                                 sort=False)}
        comps = [p for p in policy_order(g["policy"]) if role_of(p) is Role.COMPOSITE]
        for c in comps:
            stats: dict[str, list[np.ndarray]] = {"mean_reward": [], "p_beats_best": [],
                                                  "mean_gap_closed": []}
            for road, w in per_road.items():
                if c not in w.index:
                    continue
                x = w.loc[c].dropna()
                stats["mean_reward"].append(x.to_numpy())
                prims = [p for p in w.index if is_primitive(p)]
                if prims:
                    best = w.loc[prims].mean(axis=1).idxmax()
                    pair = w.loc[[c, best]].dropna(axis=1)
                    a, b = pair.to_numpy()  # the rows c and best
                    stats["p_beats_best"].append((a > b) + 0.5 * (a == b))
                if key["label"] == "grid" and road in norm:
                    rnd, span = norm[road]
                    stats["mean_gap_closed"].append((x.to_numpy() - rnd) / span)
            for name, strata in stats.items():
                if not strata:
                    continue
                v, lo, hi = stratified_bootstrap(strata, level=level, n_resamples=n_resamples,
                                                 rng=rng)
                rows.append({**{x: key[x] for x in keys if x != "label"},
                             "backend": key["label"], "policy": c, "statistic": name,
                             "roads": len(strata), "value": v, "low": lo, "high": hi})
    extra = [c for c in keys if c not in ("label", "traffic")]
    return pd.DataFrame(rows, columns=AGGREGATE_COLUMNS + extra)


def paired_headline(comp: pd.DataFrame) -> tuple[str | None, pd.DataFrame]:
    """The composite to lead with from :func:`comparisons`: the one whose paired verdict
    against the best primitive is not ``worse`` in the most decided (road, backend, traffic)
    cells; ties go to the larger mean difference. Score columns: ``composite, cells, better,
    equivalent, tied, worse, undecided, at_least, never_worse, mean_diff``."""
    cols = ["composite", "cells", "better", "equivalent", "tied", "worse", "undecided",
            "at_least", "never_worse", "mean_diff"]
    best = best_rows(comp)
    if best.empty:
        return None, pd.DataFrame(columns=cols)
    rows = []
    keys = [c for c in comp.columns if c not in COMPARISON_COLUMNS] + ["road", "backend",
                                                                        "traffic"]
    worse_any = comp.groupby(["policy", *keys], dropna=False)["worse_holm"].any()
    for name, g in best.groupby("policy", sort=False):
        v = g["verdict"]
        w = np.asarray(worse_any.loc[name], dtype=bool)
        rows.append({"composite": name, "cells": len(g),
                     **{k: int((v == k).sum()) for k in ("better", "equivalent", "tied",
                                                         "worse", "undecided")},
                     "at_least": int(v.isin(["better", "equivalent", "tied"]).sum()),
                     "never_worse": int((~w).sum() - (v == "undecided").sum()),
                     "mean_diff": float(g["diff"].mean())})
    score = pd.DataFrame(rows, columns=cols)
    order = policy_order(score["composite"])
    score = score.iloc[sorted(range(len(score)), key=lambda i: (
        -score["at_least"].iloc[i], -score["mean_diff"].iloc[i],
        order.index(score["composite"].iloc[i])))].reset_index(drop=True)
    return str(score["composite"].iloc[0]), score



#: The default tolerances of "as good as the demonstrator" and the margins of the paired
#: verdicts against it, per rate (reward: the composite-vs-primitive margin).
TOLERANCES = {"off_paved_rate": 0.005, "collision_rate": 0.0005, "reward_per_step": MARGIN}

EXPERT_COLUMNS = ["road", "backend", "traffic", "policy", "metric", "rate", "expert_rate",
                  "diff", "diff_low", "diff_high", "verdict", "method", "n"]
MODEL_CHECK_COLUMNS = ["road", "backend", "traffic", "policy", "metric", "exact", "mean",
                       "ci95", "inside"]

_LOWER_BETTER = {"off_paved_rate": True, "collision_rate": True, "reward_per_step": False}


def expert_comparisons(reps: pd.DataFrame, metrics: pd.DataFrame | None = None,
                       margin: float = MARGIN, tolerances: dict | None = None
                       ) -> pd.DataFrame:
    """Every policy against the demonstrator (``expert``) on each rate, per (backend,
    traffic, road, ...): ``diff`` = policy minus expert (per step; lower is better for the
    off-paved and collision rates, higher for the reward), its interval and the verdict
    worded for the policy (``better`` means better than the demonstrator on that rate). On
    the grid (the metrics' ``exact_*`` values known) the exact difference
    (:func:`exact_verdict`, ``method`` ``exact``); elsewhere the
    paired t interval of the per-replicate differences (common random numbers;
    :func:`lanegame.stats.paired`), equivalent inside the rate's margin (``tolerances``:
    :data:`TOLERANCES`, the reward's ``margin``). Columns :data:`EXPERT_COLUMNS` (and a
    batch's task columns)."""
    from ..stats import paired

    tol = {**TOLERANCES, "reward_per_step": margin, **(tolerances or {})}
    if reps.empty or EXPERT not in set(reps["policy"]):
        return pd.DataFrame(columns=EXPERT_COLUMNS)
    t = reps.copy()
    t["label"] = backend_label(t)
    keys = _keys(t)
    m = None
    if metrics is not None and len(metrics):
        m = metrics.copy()
        m["label"] = backend_label(m)
    rows = []
    for k, g in t.groupby(keys, sort=False, dropna=False):
        key = dict(zip(keys, k, strict=True))
        if EXPERT not in set(g["policy"]):
            continue
        others = [p for p in policy_order(g["policy"]) if p != EXPERT]
        for metric in RATES:
            w = _wide(g, metric)
            ex = exact_values(m, keys, key, metric)
            sign = -1.0 if _LOWER_BETTER[metric] else 1.0
            e = w.loc[EXPERT].to_numpy(dtype=float)
            for p in others:
                x = w.loc[p].to_numpy(dtype=float)
                both = ~(np.isnan(x) | np.isnan(e))
                base = {**{c: key[c] for c in keys if c != "label"}, "backend": key["label"],
                        "policy": p, "metric": metric, "n": int(both.sum())}
                if p in ex and EXPERT in ex:
                    d = ex[p] - ex[EXPERT]
                    rows.append({**base, "rate": ex[p], "expert_rate": ex[EXPERT], "diff": d,
                                 "diff_low": d, "diff_high": d,
                                 "verdict": exact_verdict(sign * d, tol[metric]),
                                 "method": "exact"})
                    continue
                r = paired(sign * x[both], sign * e[both], tol[metric])
                lo, hi = sorted((sign * r.low, sign * r.high))
                rows.append({**base, "rate": float(np.mean(x[both])) if both.any() else math.nan,
                             "expert_rate": float(np.mean(e[both])) if both.any() else math.nan,
                             "diff": sign * r.diff, "diff_low": lo, "diff_high": hi,
                             "verdict": r.verdict, "method": "paired t"})
    extra = [c for c in keys if c not in ("label", "traffic", "road")]
    return pd.DataFrame(rows, columns=EXPERT_COLUMNS + extra)


def model_check(metrics: pd.DataFrame | None) -> pd.DataFrame:
    """The simulator against the model on the grid (docs/model.md section 9.3): per (road,
    policy, backend, traffic) with exact values and each rate, the exact long-run value, the
    drives' mean and 95% half-width and ``inside`` (``|mean - exact| <= half-width``). The
    drives start on an empty road in row 1, the exact value is the long run's: a short drive
    may miss it by its start. Columns :data:`MODEL_CHECK_COLUMNS`."""
    if metrics is None or metrics.empty or "exact_reward_per_step" not in metrics:
        return pd.DataFrame(columns=MODEL_CHECK_COLUMNS)
    m = metrics.copy()
    m["backend"] = backend_label(m)
    cis = {"off_paved_rate": "off_paved_ci95", "collision_rate": "collision_ci95",
           "reward_per_step": "reward_ci95"}
    rows = []
    for r in m.to_dict("records"):
        for metric in RATES:
            ex = r.get("exact_" + metric, math.nan)
            if ex is None or not np.isfinite(ex):
                continue
            mean, half = float(r[metric]), float(r[cis[metric]])
            rows.append({"road": r["road"], "backend": r["backend"],
                         "traffic": r.get("traffic", "thesis"),
                         "policy": r["policy"], "metric": metric, "exact": float(ex),
                         "mean": mean, "ci95": half,
                         "inside": bool(abs(mean - ex) <= (half if np.isfinite(half) else 0))})
    return pd.DataFrame(rows, columns=MODEL_CHECK_COLUMNS)


@dataclass(frozen=True)
class Verdicts:
    """The verdicts of a run (docs/model.md section 9), each the table of the CSV file of its
    name (:func:`verdicts`):

    comparisons   each composite against every primitive (:func:`comparisons`: exact on the
                  grid, paired t elsewhere; columns :data:`COMPARISON_COLUMNS`)
    agreement     the calibrated grid against each simulator (:func:`agreement_tests`, TOST;
                  :data:`AGREEMENT_COLUMNS`; empty without grid-calibrated rows)
    aggregates    across roads, stratified bootstrap (:func:`aggregates`;
                  :data:`AGGREGATE_COLUMNS`)
    expert        every policy against the demonstrator (:func:`expert_comparisons`;
                  :data:`EXPERT_COLUMNS`; empty without the demonstrator)
    model_check   the grid's exact values against its drives (:func:`model_check`;
                  :data:`MODEL_CHECK_COLUMNS`; empty without exact values)
    """

    comparisons: pd.DataFrame
    agreement: pd.DataFrame
    aggregates: pd.DataFrame
    expert: pd.DataFrame
    model_check: pd.DataFrame

    def tables(self) -> dict[str, pd.DataFrame]:
        """name -> table, in the order above (the names of the CSV files)."""
        return {"comparisons": self.comparisons, "agreement": self.agreement,
                "aggregates": self.aggregates, "expert": self.expert,
                "model_check": self.model_check}


def verdicts(reps: pd.DataFrame, metrics: pd.DataFrame, gaps: pd.DataFrame | None = None,
             margin: float = MARGIN, margins: dict | None = None,
             tolerances: dict | None = None) -> Verdicts:
    """The verdicts of a run from its per-replicate table ``reps`` (the columns of
    ``replicates.csv``, and in a batch its tasks' columns), its metrics and its gaps
    (:func:`lanegame.pipeline.evaluate.gap_table`): ``margin`` the paired verdicts' margin
    (reward per step), ``margins`` the equivalence tests' per metric (default
    :data:`MARGINS`), ``tolerances`` the margins against the demonstrator per rate (default
    :data:`TOLERANCES`)."""
    return Verdicts(comparisons=comparisons(reps, margin, metrics=metrics),
                    agreement=agreement_tests(reps, metrics, margins),
                    aggregates=aggregates(reps, gaps),
                    expert=expert_comparisons(reps, metrics, margin, tolerances),
                    model_check=model_check(metrics))


class _Margins(Protocol):
    """The settings of an evaluation that its verdicts read
    (:class:`lanegame.pipeline.evaluate.EvaluateConfig`)."""

    @property
    def margin(self) -> float: ...
    @property
    def off_paved_tolerance(self) -> float: ...
    @property
    def collision_tolerance(self) -> float: ...


def evaluation_verdicts(reps: pd.DataFrame, metrics: pd.DataFrame, gaps: pd.DataFrame | None,
                        cfg: _Margins) -> Verdicts:
    """The verdicts of a ``lanegame evaluate`` run (:func:`verdicts`) with its settings'
    margin and tolerances against the demonstrator (``cfg.margin``,
    ``cfg.off_paved_tolerance``, ``cfg.collision_tolerance``)."""
    return verdicts(reps, metrics, gaps, cfg.margin,
                    tolerances={"off_paved_rate": cfg.off_paved_tolerance,
                                "collision_rate": cfg.collision_tolerance})
