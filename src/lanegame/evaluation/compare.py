"""The comparisons a report states (docs/model.md section 5): policy roles (composites, the
primitives, baselines and the oracle ``optimal``), each composite against the best primitive
per road and backend within the 95% CI of the difference, the headline composite, the grid
against each simulator (paired rates and their agreement statistics) and the rank correlation
of the policies' orderings between backends. Pure functions of a run's metrics table; the
report (:mod:`lanegame.evaluation.report`) lays them out.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd

from ..road import natural_key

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


def _policy_order(policies) -> list[str]:
    """Composites (``composite`` first), primitives, baselines, then the oracle."""
    return sorted(set(policies), key=lambda p: (_ROLE_ORDER[role(p)], p != COMPOSITE,
                                                 natural_key(p)))


def _display(policy: str) -> str:
    return f"{policy} (oracle)" if role(policy) == "oracle" else str(policy)


def _backend_order(labels) -> list[str]:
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


def _thesis_pairs(grid: pd.DataFrame, ref: pd.DataFrame, metric: str) -> pd.DataFrame:
    g = grid.groupby(["road", "policy"], as_index=False)[metric].mean()
    rows = []
    for _, r in g.iterrows():
        if r["policy"] in ref.index and r["road"] in ref.columns:
            rows.append({"road": r["road"], "policy": r["policy"], "ours": r[metric],
                         "thesis": float(ref.loc[r["policy"], r["road"]])})
    return pd.DataFrame(rows, columns=["road", "policy", "ours", "thesis"])
