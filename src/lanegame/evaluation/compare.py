"""The sentences of the comparisons a report states (docs/model.md sections 5 and 9): each
composite against the best primitive (:func:`composite_lines`, :func:`verdict_lines`), the
grid against each simulator (:func:`agreement_lines`, :func:`equivalence_lines`) and the
aggregates across roads (:func:`aggregate_lines`). The verdicts themselves are computed in the
pipeline (:mod:`lanegame.pipeline.verdicts`; the policies' parts from
:mod:`lanegame.pipeline.roles`); the reports (:mod:`lanegame.evaluation.run_report`,
:mod:`lanegame.evaluation.summary`) lay these sentences out.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ..pipeline.roles import ORACLE, Role, policy_order, role_of
from ..pipeline.verdicts import MARGIN, best_rows, diff_half, headline_composite, paired_headline

__all__ = ["agreement_lines", "aggregate_lines", "composite_lines", "display",
           "equivalence_count", "equivalence_lines", "verdict_lines"]


def display(policy: str) -> str:
    """A policy's name as the tables and figures show it (the oracle marked)."""
    return f"{policy} (oracle)" if role_of(policy) is Role.ORACLE else str(policy)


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
        within = int(sum(g <= diff_half(a, b) for g, a, b in zip(gap, o["reward_ci95"],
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
# Sentences of the paired verdicts, the equivalence tests and the aggregates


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
