"""The comparisons a report states (docs/model.md sections 5 and 9): policy roles (composites,
the primitives, baselines and the oracle ``optimal``); from the per-replicate table
(``replicates.csv``) the paired verdicts of each composite against every primitive
(:func:`comparisons`, with Holm's correction), the calibrated grid's equivalence with each
simulator (:func:`agreement_tests`, TOST against the grid's exact expectation) and the
aggregates across roads (:func:`aggregates`, stratified bootstrap); and from the metrics table
the descriptive ones (each composite against the best primitive within the unpaired 95% CI of
the difference, for runs written without replicates; the grid against each simulator; the
rank correlation of the policies' orderings between backends). Pure functions of a run's
tables; the reports (:mod:`lanegame.evaluation.run_report`, :mod:`lanegame.evaluation.summary`)
lay them out. Over 500 lines on purpose: the descriptive comparisons of the metrics table and
the tests of the per-replicate table share the policy roles, the orderings and the column
lists, and each is a short pure function of its own.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pandas as pd

from ..road import natural_key
from ..seeds import generator

__all__ = [
    "BASELINES", "COMPOSITE", "METRICS", "ORACLE", "agreement", "agreement_lines",
    "composite_comparison", "composite_lines", "grid_pairs", "headline_composite",
    "rank_correlations", "role",
]

METRICS = (  # column, its CI column, label, lower is better
    ("off_paved_rate", "off_paved_ci95", "off-paved rate", True),
    ("collision_rate", "collision_ci95", "collision rate", True),
    ("reward_per_step", "reward_ci95", "reward per step", False),
)


COMPOSITE = "composite"


ORACLE = "optimal"


BASELINES = ("expert", "random", "keep-lane")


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


def policy_order(policies) -> list[str]:
    """Composites (``composite`` first), primitives, baselines, then the oracle."""
    return sorted(set(policies), key=lambda p: (_ROLE_ORDER[role(p)], p != COMPOSITE,
                                                 natural_key(p)))


def display_name(policy: str) -> str:
    return f"{policy} (oracle)" if role(policy) == "oracle" else str(policy)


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
        order = policy_order(m.index)
        comps = [p for p in order if role(p) == "composite"]
        prims = [p for p in order if role(p) == "primitive"]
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
                half = _half(h, bh)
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


def pct(x: float) -> str:
    return f"{x:.3f}"


def composite_lines(comp: pd.DataFrame, labels: list[str]) -> list[str]:
    """The summary's sentences on the composites: each against the best primitive per
    backend, which one is the headline and why, and the oracle's distance."""
    if comp.empty:
        return ["No composite in this run: nothing to compare with the primitives."]
    lines = []
    headline, score = headline_composite(comp)
    for name in policy_order(comp["composite"]):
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


def thesis_pairs(grid: pd.DataFrame, ref: pd.DataFrame, metric: str) -> pd.DataFrame:
    g = grid.groupby(["road", "policy"], as_index=False)[metric].mean()
    rows = []
    for _, r in g.iterrows():
        if r["policy"] in ref.index and r["road"] in ref.columns:
            rows.append({"road": r["road"], "policy": r["policy"], "ours": r[metric],
                         "thesis": float(ref.loc[r["policy"], r["road"]])})
    return pd.DataFrame(rows, columns=["road", "policy", "ours", "thesis"])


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


def pair_keys(reps: pd.DataFrame) -> list[str]:
    """The grouping columns of a per-replicate table: backend label, traffic, road, then any
    other column (a batch's learner, seed or swept setting)."""
    rest = [c for c in reps.columns if c not in _DRIVE_COLUMNS | {"label", "road", "traffic"}]
    return ["label", "traffic", "road", *rest]


def wide_table(g: pd.DataFrame, metric: str) -> pd.DataFrame:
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
    picked by :func:`role`, whatever their names.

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
    keys = pair_keys(t)
    rows = []
    for k, g in t.groupby(keys, sort=False, dropna=False):
        key = dict(zip(keys, k, strict=True))
        w = wide_table(g, "reward_per_step")
        order = policy_order(w.index)
        comps = [p for p in order if role(p) == "composite"]
        prims = [p for p in order if role(p) == "primitive"]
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
    keys = [k for k in pair_keys(t) if k != "road"]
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
        per_road = {road: wide_table(gr, "reward_per_step") for road, gr in g.groupby("road",
                                                                                 sort=False)}
        comps = [p for p in policy_order(g["policy"]) if role(p) == "composite"]
        for c in comps:
            stats: dict[str, list[np.ndarray]] = {"mean_reward": [], "p_beats_best": [],
                                                  "mean_gap_closed": []}
            for road, w in per_road.items():
                if c not in w.index:
                    continue
                x = w.loc[c].dropna()
                stats["mean_reward"].append(x.to_numpy())
                prims = [p for p in w.index if role(p) == "primitive"]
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


def stat_tables(reps: pd.DataFrame, metrics: pd.DataFrame, gaps: pd.DataFrame | None = None,
                margin: float = MARGIN, margins: dict | None = None) -> dict[str, pd.DataFrame]:
    """``comparisons`` (exact on the grid, paired elsewhere), ``agreement`` and
    ``aggregates`` of a run (the CSV files of the same names; docs/model.md section 9)."""
    return {"comparisons": comparisons(reps, margin, metrics=metrics),
            "agreement": agreement_tests(reps, metrics, margins),
            "aggregates": aggregates(reps, gaps)}


# ---------------------------------------------------------------------------------------------
# Sentences of the paired verdicts, the equivalence tests and the aggregates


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


def verdict_lines(comp: pd.DataFrame, margin: float = MARGIN) -> list[str]:
    """The summary's sentences on the paired verdicts: each composite against the best
    primitive per backend and traffic, the never-worse count (Holm) and the headline."""
    best = best_rows(comp)
    if best.empty:
        return ["No composite and primitive driven together in this run: no paired verdict."]
    lines = []
    for name in policy_order(best["policy"]):
        parts = []
        for (label, mode), g in best[best.policy == name].groupby(["backend", "traffic"],
                                                                 sort=False):
            v = g["verdict"]
            decided = int((v != "undecided").sum())
            part = (f"{label}" + (f" ({mode})" if mode != "thesis" else "")
                    + f": not worse on {int(v.isin(['better', 'equivalent', 'tied']).sum())} of "
                    f"{decided} roads (better {int((v == 'better').sum())}, equivalent "
                    f"{int((v == 'equivalent').sum())}, tied {int((v == 'tied').sum())}, worse "
                    f"{int((v == 'worse').sum())})")
            if decided < len(g):
                part += f", {len(g) - decided} undecided (no interval)"
            parts.append(part)
        lines.append(f"{name} against the best primitive on each road, by the paired 95% t "
                     f"interval of the per-replicate reward-per-step difference (equivalent: "
                     f"inside +-{margin:g}): " + "; ".join(parts) + ".")
    headline, score = paired_headline(comp)
    if headline is not None:
        s = score.iloc[0]
        lines.append(f"Headline: {headline}, not worse than the best primitive in "
                     f"{s.at_least} of {s.cells - s.undecided} decided cells (mean difference "
                     f"{s.mean_diff:+.4f} reward per step); never worse than any primitive "
                     f"after Holm's correction in {s.never_worse}.")
    return lines


def aggregate_lines(agg: pd.DataFrame, policy: str | None = None) -> list[str]:
    """The headline's aggregates across roads (rliable): per backend and traffic, the mean
    gap closed, the mean reward and the probability of beating the best primitive, with
    their stratified bootstrap 95% intervals."""
    if agg.empty:
        return []
    a = agg if policy is None else agg[agg.policy == policy]
    names = {"mean_gap_closed": "mean gap closed", "mean_reward": "mean reward per step",
             "p_beats_best": "P(beats the best primitive)"}
    lines = []
    for (label, mode, name), g in a.groupby(["backend", "traffic", "policy"], sort=False):
        parts = []
        for stat in ("mean_gap_closed", "mean_reward", "p_beats_best"):
            sel = g[g.statistic == stat]
            if len(sel):
                r = sel.iloc[0]
                ci = ("" if not np.isfinite(r["low"]) else f" [{r['low']:.3f}, {r['high']:.3f}]")
                parts.append(f"{names[stat]} {r['value']:.3f}{ci}")
        lines.append(f"{name} on {label}" + (f" ({mode})" if mode != "thesis" else "")
                     + f", across {int(g.roads.max())} roads (stratified bootstrap 95%): "
                     + "; ".join(parts) + ".")
    return lines


def equivalence_count(r: Any) -> str:
    """The equivalence tests' counts of one row of :func:`agreement_counts`, never without the
    inconclusive share, the total and the budget: "75 equivalent, 387 inconclusive, 0 different
    of 462 rows at 200 steps x 3 drives: too few drives to decide" (the last words when most
    rows are inconclusive: at that budget the test cannot tell, which is not a failure)."""
    budget = ""
    if np.isfinite(r.drives):
        budget = (f" at {r.steps:.0f} steps x {r.drives:.0f} drives" if np.isfinite(r.steps)
                  else f" at {r.drives:.0f} drives")
    text = (f"{r.equivalent} equivalent, {r.inconclusive} inconclusive, {r.different} "
            f"different of {r.rows} rows{budget}")
    if r.inconclusive > r.equivalent + r.different:
        text += ": too few drives to decide"
    return text


def equivalence_lines(counts: pd.DataFrame) -> list[str]:
    """One sentence per simulator and traffic mode: how many (road, policy, metric) rows of
    the calibrated grid are equivalent to the simulator, inconclusive and different, of how
    many, at what budget (:func:`equivalence_count`); the collisions' verdicts in words."""
    lines = []
    r: Any  # pandas-stubs types an itertuples field as the union of every dtype's scalar
    for r in counts.itertuples(index=False):
        line = (f"Calibrated grid against {r.simulator} ({r.traffic} traffic), TOST at 5% "
                f"against the grid's exact expectation, (road, policy, metric) rows: "
                f"{equivalence_count(r)} ({r.share_equivalent:.0%} equivalent)")
        if r.inconclusive and np.isfinite(r.median_drives):
            line += f"; a median {r.median_drives:.0f} drives would decide an inconclusive one"
        line += "."
        coll = r.collision_rate_different
        pairs = (r.collision_rate_equivalent + r.collision_rate_inconclusive
                 + r.collision_rate_different)
        if coll:
            line += (f" The grid's collision rate is different from {r.simulator}'s on {coll} "
                     f"of {pairs} (road, policy) pairs: a finding about the "
                     f"traffic model, not a failure of the test.")
        lines.append(line)
    return lines
