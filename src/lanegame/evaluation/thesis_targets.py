"""The targets of the thesis's section 4.5 computed from a metrics table (one row per road and
policy, the columns of ``lanegame evaluate``): per road whether a composite's reward per step
is at least the best primitive's and whether its off-paved rate is the lowest, beside the
thesis's Appendix C (Tables C.1 and C.2, :func:`thesis_tables`). The reproduction report
(:mod:`lanegame.evaluation.reproduction`) states them; ``lanegame evaluate`` computes the same.
The primitives are the policies of :func:`lanegame.pipeline.roles.is_primitive`.
"""

from __future__ import annotations

import math

import pandas as pd

from ..pipeline.roles import is_primitive
from .tables import reference_tables

__all__ = ["targets", "thesis_tables"]



def thesis_tables(metrics: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Ours beside the thesis's in the shape of Tables C.1/C.2: one row per policy, for each
    road a column ``<road>`` (ours) and ``<road> thesis``; keys ``c1`` and ``c2``."""
    ref = reference_tables()
    out = {}
    for key, metric in (("c1", "off_paved_rate"), ("c2", "collision_rate")):
        ours = metrics.pivot_table(index="policy", columns="road", values=metric, sort=False)
        roads = list(dict.fromkeys(metrics["road"]))
        policies = list(dict.fromkeys(metrics["policy"]))
        ours = ours.reindex(index=policies, columns=roads)
        t = pd.DataFrame(index=policies)
        for road in roads:
            t[road] = ours[road]
            th = ref[metric]
            t[f"{road} thesis"] = [th[road].at[p] if (p in th.index and road in th.columns)
                                   else math.nan for p in policies]
        t.index.name = "policy"
        out[key] = t
    return out


def _road_target(g: pd.DataFrame, road: str, composite: str, gaps, comparisons,
                 ref: pd.DataFrame) -> dict:
    c = g[g.policy == composite].iloc[0]
    prim = g[g.policy.map(is_primitive)]
    # pandas-stubs types idxmax as Hashable, which its .loc does not accept
    best = prim.loc[prim.reward_per_step.idxmax()]  # type: ignore[call-overload]
    ok = c.reward_per_step + c.reward_ci95 >= best.reward_per_step
    row = {"road": road, "reward_ok": None if math.isnan(c.reward_ci95) else bool(ok),
           "verdict": "", "never_worse": None, "composite_reward": c.reward_per_step,
           "best_primitive": best.policy, "best_primitive_reward": best.reward_per_step,
           "margin": float(c.reward_per_step - best.reward_per_step),
           "off_paved_best": bool(c.off_paved_rate < prim.off_paved_rate.min()),
           "exact_reward_ok": None}
    if comparisons is not None and len(comparisons):
        cr = comparisons[(comparisons.road == road) & (comparisons.policy == composite)
                         & (comparisons.backend == c.backend)]
        b = cr[cr["best"].astype(bool)]
        if len(b):
            v = str(b.verdict.iloc[0])
            row.update(verdict=v, best_primitive=b.baseline.iloc[0],
                       reward_ok=None if v == "undecided" else v != "worse",
                       never_worse=None if v == "undecided"
                       else not bool(cr.worse_holm.astype(bool).any()))
    if gaps is not None and len(gaps):
        gr = gaps[gaps.road == road].set_index("policy")
        if composite in gr.index:
            row["gap_closed"] = float(gr.at[composite, "gap_closed"])
            ex = gr.exact_reward_per_step
            row["exact_reward_ok"] = bool(ex[composite] >= ex[[p for p in ex.index
                                                               if is_primitive(p)]].max()
                                          - 1e-9)
        else:
            row["gap_closed"] = math.nan
    if road in ref.columns:
        row["thesis_off_paved_best"] = bool(ref.at["composite", road] <= ref[road].drop(
            "composite").min())
    return row


def targets(metrics: pd.DataFrame, composite: str = "composite",
            gaps: pd.DataFrame | None = None, comparisons: pd.DataFrame | None = None) -> dict:
    """The targets of ``lanegame evaluate`` (thesis 4.5): per road whether ``composite``'s
    reward per step is at least the best primitive's (with ``comparisons`` the paired verdict
    against the best primitive, not ``worse``; without, composite mean + its 95% half-width >=
    the best primitive's mean), whether its off-paved rate is the lowest, its share of the
    random-to-optimal gap (``gaps``), and the thesis's off-paved count from Table C.1."""
    ref = reference_tables()["off_paved_rate"]
    df = pd.DataFrame([_road_target(g, str(road), composite, gaps, comparisons, ref)
                       for road, g in metrics.groupby("road", sort=False)])
    decided = df.reward_ok.notna()
    verdicts = df.verdict[df.verdict != ""]
    return {"table": df, "reward_ok": int((df.reward_ok[decided] == True).sum()),  # noqa: E712
            "roads": len(df), "decided": int(decided.sum()),
            "verdicts": {v: int((verdicts == v).sum()) for v in
                         ("better", "equivalent", "tied", "worse", "undecided")},
            "never_worse": int((df.never_worse == True).sum()),  # noqa: E712
            "off_paved_best": int(df.off_paved_best.sum()),
            "mean_margin": float(df.margin.mean()),
            "thesis_off_paved_best": int(df.get("thesis_off_paved_best",
                                                pd.Series(dtype=bool)).fillna(False).sum()),
            "thesis_roads": int(df.get("thesis_off_paved_best", pd.Series(
                dtype=object)).notna().sum())}
