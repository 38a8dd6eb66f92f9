"""The run report's sentences (:mod:`lanegame.evaluation.run_report`): the summary computed
from a run's tables (the headline composite's aggregates and paired verdicts, the calibrated
grid's equivalence with each simulator, where the backends agree and where they differ, our
composite against the thesis's Appendix C) and the verdict, at most five of those sentences,
answers first. Orderings and comparisons of numbers already in the run: nothing is
recomputed.
"""

from __future__ import annotations

import itertools

import pandas as pd

from ..pipeline.roles import COMPOSITE, Role, role_of
from ..pipeline.verdicts import (
    METRICS,
    agreement,
    agreement_counts,
    backend_order,
    grid_pairs,
    headline_composite,
    paired_headline,
)
from ..road import natural_key
from .compare import (
    aggregate_lines,
    agreement_lines,
    composite_lines,
    equivalence_count,
    equivalence_lines,
    pct,
    thesis_pairs,
    verdict_lines,
)

__all__ = ["run_verdict", "summary_lines"]


def summary_lines(t: pd.DataFrame, rho: pd.DataFrame, over: pd.DataFrame,
                  reference: dict[str, pd.DataFrame],
                  agree: pd.DataFrame | None = None,
                  stats: dict[str, pd.DataFrame] | None = None) -> list[str]:
    """Sentences computed from the tables: the headline composite's aggregates across roads
    and the paired verdicts (``stats``, :func:`load_stats`; without them the unpaired
    comparison ``over``, :func:`composite_comparison`), the calibrated grid's equivalence
    with each simulator, and where the backends agree and where they differ."""
    stats = stats or {}
    if agree is None:
        agree = agreement(grid_pairs(t))
    lines = []
    labels = backend_order(t["label"])
    roads = sorted(t["road"].unique(), key=natural_key)
    paired = stats.get("comparisons")
    if paired is not None and len(paired):
        headline, _ = paired_headline(paired)
        lines += aggregate_lines(stats.get("aggregates", pd.DataFrame()), headline)
    lines.append(f"{len(t)} rows: {len(roads)} road(s), {t['policy'].nunique()} policies, "
                 f"backend(s) {', '.join(labels)}"
                 + (f", {t['variant'].nunique()} variants" if t["variant"].nunique() > 1 else "")
                 + ".")
    lines += (verdict_lines(paired) if paired is not None and len(paired)
              else composite_lines(over, labels))
    if "agreement" in stats and len(stats["agreement"]):
        lines += equivalence_lines(agreement_counts(stats["agreement"]))
    lines += agreement_lines(agree)
    scored = []
    for a, b in itertools.combinations(labels, 2):
        if "@" in a or "@" in b:  # the calibrated grid's agreement line above covers it
            continue
        line, score = _pair_line(t, rho, a, b)
        if line:
            lines.append(line)
        if score is not None:
            scored.append((score, a, b))
    if len(scored) > 1:
        hi, lo = max(scored), min(scored)
        lines.append(f"Closest policy orderings: {hi[1]} and {hi[2]} (reward rho {hi[0]:+.2f}); "
                     f"furthest apart: {lo[1]} and {lo[2]} (reward rho {lo[0]:+.2f}).")
    lines += _thesis_lines(t, reference)
    return lines


def _pair_line(t: pd.DataFrame, rho: pd.DataFrame, a: str, b: str
               ) -> tuple[str | None, float | None]:
    """One pair of backends: the mean Spearman rho of their policy orderings per rate, the
    roads with the same best policy, the rates beyond both CIs; and the mean reward rho (the
    closest/furthest line), or None."""
    r = rho[(rho.a == a) & (rho.b == b)]
    parts, n_roads = [], 0
    for metric, _ci, name, _low in METRICS:
        vals = r[r.metric == metric]["rho"].dropna()
        if len(vals):
            parts.append(f"{name.split()[0]} {vals.mean():+.2f}")
            n_roads = max(n_roads, len(vals))
    agree = []
    for (_variant, _road), g in t[t.label.isin([a, b])].groupby(["variant", "road"]):
        g = g[g.policy.map(role_of) != Role.ORACLE]  # the oracle is best by construction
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
        assert isinstance(k, tuple)  # a label of the (variant, road, policy) index
        if largest is None or abs(d.at[k]) > largest[0]:
            largest = (abs(d.at[k]), (f"{name} of {k[2]} on {k[1]}: "
                                     f"{pct(w[(metric, a)].at[k])} vs "
                                     f"{pct(w[(metric, b)].at[k])}"))
    if not parts and not beyond:
        return None, None
    text = f"{a} vs {b}:"
    if parts:
        text += f" Spearman rho of the policy orderings (mean over {n_roads} road(s)) " \
                + ", ".join(parts) + ";"
    if agree:
        text += f" same best policy by reward on {sum(agree)} of {len(agree)} road(s);"
    if beyond:
        assert largest is not None  # set with the first entry of beyond
        text += (" rates that differ by more than their combined 95% half-widths: "
                 + ", ".join(beyond) + f" (largest: {largest[1]})")
    reward_rho = r[r.metric == "reward_per_step"]["rho"].dropna()
    return text.rstrip(";") + ".", (float(reward_rho.mean()) if len(reward_rho) else None)


def _thesis_lines(t: pd.DataFrame, reference: dict[str, pd.DataFrame]) -> list[str]:
    """Our composite against the thesis's Appendix C on the grid, per rate."""
    lines = []
    grid = t[t.label == "grid"]
    for metric, name in (("off_paved_rate", "off-paved rate"), ("collision_rate",
                                                                 "collision rate")):
        ref = reference.get(metric)
        if ref is None or grid.empty:
            continue
        pairs = thesis_pairs(grid, ref, metric)
        comp = pairs[pairs.policy == COMPOSITE]
        if len(comp):
            lower = int((comp["ours"] < comp["thesis"]).sum())
            lines.append(f"Thesis vs ours (grid), {name}: our composite is lower than the "
                         f"thesis's on {lower} of {len(comp)} road(s); mean |difference| over "
                         f"all {len(pairs)} (road, policy) pairs "
                         f"{(pairs['ours'] - pairs['thesis']).abs().mean():.3f}.")
    return lines


def _headline_lines(t: pd.DataFrame, comp: pd.DataFrame, stats: dict) -> list[str]:
    """The headline composite's verdict against the best primitive and the others' counts."""
    paired = stats.get("comparisons")
    if paired is not None and len(paired):
        name, score = paired_headline(paired)
        if name is None:
            return ["No composite and primitive driven together in this run: no paired "
                    "verdict."]
        s = score.iloc[0]
        lines = [f"{name} leads: not worse than the best primitive in {s.at_least} of "
                 f"{s.cells - s.undecided} (road, backend) cells by the paired 95% interval "
                 f"(better {s.better}, equivalent {s.equivalent}, tied {s.tied}, worse "
                 f"{s.worse}); mean margin {s.mean_diff:+.4f} reward per step."]
        decided = score.cells - score.undecided
    elif len(comp):
        name, score = headline_composite(comp)
        if score.empty:
            return [f"{name}: no interval to compare it with the best primitive."]
        s = score.iloc[0]
        lines = [f"{name} leads: at least as good as the best primitive in {s.at_least} of "
                 f"{s.cells} (road, backend) cells within the 95% CI (better {s.better}, "
                 f"within CI {s.within}, worse {s.worse}); mean margin {s.mean_diff:+.4f} "
                 f"reward per step."]
        decided = score.cells
    else:
        return ["No composite in this run: nothing to compare with the primitives."]
    others = [f"{r.composite} {r.at_least} of {d}" for r, d in
              zip(score.iloc[1:].itertuples(index=False), decided.iloc[1:], strict=True)]
    if others:
        lines.append("The other composites, cells not worse: " + ", ".join(others) + ".")
    return lines


def _aggregate_line(stats: dict, headline: str | None) -> list[str]:
    agg = stats.get("aggregates")
    if agg is None or not len(agg) or headline is None:
        return []
    a = agg[agg.policy == headline]
    if a.empty:
        return []
    # one (backend, traffic, variant) group: the first, the others are in the summary
    keys = [c for c in a.columns if c not in ("policy", "statistic", "roads", "value", "low",
                                              "high")]
    groups = list(a.groupby(keys, sort=False, dropna=False))
    g = groups[0][1].drop_duplicates("statistic").set_index("statistic")
    backend, mode = g["backend"].iloc[0], g["traffic"].iloc[0]
    parts = []
    if "mean_gap_closed" in g.index:
        r = g.loc["mean_gap_closed"]
        parts.append(f"gap closed {r.value:.1%} [{r.low:.1%}, {r.high:.1%}]")
    if "p_beats_best" in g.index:
        r = g.loc["p_beats_best"]
        parts.append(f"P(beats the best primitive) {r.value:.2f} [{r.low:.2f}, {r.high:.2f}]")
    if not parts:
        return []
    where = backend + (f" ({mode})" if mode != "thesis" else "") + (
        f", the first of {len(groups)} variants" if len(groups) > 1 else "")
    return [f"{headline} across {int(g['roads'].max())} roads on {where} (bootstrap 95%): "
            + ", ".join(parts) + "."]


def _backend_line(agree: pd.DataFrame, stats: dict) -> list[str]:
    if "agreement" in stats and len(stats["agreement"]):
        counts = agreement_counts(stats["agreement"])
        return ["Calibrated grid against the simulator (TOST at 5%): " + "; ".join(
            f"{r.simulator}" + (f" ({r.traffic})" if r.traffic != "thesis" else "")
            + f" {equivalence_count(r)}" for r in counts.itertuples(index=False)) + "."]
    reward = agree[agree.metric == "reward_per_step"] if len(agree) else agree
    if reward is None or not len(reward):
        return []
    return ["Against the grid, reward per step: " + "; ".join(
        f"{r['backend']} r {r['r']:+.2f}, within CI {r['within CI']:.0%}"
        for r in reward.to_dict("records")) + "."]


def run_verdict(t: pd.DataFrame, comp: pd.DataFrame, stats: dict, agree: pd.DataFrame,
                headline: str | None) -> list[str]:
    """At most five short sentences, answers first: which composite leads and its verdict
    against the best primitive, the other composites', the headline's aggregates across
    roads, how the other backends agree with the grid, and what the run holds."""
    labels = backend_order(t["label"])
    rows = (f"{len(t)} rows: {t['road'].nunique()} road(s), {t['policy'].nunique()} policies, "
            f"backend(s) {', '.join(labels)}"
            + (f", {t['variant'].nunique()} variants" if t["variant"].nunique() > 1 else "")
            + ".")
    lines = (_headline_lines(t, comp, stats) + _aggregate_line(stats, headline)
             + _backend_line(agree, stats))
    return lines[:4] + [rows]
