"""The demonstrator as the yardstick of every evaluation, and the exact front (docs/model.md
sections 5.6 and 5.7): every policy against the thesis's heuristic expert on the three rates
(:func:`expert_comparisons`, ``expert.csv``), the grid's exact values against its own drives
(:func:`model_check`, ``model_check.csv``), the sentences the reports open with
(:func:`yardstick_lines`, :func:`simulator_lines`), the note on where the yardstick comes
from (:func:`provenance_line`) and the front's figures (:func:`front_figure`). Pure functions
of a run's tables, apart from the figures' PNG bytes; the reports lay them out.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .compare import (
    BASELINES,
    MARGIN,
    RATES,
    backend_label,
    exact_values,
    exact_verdict,
    pair_keys,
    policy_order,
    role,
    wide_table,
)
from .sections import Section

__all__ = ["EXPERT", "EXPERT_COLUMNS", "MODEL_CHECK_COLUMNS", "TOLERANCES", "as_good_table",
           "collisions_in_words", "expert_comparisons", "front_figure", "model_check",
           "provenance_line", "simulator_lines", "yardstick_lines", "yardstick_section"]

#: The demonstrator's row in every table (lanegame.pipeline.evaluate.EXPERT).
EXPERT = "expert"

#: The default tolerances of "as good as the demonstrator" and the margins of the paired
#: verdicts against it, per rate (reward: the composite-vs-primitive margin).
TOLERANCES = {"off_paved_rate": 0.005, "collision_rate": 0.0005, "reward_per_step": MARGIN}

EXPERT_COLUMNS = ["road", "backend", "traffic", "policy", "metric", "rate", "expert_rate",
                  "diff", "diff_low", "diff_high", "verdict", "method", "n"]
MODEL_CHECK_COLUMNS = ["road", "backend", "traffic", "policy", "metric", "exact", "mean",
                       "ci95", "inside"]

_LOWER_BETTER = {"off_paved_rate": True, "collision_rate": True, "reward_per_step": False}
_SHORT = {"off_paved_rate": "off-paved", "collision_rate": "collisions",
          "reward_per_step": "reward"}


def tolerances_of(config: dict | None) -> dict[str, float]:
    """The tolerances per rate from an evaluate config's dict (``off_paved_tolerance``,
    ``collision_tolerance``, ``margin``), :data:`TOLERANCES` where it has none."""
    c = config if isinstance(config, dict) else {}
    out = dict(TOLERANCES)
    for rate, name in (("off_paved_rate", "off_paved_tolerance"),
                       ("collision_rate", "collision_tolerance"),
                       ("reward_per_step", "margin")):
        v = c.get(name)
        if isinstance(v, int | float) and not isinstance(v, bool):  # a sweep's list: default
            out[rate] = float(v)
    return out


def expert_comparisons(reps: pd.DataFrame, metrics: pd.DataFrame | None = None,
                       margin: float = MARGIN, tolerances: dict | None = None
                       ) -> pd.DataFrame:
    """Every policy against the demonstrator (``expert``) on each rate, per (backend,
    traffic, road, ...): ``diff`` = policy minus expert (per step; lower is better for the
    off-paved and collision rates, higher for the reward), its interval and the verdict
    worded for the policy (``better`` means better than the demonstrator on that rate). On
    the grid (the metrics' ``exact_*`` values known) the exact difference
    (:func:`lanegame.evaluation.compare.exact_verdict`, ``method`` ``exact``); elsewhere the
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
    keys = pair_keys(t)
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
            w = wide_table(g, metric)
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


def collisions_in_words(rate: float) -> str:
    """A collision rate per step as what it is: ``none``, or ``one every 50 steps``."""
    if not np.isfinite(rate):
        return "unknown"
    if rate <= 1e-12:
        return "none"
    every = 1.0 / rate
    return f"one every {every:,.0f} steps" if every >= 1.5 else f"{rate:.2f} per step"


def as_good_table(t: pd.DataFrame, tolerances: Mapping[str, float] | None = None
                  ) -> pd.DataFrame:
    """Per grid (variant, backend label, road) and policy, from the exact long-run rates
    (``exact_off_paved_rate``, ``exact_collision_rate``): the demonstrator's beside them,
    ``as_good_as_expert`` (off-paved <= the expert's + its tolerance and collisions <= the
    expert's + its tolerance; docs/model.md section 5.6) and ``expert_game_value`` (the worse
    of the two differences, expert minus policy). Rows with no exact rate are left out."""
    tol = {**TOLERANCES, **(tolerances or {})}
    cols = ["variant", "backend", "road", "policy", "off_paved_rate", "collision_rate",
            "expert_off_paved", "expert_collisions", "as_good_as_expert",
            "expert_game_value"]
    if t.empty or "exact_collision_rate" not in t:
        return pd.DataFrame(columns=cols)
    t = t.copy()
    if "label" not in t:
        t["label"] = backend_label(t)
    if "variant" not in t:
        t["variant"] = ""
    t = t[t["exact_collision_rate"].notna() & t["exact_off_paved_rate"].notna()]
    rows = []
    for (variant, label, road), g in t.groupby(["variant", "label", "road"], sort=False):
        g = g.groupby("policy", sort=False)[["exact_off_paved_rate",
                                              "exact_collision_rate"]].mean()
        if EXPERT not in g.index:
            continue
        arr = g.to_numpy(dtype=float)
        e_off, e_coll = arr[list(g.index).index(EXPERT)]
        for p, (off, coll) in zip(g.index, arr, strict=True):
            rows.append({"variant": variant, "backend": label, "road": road, "policy": p,
                         "off_paved_rate": off, "collision_rate": coll,
                         "expert_off_paved": e_off, "expert_collisions": e_coll,
                         "as_good_as_expert": bool(
                             off <= e_off + tol["off_paved_rate"]
                             and coll <= e_coll + tol["collision_rate"]),
                         "expert_game_value": min(e_off - off, e_coll - coll)})
    return pd.DataFrame(rows, columns=cols)


def yardstick_lines(t: pd.DataFrame, tolerances: Mapping[str, float] | None = None
                    ) -> list[str]:
    """The verdict's opening sentences (docs/model.md section 5.6), from the grid's exact
    rates: per composite "as good as the demonstrator in both criteria on K of N roads", then
    the composites' and the demonstrator's collisions per step in words. Empty when the run
    has no grid rows with the demonstrator."""
    tol = {**TOLERANCES, **(tolerances or {})}
    a = as_good_table(t, tol)
    label = "grid" if "grid" in set(a["backend"]) else None
    a = a[a["backend"] == label] if label else a.iloc[0:0]
    if a.empty:
        return []
    comps = [p for p in policy_order(a["policy"]) if role(p) == "composite"]
    if not comps:
        return []
    # the first variant's roads (a batch of several learners or seeds: the first, as
    # every other verdict line)
    a = a[a["variant"] == a["variant"].iloc[0]]
    parts = []
    for c in comps:
        g = a[a.policy == c]
        parts.append(f"{c} on {int(g.as_good_as_expert.sum())} of {len(g)} roads")
    first = ("As good as the demonstrator in both criteria (exact long-run rates on the grid; "
             f"off-paved within +{tol['off_paved_rate']:g}, collisions within "
             f"+{tol['collision_rate']:g} per step): " + ", ".join(parts) + ".")
    mean = a.groupby("policy", sort=False)["collision_rate"].mean()
    e = float(a[a.policy == EXPERT]["collision_rate"].mean())
    coll = ("Collisions, mean over roads: " + ", ".join(
        f"{c} {collisions_in_words(float(mean[c]))} ({mean[c]:.4f} per step)" for c in comps)
        + f"; the demonstrator {collisions_in_words(e)} ({e:.4f}).")
    return [first, coll]


def simulator_lines(stats: dict, t: pd.DataFrame) -> list[str]:
    """Per simulator (highway-env, SUMO; thesis traffic first) and composite: collisions per
    step beside the demonstrator's and the primitives' (means over roads of the drives), and
    the paired verdicts against the demonstrator on the three rates (``expert.csv``)."""
    ex = stats.get("expert")
    lines: list[str] = []
    if t.empty:
        return lines
    tt = t.copy()
    if "label" not in tt:
        tt["label"] = backend_label(tt)
    if "traffic" not in tt:
        tt["traffic"] = "thesis"
    sims = [b for b in dict.fromkeys(tt["label"].astype(str))
            if not b.startswith("grid")]
    for sim in sims:
        modes = list(dict.fromkeys(tt[tt.label == sim]["traffic"].astype(str)))
        for mode in sorted(modes, key=lambda m: m != "thesis"):
            g = tt[(tt.label == sim) & (tt.traffic.astype(str) == mode)]
            mean = g.groupby("policy")["collision_rate"].mean()
            if EXPERT not in mean.index:
                continue
            prims = [p for p in mean.index if role(p) == "primitive"]
            comps = [p for p in policy_order(mean.index) if role(p) == "composite"]
            where = sim + (f" ({mode} traffic)" if mode != "thesis" else " (thesis traffic)")
            prim = (f"; the primitives {mean[prims].mean():.4f} (least {mean[prims].min():.4f})"
                    if prims else "")
            line = (f"On {where}, collisions per step (mean over {g.road.nunique()} roads): "
                    + ", ".join(f"{c} {mean[c]:.4f}" for c in comps)
                    + f"; the demonstrator {mean[EXPERT]:.4f}{prim}.")
            if ex is not None and len(ex):
                e = ex[(ex.backend.astype(str) == sim) & (ex.traffic.astype(str) == mode)]
                verdicts = []
                for c in comps:
                    ec = e[e.policy == c]
                    if ec.empty:
                        continue
                    parts = []
                    for metric in RATES:
                        v = ec[ec.metric == metric]["verdict"]
                        parts.append(f"{_SHORT[metric]} better {int((v == 'better').sum())}, "
                                     f"worse {int((v == 'worse').sum())}, equivalent or tied "
                                     f"{int(v.isin(['equivalent', 'tied']).sum())} of {len(v)}")
                    verdicts.append(f"{c}: " + "; ".join(parts))
                if verdicts:
                    line += (" Against the demonstrator (paired 95% t, per road): "
                             + " | ".join(verdicts) + ".")
            lines.append(line)
    return lines


def provenance_line(basis_dir: str | Path | None) -> str | None:
    """The note a report carries when the basis was learned from a user's own demonstration
    set (``lanegame basis --demos SET``: the basis manifest's ``demo_set``): the yardstick is
    the built-in demonstrator, not the user's. None for a basis learned from the built-in
    expert (or a basis whose manifest is gone)."""
    if not basis_dir:
        return None
    try:
        man = json.loads((Path(basis_dir) / "manifest.json").read_text())
    except (OSError, ValueError):
        return None
    demo_set = (man.get("config") or {}).get("demo_set")
    if not demo_set:
        return None
    return (f"The yardstick `expert` is lanegame's built-in demonstrator (the thesis's "
            f"heuristic expert, section 4.3.1), not your demonstration set {demo_set}, "
            f"which the basis was learned from: your demonstrator has no policy to drive.")


def _draw_front(ax, corners: pd.DataFrame, g: pd.DataFrame, road: str, legend: bool) -> None:
    """One road's front (collision rate x, off-paved rate y) with the policies on it."""
    c = corners.sort_values("collision_rate")
    ax.plot(c.collision_rate, c.off_paved_rate, "-", color="black", linewidth=1.2,
            label="front (exact)")
    ax.plot(c.collision_rate, c.off_paved_rate, "o", color="black", markersize=3)
    style: dict[str, dict[str, Any]] = {
        "primitive": {"marker": ".", "color": "tab:gray", "s": 30},
        "oracle": {"marker": "*", "color": "tab:green", "s": 90},
        "baseline": {"marker": "D", "color": "tab:red", "s": 40}}
    shown: set[str] = set()
    markers = "osv^P"
    comps = [p for p in policy_order(g["policy"]) if role(p) == "composite"]
    for p in policy_order(g["policy"]):
        r = g[g.policy == p].iloc[0]
        kind = role(p)
        if kind == "baseline" and p not in (EXPERT,) and p in BASELINES:
            continue
        if kind == "composite":
            kw = {"marker": markers[comps.index(p) % len(markers)], "s": 45,
                  "facecolors": "none", "edgecolors": f"C{comps.index(p) % 10}"}
            lab = p
        else:
            kw = style[kind]
            lab = {"primitive": "primitives", "oracle": "optimal (oracle)",
                   "baseline": "demonstrator (expert)"}[kind]
        ax.scatter([r.collision_rate], [r.off_paved_rate], zorder=3,
                   label=None if lab in shown else lab, **kw)
        shown.add(lab)
    ax.set_title(road, fontsize=9)
    ax.set_xlabel("collisions per step", fontsize=8)
    ax.set_ylabel("off-paved rate", fontsize=8)
    ax.tick_params(labelsize=7)
    if legend:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)


def front_figure(front: pd.DataFrame, gaps: pd.DataFrame, roads: list[str] | None = None
                 ) -> bytes:
    """PNG: the exact front of each road (``front.csv``'s corners; small multiples, one
    panel per road) with the demonstrator, every primitive, every composite and the oracle
    placed on it by their exact rates (``gaps.csv``'s ``off_paved_rate``,
    ``collision_rate``). One road: one panel."""
    from matplotlib.figure import Figure

    from .figures import png_bytes

    names = roads or list(dict.fromkeys(front["road"]))
    names = [r for r in names if r in set(front["road"]) and r in set(gaps["road"])]
    n = max(1, len(names))
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(3.2 * cols + 2.2, 2.8 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for i, road in enumerate(names):
        _draw_front(axes[i // cols][i % cols], front[front.road == road],
                    gaps[gaps.road == road], road, legend=i == cols - 1 or n == 1)
    for j in range(len(names), rows * cols):
        axes[j // cols][j % cols].set_visible(False)
    return png_bytes(fig)


def yardstick_section(t: pd.DataFrame, stats: dict, gaps: pd.DataFrame | None,
                      front: pd.DataFrame | None,
                      tolerances: Mapping[str, float] | None = None,
                      basis_dir: str | None = None) -> Section | None:
    """The report's section on the demonstrator and the front: the opening sentences, the
    simulators' collisions and verdicts against the demonstrator, the grid's model check,
    the small-multiples figure of the fronts and the per-road table of each policy's rates,
    its verdict against the demonstrator and its distance from the front."""
    text = yardstick_lines(t, tolerances) + simulator_lines(stats, t)
    note = provenance_line(basis_dir)
    if note:
        text.insert(0, note)
    mc = stats.get("model_check")
    if mc is not None and len(mc):
        inside = mc["inside"].astype(str).str.lower() == "true"
        worst = (mc["mean"] - mc["exact"]).abs().max()
        text.append(f"The grid's drives against its exact model: the exact long-run value lies "
                    f"inside the drives' 95% interval in {int(inside.sum())} of {len(mc)} "
                    f"(road, policy, rate) cells; the largest |mean - exact| is {worst:.4f} "
                    f"per step (the drives start on an empty road, the exact value is the "
                    f"long run's).")
    if not text:
        return None
    figures = []
    tables = []
    if front is not None and len(front) and gaps is not None and len(gaps):
        figures.append(("fronts", front_figure(front, gaps),
                        "Each road's exact front of (collisions, off-paved rate) per step "
                        "(black: the least off-paved rate at each collision rate), with the "
                        "demonstrator, the primitives, the composites and the oracle on it."))
        cost = front.drop_duplicates("road")[["road", "plans", "bound", "seconds"]]
        tables.append(("the front's cost per road", cost.reset_index(drop=True)))
    if gaps is not None and len(gaps) and "as_good_as_expert" in gaps:
        keep = ["road", "policy", "gap_closed", "off_paved_rate", "collision_rate",
                "expert_off_paved", "expert_collisions", "as_good_as_expert",
                "expert_game_value", "front_excess"]
        tables.append(("every policy beside the demonstrator and the front",
                       gaps[[c for c in keep if c in gaps]].reset_index(drop=True)))
    return Section("The demonstrator as the yardstick, and the exact front", text,
                   tables=tables, figures=figures, bullets=True)
