"""The robustness part of ``lanegame report``: do grid-learned strategies survive richer traffic?

Built from a run's metrics table only (``metrics.parquet`` of ``lanegame batch robustness``,
or any run with a ``traffic`` column holding more than the thesis's mode); nothing is
recomputed. Two questions, one table and one figure each (docs/model.md sections 5 and 8):

1. **Does the composites' advantage survive?** For every traffic mode and backend that drove
   it, and every composite (policies named ``composite*``): on how many roads its reward per
   step is at least the best primitive's within its CI (composite mean + 95% half-width >=
   the best primitive's mean, the thesis-target test of ``lanegame evaluate``), and the mean
   margin (composite - best primitive, reward per step) over the roads. ``optimal`` (the
   oracle, where the run has it) is neither composite nor primitive; its mean gap to the
   composite is shown beside. Every other policy is a primitive.
2. **Does the calibrated grid still predict the simulator?** For every simulator mode, the
   grid driven with traffic calibrated on that mode's arrivals (``grid-calibrated`` rows of a
   batch, ``calibrated_on`` the simulator, the same ``traffic``) against the simulator's rows, over
   the (road, policy) pairs both have: Spearman's rank correlation of the reward per step
   (``scipy.stats.spearmanr``) and the share of pairs whose off-paved *and* collision rates
   both lie within the combined 95% interval ``|grid - sim| <= sqrt(h_grid^2 + h_sim^2)``.

A run written with ``replicates.csv`` (every current run) answers both with the tests of
docs/model.md section 9 instead: (1) a composite holds its advantage on a road when its paired
verdict against the best primitive (``comparisons.csv``) is not ``worse``, and a road without
an interval is counted neither way; (2) the calibrated grid predicts the simulator where the
equivalence tests of ``agreement.csv`` say ``equivalent``, with the counts of ``equivalent``,
``different`` and ``inconclusive`` rows per simulator and traffic mode. The CI-overlap shares
above remain for runs without those files.

Where the calibrated grid stops predicting, the section says so in words: the grid's arrival
process brings every car in at the window's far row and keeps it in its lane, so traffic that
changes lanes (MOBIL, LC2013) enters the ego's lane from the side, where the grid has no state
for it, and car following lets cars bunch and slow, which a per-step Bernoulli arrival does not
describe.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from ..errors import UserError
from ..pipeline.roles import ORACLE, Role, is_primitive, role_of
from ..road import natural_key
from .sections import Section

__all__ = ["advantage_table", "agreement_table", "has_traffic_modes", "robustness_sections"]

#: Below this share of (road, policy) pairs within CI, the grid "stops predicting".
AGREEMENT_TARGET = 0.95
#: Roads out of 11 on which the composite's advantage must hold to count as surviving.
WINS_TARGET = 9 / 11


def _label(t: pd.DataFrame) -> pd.Series:
    on = t["calibrated_on"].fillna("").astype(str) if "calibrated_on" in t else ""
    return t["backend"].astype(str) + np.where(on != "", "@" + on, "")


def has_traffic_modes(table: pd.DataFrame) -> bool:
    """Whether the run holds a traffic sweep (a ``traffic`` column with a mode other than the
    thesis's)."""
    if "traffic" not in table:
        return False
    modes = set(table["traffic"].dropna().astype(str))
    return bool(modes - {"thesis", "scenario"})


def _mode_order(modes) -> list[str]:
    from ..traffic import MODES

    names = list(MODES)
    return sorted(set(modes), key=lambda m: (names.index(m.split(":")[0])
                                             if m.split(":")[0] in names else 99, m))


def advantage_table(table: pd.DataFrame) -> pd.DataFrame:
    """Per traffic mode, backend (driven rows, not the calibrated grid) and composite: ``wins``
    (roads where the composite's reward per step + its CI >= the best primitive's mean),
    ``roads``, ``mean_margin`` (composite - best primitive, averaged over roads),
    ``failed_on`` (the roads it loses) and ``optimal_gap`` (optimal - composite, where the run
    has ``optimal``)."""
    t = table.copy()
    t["label"] = _label(t)
    t = t[~t["label"].str.contains("@")]
    rows = []
    for (mode, label), g in t.groupby(["traffic", "label"], sort=False):
        composites = sorted(p for p in g["policy"].unique() if role_of(p) is Role.COMPOSITE)
        for comp in composites:
            wins, margins, gaps, failed = 0, [], [], []
            roads = 0
            for road, r in g.groupby("road", sort=False):
                c = r[r.policy == comp]
                # the demonstrator is the yardstick, never the best primitive
                prim = r[r.policy.map(is_primitive)]
                if c.empty or prim.empty:
                    continue
                roads += 1
                c = c.iloc[0]
                best = prim.reward_per_step.max()
                ok = c.reward_per_step + np.nan_to_num(c.reward_ci95) >= best
                wins += int(ok)
                if not ok:
                    failed.append(str(road))
                margins.append(c.reward_per_step - best)
                opt = r[r.policy == ORACLE]
                if not opt.empty:
                    gaps.append(opt.reward_per_step.iloc[0] - c.reward_per_step)
            if roads:
                rows.append({"traffic": mode, "backend": label, "composite": comp,
                             "wins": wins, "roads": roads,
                             "mean_margin": float(np.mean(margins)),
                             "failed_on": " ".join(sorted(failed, key=natural_key)),
                             "optimal_gap": float(np.mean(gaps)) if gaps else math.nan})
    out = pd.DataFrame(rows, columns=["traffic", "backend", "composite", "wins", "roads",
                                      "mean_margin", "failed_on", "optimal_gap"])
    order = _mode_order(out["traffic"])
    return out.sort_values(["traffic", "backend", "composite"],
                           key=lambda s: s.map(order.index) if s.name == "traffic" else s,
                           ignore_index=True)


def _within(a: pd.Series, ha: pd.Series, b: pd.Series, hb: pd.Series) -> pd.Series:
    h = np.sqrt(np.nan_to_num(ha) ** 2 + np.nan_to_num(hb) ** 2)
    return (a - b).abs() <= h + 1e-12


def agreement_table(table: pd.DataFrame) -> pd.DataFrame:
    """Per traffic mode and simulator: the calibrated grid (``grid@<sim>`` with that mode)
    against the simulator over their shared (road, policy) pairs: ``pairs``, ``rho`` (Spearman
    of the reward per step), ``within_ci`` (share of pairs with off-paved and collision rates
    both within the combined 95% interval), ``off_paved_within``, ``collision_within``, and the
    mean collision rates of both (``sim_collisions``, ``grid_collisions``)."""
    from scipy.stats import spearmanr

    t = table.copy()
    t["label"] = _label(t)
    rows = []
    for mode, g in t.groupby("traffic", sort=False):
        for sim in sorted(set(g.loc[~g["label"].str.contains("@"), "label"])):
            # the calibrated grid: ``grid`` run with --calibrated, or a batch's grid-calibrated
            cal = g[g["label"].isin([f"grid@{sim}", f"grid-calibrated@{sim}"])]
            drv = g[g["label"] == sim]
            if cal.empty or drv.empty:
                continue
            m = drv.merge(cal, on=["road", "policy"], suffixes=("_s", "_g"))
            if m.empty:
                continue
            off = _within(m.off_paved_rate_s, m.off_paved_ci95_s, m.off_paved_rate_g,
                          m.off_paved_ci95_g)
            col = _within(m.collision_rate_s, m.collision_ci95_s, m.collision_rate_g,
                          m.collision_ci95_g)
            rho = math.nan
            if len(m) >= 3 and m.reward_per_step_s.nunique() > 1 \
                    and m.reward_per_step_g.nunique() > 1:
                rho = float(spearmanr(m.reward_per_step_s, m.reward_per_step_g).statistic)
            rows.append({"traffic": mode, "simulator": sim, "pairs": len(m), "rho": rho,
                         "within_ci": float((off & col).mean()),
                         "off_paved_within": float(off.mean()),
                         "collision_within": float(col.mean()),
                         "sim_collisions": float(m.collision_rate_s.mean()),
                         "grid_collisions": float(m.collision_rate_g.mean())})
    out = pd.DataFrame(rows, columns=["traffic", "simulator", "pairs", "rho", "within_ci",
                                      "off_paved_within", "collision_within",
                                      "sim_collisions", "grid_collisions"])
    order = _mode_order(out["traffic"])
    return out.sort_values(["traffic", "simulator"],
                           key=lambda s: s.map(order.index) if s.name == "traffic" else s,
                           ignore_index=True)


def _advantage_figure(adv: pd.DataFrame) -> bytes:
    """Wins (roads where the composite holds its advantage) per traffic mode and backend, one
    bar per composite; the 9-of-11 line dashed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .figures import outside_legend, png_bytes

    groups = list(dict.fromkeys(zip(adv.traffic, adv.backend, strict=True)))
    comps = sorted(adv.composite.unique())
    fig = Figure(figsize=(max(6.0, 1.1 * len(groups)), 3.4), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x = np.arange(len(groups))
    width = 0.8 / max(1, len(comps))
    for k, comp in enumerate(comps):
        a = adv[adv.composite == comp].set_index(["traffic", "backend"])
        share = [a.loc[gk, "wins"] / a.loc[gk, "roads"] if gk in a.index else np.nan
                 for gk in groups]
        ax.bar(x + (k - (len(comps) - 1) / 2) * width, share, width, label=comp)
    ax.axhline(WINS_TARGET, color="k", linestyle="--", linewidth=1, label="9 of 11 roads")
    ax.set_xticks(x, [f"{m}\n{b}" for m, b in groups], fontsize=7)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("share of roads won within CI")
    ax.set_title("Does the composite's advantage survive richer traffic?", fontsize=10)
    outside_legend(ax)  # beside the axes: never over a bar
    return png_bytes(fig)


def _agreement_figure(agr: pd.DataFrame) -> bytes:
    """Share of (road, policy) pairs within CI and Spearman's rho per traffic mode and
    simulator; the 95% target dashed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .figures import outside_legend, png_bytes

    labels = [f"{m}\n{s}" for m, s in zip(agr.traffic, agr.simulator, strict=True)]
    fig = Figure(figsize=(max(6.0, 1.1 * len(labels)), 3.4), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x = np.arange(len(labels))
    ax.bar(x - 0.2, agr.within_ci, 0.4, label="rates within CI (share of pairs)")
    ax.bar(x + 0.2, agr.rho, 0.4, label="Spearman rho (reward)")
    ax.axhline(AGREEMENT_TARGET, color="k", linestyle="--", linewidth=1, label="95%")
    ax.set_xticks(x, labels, fontsize=7)
    ax.set_ylim(min(0.0, float(np.nanmin(agr.rho)) if len(agr) else 0.0), 1.05)
    ax.set_title("Does the calibrated grid still predict the simulator?", fontsize=10)
    outside_legend(ax)  # beside the axes: never over a bar
    return png_bytes(fig)


def _advantage_words(adv: pd.DataFrame) -> list[str]:
    lines = []
    for (mode, backend), g in adv.groupby(["traffic", "backend"], sort=False):
        # pandas-stubs types idxmax as Hashable, which its .loc does not accept
        best = g.loc[(g.wins / g.roads).idxmax()]  # type: ignore[call-overload]
        verdict = ("holds" if best.wins >= WINS_TARGET * best.roads else "does not hold")
        where = f"; it loses on {best.failed_on}" if best.failed_on else ""
        how = ("is not worse (paired 95% interval)" if "worse" in adv else "wins within CI")
        lines.append(f"- {mode} on {backend}: the advantage {verdict} — {best.composite} "
                     f"{how} on {best.wins} of {best.roads} roads, mean margin "
                     f"{best.mean_margin:+.4f} reward per step{where}.")
    return lines


def paired_advantage_table(comp: pd.DataFrame) -> pd.DataFrame:
    """:func:`advantage_table` from paired verdicts (``comparisons.csv``, the rows against
    each road's best primitive): per traffic mode, driven backend and composite, ``wins``
    (roads where the verdict is not ``worse``), ``roads`` (decided roads: an ``undecided`` one
    counts neither way), ``mean_margin`` (mean paired difference), ``failed_on``."""
    cols = ["traffic", "backend", "composite", "wins", "roads", "mean_margin", "failed_on",
            "better", "equivalent", "tied", "worse"]
    best = comp[comp["best"].astype(bool) & ~comp["backend"].astype(str).str.contains("@")]
    rows = []
    for (mode, label, name), g in best.groupby(["traffic", "backend", "policy"], sort=False):
        g = g[g.verdict != "undecided"]
        if g.empty:
            continue
        v = g["verdict"]
        rows.append({"traffic": mode, "backend": label, "composite": name,
                     "wins": int((v != "worse").sum()), "roads": len(g),
                     "mean_margin": float(g["diff"].mean()),
                     "failed_on": " ".join(sorted(g.loc[v == "worse", "road"].astype(str),
                                                  key=natural_key)),
                     **{k: int((v == k).sum()) for k in ("better", "equivalent", "tied",
                                                         "worse")}})
    out = pd.DataFrame(rows, columns=cols)
    order = _mode_order(out["traffic"])
    return out.sort_values(["traffic", "backend", "composite"],
                           key=lambda s: s.map(order.index) if s.name == "traffic" else s,
                           ignore_index=True)


def equivalence_figure(counts: pd.DataFrame) -> bytes:
    """Per traffic mode and simulator: the shares of (road, policy, metric) rows the TOST calls
    equivalent, inconclusive and different (stacked), the 95% target dashed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .figures import outside_legend, png_bytes

    labels = [f"{m}\n{s}" for m, s in zip(counts.traffic, counts.simulator, strict=True)]
    fig = Figure(figsize=(max(6.0, 1.1 * len(labels)), 3.4), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x = np.arange(len(labels))
    bottom = np.zeros(len(labels))
    for word, colour in (("equivalent", "tab:green"), ("inconclusive", "0.7"),
                         ("different", "tab:red")):
        share = (counts[word] / counts["rows"]).to_numpy(dtype=float)
        ax.bar(x, share, 0.6, bottom=bottom, color=colour, label=word)
        for xi, b, sh, k in zip(x, bottom, share, counts[word], strict=True):
            if k:
                ax.text(float(xi), b + sh / 2, str(int(k)), ha="center", va="center", fontsize=7)
        bottom += share
    ax.axhline(AGREEMENT_TARGET, color="k", linestyle="--", linewidth=1, label="95%")
    ax.set_xticks(x, labels, fontsize=7)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("share of (road, policy, metric) rows")
    ax.set_title("Is the calibrated grid equivalent to the simulator? (TOST at 5%)",
                 fontsize=10)
    outside_legend(ax)  # beside the axes: never over a bar
    return png_bytes(fig)


def _agreement_words(agr: pd.DataFrame) -> list[str]:
    from ..traffic import parse_traffic

    lines = []
    r: Any  # pandas-stubs types an itertuples field as the union of every dtype's scalar
    for r in agr.itertuples():
        ok = r.within_ci >= AGREEMENT_TARGET
        line = (f"- {r.traffic} on {r.simulator}: {r.within_ci:.0%} of {r.pairs} (road, "
                f"policy) pairs within CI (off-paved {r.off_paved_within:.0%}, collisions "
                f"{r.collision_within:.0%}), Spearman rho {r.rho:.2f}: the calibrated grid "
                f"{'still predicts' if ok else 'stops predicting'} the simulator.")
        if not ok:
            try:
                mode = parse_traffic(r.traffic)
            except UserError:  # a label the parser does not know (e.g. "scenario")
                mode = None
            lanes = mode is not None and mode.lane_changes
            ratio = (r.sim_collisions / r.grid_collisions if r.grid_collisions > 0
                     else math.inf)
            if mode is not None and mode.mode == "thesis" and not mode.spread:
                line += (f" Grid and simulator share this traffic model (collision rate "
                         f"{ratio:.1f}x the grid's): the misses are sampling noise; with few "
                         f"drives the normal 95% half-widths under-cover (more replicates "
                         f"lift the share).")
            elif lanes:
                line += (f" Traffic here changes lanes: a car can enter the ego's lane from "
                         f"the side, inside the window, which the grid (every car arrives at "
                         f"the window's far row and keeps its lane) has no state for; the "
                         f"simulator's collision rate is {ratio:.1f}x the calibrated grid's.")
            else:
                line += (f" Cars with their own speeds (the speed spread) do not approach "
                         f"one cell per step, and car following makes them bunch behind "
                         f"slower ones: the calibrated arrivals match, but a car's row no "
                         f"longer tells when it will be level with the ego (collision rate "
                         f"{ratio:.1f}x the grid's).")
        lines.append(line)
    return lines


def robustness_sections(table: pd.DataFrame, stats: dict | None = None) -> list:
    """The report sections (:class:`lanegame.evaluation.sections.Section`) of a run with
    traffic modes; ``[]`` for a run without (:func:`has_traffic_modes`). ``stats``: the run's
    ``comparisons`` and ``agreement`` tables (:func:`lanegame.evaluation.run_report.load_stats`),
    which replace the CI-overlap tests where present."""
    from ..pipeline.verdicts import agreement_counts
    from .compare import equivalence_lines

    if not has_traffic_modes(table):
        return []
    stats = stats or {}
    paired = "comparisons" in stats and len(stats["comparisons"])
    adv = paired_advantage_table(stats["comparisons"]) if paired else advantage_table(table)
    agr = agreement_table(table)
    out = []
    text = [("Per traffic mode (lanegame.traffic) and backend: on how many roads "
             + ("each composite is not worse than the best primitive by the paired 95% "
                "interval of the difference (docs/model.md section 9.3; undecided roads are "
                "not counted), " if paired else
                "each composite's reward per step is at least the best primitive's within its "
                "95% interval, ")
             + "and its mean margin over the best primitive.")]
    if adv.empty:
        text.append("No road has both a composite and primitives in this run.")
        out.append(Section("Robustness: the composites' advantage", text, [], []))
    else:
        out.append(Section("Robustness: the composites' advantage",
                           text + _advantage_words(adv), [("advantage", adv)],
                           [("robustness-advantage", _advantage_figure(adv))]))
    equiv = stats.get("agreement")
    if equiv is not None and len(equiv):
        counts = agreement_counts(equiv)
        text = [("Per simulator traffic mode: the simulator's per-replicate rates against the "
                 "exact expectation of the grid driven with traffic calibrated on that mode's "
                 "arrivals, as equivalence tests (TOST at 5%, docs/model.md section 9.4): "
                 "equivalent, different (the 95% interval wholly outside the margin) or "
                 "inconclusive (with the drives that would decide it).")]
        text += [f"- {line}" for line in equivalence_lines(counts)]
        out.append(Section("Robustness: does the calibrated grid predict?", text,
                           [("equivalence", counts), ("CI overlap (descriptive)", agr)],
                           [("robustness-equivalence", equivalence_figure(counts))]))
        return out
    text = [("Per simulator traffic mode: the grid driven with traffic calibrated on that "
             "mode's arrivals against the simulator, over their shared (road, policy) pairs. "
             "A pair is within CI when its off-paved and collision rates both differ by at "
             "most the combined 95% half-widths.")]
    if agr.empty:
        text.append("This run has no grid-calibrated rows to compare with a simulator.")
        out.append(Section("Robustness: does the calibrated grid predict?", text, [], []))
    else:
        out.append(Section("Robustness: does the calibrated grid predict?",
                           text + _agreement_words(agr), [("agreement", agr)],
                           [("robustness-agreement", _agreement_figure(agr))]))
    return out
