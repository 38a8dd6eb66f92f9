"""The demonstrator as the yardstick of every evaluation, and the exact front (docs/model.md
sections 5.6 and 5.7): the sentences the reports open with (:func:`yardstick_lines`,
:func:`simulator_lines`) from every policy against the thesis's heuristic expert on the three
rates (``expert.csv``) and the grid's exact values against its own drives
(``model_check.csv``), both computed in the pipeline
(:func:`lanegame.pipeline.verdicts.expert_comparisons`,
:func:`lanegame.pipeline.verdicts.model_check`); the note on where the yardstick comes from
(:func:`provenance_line`) and the front's figures (:func:`front_figure`). Pure functions of a
run's tables, apart from the figures' PNG bytes; the reports lay them out.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..fmt import small_rate
from ..pipeline.roles import EXPERT, Role, is_primitive, policy_order, role_of
from ..pipeline.verdicts import RATES, TOLERANCES, backend_label
from .sections import Section

__all__ = ["as_good_table", "collisions_in_words", "front_figure", "provenance_line",
           "simulator_lines", "tolerances_of", "yardstick_lines", "yardstick_section"]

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


def _better_state_level(t: pd.DataFrame, a: pd.DataFrame) -> str:
    """"the better state-level composite ... on K of N roads": per road the one of
    ``composite-gpi`` and ``composite-gated`` with the larger exact equal-weights reward (the
    larger share of the random-to-optimal gap), judged against the demonstrator as in ``a``
    (:func:`as_good_table`'s rows of one variant); empty unless both were driven."""
    from ..pipeline.compose import STATE_COMPOSITES

    if "exact_reward_per_step" not in t or not set(STATE_COMPOSITES) <= set(a["policy"]):
        return ""
    rows = t[t["exact_reward_per_step"].notna()]
    if "variant" in rows:
        rows = rows[rows["variant"] == a["variant"].iloc[0]]
    reward = rows.groupby(["road", "policy"])["exact_reward_per_step"].mean()
    good = a.set_index(["road", "policy"])["as_good_as_expert"]
    roads = list(dict.fromkeys(a["road"]))
    k = 0
    for road in roads:
        best = max(STATE_COMPOSITES, key=lambda c: reward.get((road, c), -np.inf))
        k += bool(good.get((road, best), False))
    return (f"the better state-level composite per road (by equal-weights reward) on {k} of "
            f"{len(roads)} roads")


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
    comps = [p for p in policy_order(a["policy"]) if role_of(p) is Role.COMPOSITE]
    if not comps:
        return []
    # the first variant's roads (a batch of several learners or seeds: the first, as
    # every other verdict line)
    a = a[a["variant"] == a["variant"].iloc[0]]
    parts = []
    for c in comps:
        g = a[a.policy == c]
        parts.append(f"{c} on {int(g.as_good_as_expert.sum())} of {len(g)} roads")
    better = _better_state_level(t, a)
    if better:
        parts.append(better)
    first = ("As good as the demonstrator in both criteria (exact long-run rates on the grid; "
             f"off-paved within +{tol['off_paved_rate']:g}, collisions within "
             f"+{tol['collision_rate']:g} per step): " + ", ".join(parts) + ".")
    mean = a.groupby("policy", sort=False)["collision_rate"].mean()
    e = float(a[a.policy == EXPERT]["collision_rate"].mean())
    coll = ("Collisions, mean over roads: " + ", ".join(
        f"{c} {collisions_in_words(float(mean[c]))} ({small_rate(mean[c])} per step)"
        for c in comps) + f"; the demonstrator {collisions_in_words(e)} ({small_rate(e)}).")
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
            prims = [p for p in mean.index if is_primitive(p)]
            comps = [p for p in policy_order(mean.index) if role_of(p) is Role.COMPOSITE]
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
    style: dict[Role, dict[str, Any]] = {
        Role.PRIMITIVE: {"marker": ".", "color": "tab:gray", "s": 30},
        Role.ORACLE: {"marker": "*", "color": "tab:green", "s": 90},
        Role.DEMONSTRATOR: {"marker": "D", "color": "tab:red", "s": 40}}
    shown: set[str] = set()
    markers = "osv^P"
    comps = [p for p in policy_order(g["policy"]) if role_of(p) is Role.COMPOSITE]
    for p in policy_order(g["policy"]):
        r = g[g.policy == p].iloc[0]
        kind = role_of(p)
        if kind is Role.BASELINE:  # random, keep-lane: not on the front's figure
            continue
        if kind is Role.COMPOSITE:
            kw = {"marker": markers[comps.index(p) % len(markers)], "s": 45,
                  "facecolors": "none", "edgecolors": f"C{comps.index(p) % 10}"}
            lab = p
        else:
            kw = style[kind]
            lab = {Role.PRIMITIVE: "primitives", Role.ORACLE: "optimal (oracle)",
                   Role.DEMONSTRATOR: "demonstrator (expert)"}[kind]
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
