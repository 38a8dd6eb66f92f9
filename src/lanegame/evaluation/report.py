"""``lanegame report DIR``: a report built from a run's outputs only (no recomputation).

Reads ``DIR/metrics.parquet`` (or ``DIR/metrics.csv``; the columns of ``lanegame evaluate``,
plus the settings columns of ``lanegame batch``), every ``calibration.json`` under ``DIR``
(``lanegame calibrate``) and ``DIR/manifest.json``, and writes

- ``DIR/report.md`` with its figures in ``DIR/report/*.png``;
- ``DIR/report.html``: one self-contained file, the same figures embedded as base64 PNG.

Contents:

1. a computed summary of where the backends agree and where they differ;
2. an overview: per road and backend, the composite's rates and its rank by reward;
3. per road, the off-paved, collision and reward rates (thesis 4.5, MODEL.md section 5) of the
   composite and every primitive on each backend side by side, with 95% half-widths, and a
   figure of them;
4. the rank correlation (Spearman's rho, ``scipy.stats.spearmanr``) of the policies' ordering
   between each pair of backends, per road and metric;
5. the calibrated traffic parameters, with their 95% intervals;
6. the thesis's Appendix C numbers (Tables C.1, C.2; reference data shipped in
   ``lanegame.evaluation.reference``) beside ours on the grid.

A backend column is the ``backend`` value, with ``@<simulator>`` appended for the grid run
with traffic calibrated on that simulator (``calibrated_on``). When a run holds several
learners, seeds or settings, each distinct combination becomes its own "variant".
"""

from __future__ import annotations

import argparse
import base64
import html
import itertools
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import UserError
from ..runio import atomic_write_bytes, atomic_write_text

__all__ = ["Report", "build_report", "load_run", "rank_correlations", "reference_tables",
           "register", "write_report"]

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
    except Exception as exc:  # noqa: BLE001 - any unreadable table is the user's file
        raise UserError(f"{run_dir}: metrics: cannot read: {exc}") from None
    need = {"road", "policy", "backend"} | {c for m in METRICS for c in m[:2]}
    missing = sorted(need - set(table.columns))
    if missing:
        raise UserError(f"{run_dir}: metrics: missing column(s) {', '.join(missing)}")
    calibrations = []
    for path in sorted(run_dir.rglob("calibration.json")):
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise UserError(f"{path}: cannot read: {exc}") from None
        data["_file"] = str(path.relative_to(run_dir))
        calibrations.append(data)
    manifest = {}
    if (run_dir / "manifest.json").is_file():
        try:
            manifest = json.loads((run_dir / "manifest.json").read_text())
        except ValueError:
            manifest = {}
    return table, calibrations, manifest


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
            lambda r: ", ".join(f"{c}={v}" for c, v in zip(cols, r)), axis=1)
    else:
        t["variant"] = ""
    return t


def _natural(s: str) -> tuple:
    import re

    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", str(s)))


def _policy_order(policies) -> list[str]:
    ps = sorted(set(policies), key=_natural)
    return ([COMPOSITE] if COMPOSITE in ps else []) + [p for p in ps if p != COMPOSITE]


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


def _focus(policies: list[str]) -> str:
    return COMPOSITE if COMPOSITE in policies else policies[0]


def overview(t: pd.DataFrame) -> pd.DataFrame:
    """Per variant, road and backend: the composite's (else the first policy's) three rates and
    its rank among the road's policies by reward per step (1 = best)."""
    rows = []
    for (variant, road, label), g in t.groupby(["variant", "road", "label"], sort=False):
        g = g.groupby("policy", as_index=False).mean(numeric_only=True)
        focus = _focus(_policy_order(g["policy"]))
        me = g[g.policy == focus].iloc[0]
        rank = int((g["reward_per_step"] > me["reward_per_step"]).sum()) + 1
        rows.append({"variant": variant, "road": road, "backend": label, "policy": focus,
                     "off_paved_rate": me["off_paved_rate"],
                     "off_paved_ci95": me["off_paved_ci95"],
                     "collision_rate": me["collision_rate"],
                     "collision_ci95": me["collision_ci95"],
                     "reward_per_step": me["reward_per_step"], "reward_ci95": me["reward_ci95"],
                     "rank": rank, "policies": len(g)})
    return pd.DataFrame(rows)


def _pct(x: float) -> str:
    return f"{x:.3f}"


def summary_lines(t: pd.DataFrame, rho: pd.DataFrame, over: pd.DataFrame,
                  reference: dict[str, pd.DataFrame]) -> list[str]:
    """Sentences computed from the tables: where the backends agree and where they differ."""
    lines = []
    labels = _backend_order(t["label"])
    roads = sorted(t["road"].unique(), key=_natural)
    lines.append(f"{len(t)} rows: {len(roads)} road(s), {t['policy'].nunique()} policies, "
                 f"backend(s) {', '.join(labels)}"
                 + (f", {t['variant'].nunique()} variants" if t["variant"].nunique() > 1 else "")
                 + ".")
    if not over.empty:
        for label in labels:
            o = over[over.backend == label]
            if o.empty:
                continue
            best = int((o["rank"] == 1).sum())
            lines.append(f"On {label}, the {o['policy'].iloc[0]} has the best reward per step on "
                         f"{best} of {len(o)} road(s).")
    scored = []
    for a, b in itertools.combinations(labels, 2):
        r = rho[(rho.a == a) & (rho.b == b)]
        parts, n_roads = [], 0
        for metric, _ci, name, _low in METRICS:
            vals = r[r.metric == metric]["rho"].dropna()
            if len(vals):
                parts.append(f"{name.split()[0]} {vals.mean():+.2f}")
                n_roads = max(n_roads, len(vals))
        agree = []
        for (_variant, _road), g in t[t.label.isin([a, b])].groupby(["variant", "road"]):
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


def road_figure(g: pd.DataFrame, road: str) -> bytes:
    """Three panels (off-paved, collisions, reward): bars per policy, one colour per backend,
    95% half-widths as error bars."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .figures import png_bytes

    policies = _policy_order(g["policy"])
    labels = _backend_order(g["label"])
    fig = Figure(figsize=(max(7.0, 0.9 * len(policies) * 3), 3.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    width = 0.8 / max(1, len(labels))
    x = np.arange(len(policies))
    for ax, (metric, ci, name, low) in zip(axes, METRICS):
        for k, label in enumerate(labels):
            s = g[g.label == label].groupby("policy")[[metric, ci]].mean().reindex(policies)
            ax.bar(x + (k - (len(labels) - 1) / 2) * width, s[metric], width,
                   yerr=s[ci].fillna(0), capsize=2, label=label)
        ax.set_xticks(x, policies, rotation=60, fontsize=7)
        ax.set_title(f"{name} ({'lower' if low else 'higher'} is better)", fontsize=9)
    axes[0].legend(fontsize=7)
    fig.suptitle(road, fontsize=10)
    return png_bytes(fig)


def thesis_figure(pairs: dict[str, pd.DataFrame]) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .figures import png_bytes

    fig = Figure(figsize=(7.0, 3.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(pairs), squeeze=False)[0]
    for ax, (metric, p) in zip(axes, pairs.items()):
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
    title: str
    text: list[str]
    tables: list[tuple[str, pd.DataFrame]]
    figures: list[tuple[str, bytes]]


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


def _side_by_side(g: pd.DataFrame) -> pd.DataFrame:
    """Rows: policies; columns: metric x backend, ``value ± ci95``."""
    policies = _policy_order(g["policy"])
    labels = _backend_order(g["label"])
    m = g.groupby(["policy", "label"]).mean(numeric_only=True)
    out = pd.DataFrame({"policy": policies})
    for metric, ci, name, _low in METRICS:
        for label in labels:
            col = []
            for p in policies:
                if (p, label) in m.index:
                    col.append(_pm(m.loc[(p, label), metric], m.loc[(p, label), ci]))
                else:
                    col.append("")
            out[f"{name} [{label}]"] = col
    return out


def build_report(run_dir: Path) -> Report:
    """Everything the report shows, computed from ``run_dir``'s files."""
    table, calibrations, manifest = load_run(run_dir)
    if table.empty:
        raise UserError(f"{run_dir}: metrics: no rows (did every task fail? see ledger.sqlite)")
    t = _labels(table)
    reference = reference_tables()
    rho = rank_correlations(t)
    over = overview(t)
    sections = []
    title = f"lanegame report: {manifest.get('suite', Path(run_dir).name)}"
    sections.append(Section("Summary", summary_lines(t, rho, over, reference), [], []))

    ov = over.copy()
    if not ov.empty:
        ov["off-paved"] = [_pm(v, h) for v, h in zip(ov.off_paved_rate, ov.off_paved_ci95)]
        ov["collisions"] = [_pm(v, h) for v, h in zip(ov.collision_rate, ov.collision_ci95)]
        ov["reward"] = [_pm(v, h) for v, h in zip(ov.reward_per_step, ov.reward_ci95)]
        ov["rank"] = [f"{r} of {n}" for r, n in zip(ov["rank"], ov["policies"])]
        cols = (["variant"] if t["variant"].nunique() > 1 else []) + [
            "road", "backend", "policy", "off-paved", "collisions", "reward", "rank"]
        ov = ov.sort_values(["variant", "road", "backend"],
                            key=lambda s: s.map(_natural) if s.name != "backend" else s.map(
                                lambda b: _backend_order(t["label"]).index(b)))[cols]
    sections.append(Section(
        "Overview",
        [("Per road and backend: the composite's rates (mean ± 95% half-width over replicates) "
         "and its rank among the road's policies by reward per step (1 = best).")],
        [("overview", ov)], []))

    for (variant, road), g in sorted(t.groupby(["variant", "road"], sort=False),
                                     key=lambda kv: (kv[0][0], _natural(kv[0][1]))):
        name = road + (f" ({variant})" if variant else "")
        steps = sorted(g["steps"].unique()) if "steps" in g else []
        reps = sorted(g["replicates"].unique()) if "replicates" in g else []
        text = [(f"{len(g['policy'].unique())} policies on {', '.join(_backend_order(g.label))}; "
                f"steps {', '.join(map(str, steps))}; replicates {', '.join(map(str, reps))}.")]
        tables = [("rates", _side_by_side(g))]
        exact = [c for c in ("exact_off_paved_rate", "exact_collision_rate") if c in g]
        if exact and g[exact].notna().any().any():
            e = g.dropna(subset=exact).groupby(["policy", "label"], as_index=False)[exact].mean()
            tables.append(("exact long-run rates (road model)", e))
        sections.append(Section(f"Road {name}", text, tables,
                                [(f"{road}-{variant}" if variant else road,
                                  road_figure(g, name))]))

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
        mean = r.groupby(["metric", "pair"], as_index=False)["rho"].agg(["mean", "count"])
        sections.append(Section(
            "Rank correlation between backends",
            [("Spearman's rho of the policies' ordering on each road (1: the same order; "
             "-1: reversed; blank: fewer than 3 shared policies or a constant column).")],
            [("mean over roads", mean.rename(columns={"mean": "mean rho", "count": "roads"})),
             ("per road", wide)], []))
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
                                            c.get("lane_weights_ci95", []))):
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
            tables, [("thesis-vs-ours", thesis_figure(pairs))]))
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
h2{border-bottom:1px solid #ccc;margin-top:1.6em}"""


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
            body += [f"<p><em>{html.escape(name)}</em></p>", html_table(df)]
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


# ----------------------------------------------------------------------------------------------
# CLI


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report", help="Markdown + self-contained HTML report of a run directory",
        description=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", metavar="DIR", help="a lanegame batch or evaluate run directory")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    report = build_report(Path(args.run_dir))
    md, page = write_report(report, Path(args.run_dir))
    overview_rows = next((df for s in report.sections if s.title == "Overview"
                          for _n, df in s.tables), None)
    if overview_rows is not None and not overview_rows.empty:
        print(overview_rows.to_string(index=False))
    print(f"wrote {md} and {page}")
    return 0
