"""``lanegame report DIR`` on an evaluate or batch run: a report built from the run's outputs
only (no recomputation), laid out by the report engine
(:func:`lanegame.evaluation.report.write_report`).

Reads ``DIR/metrics.parquet`` (or ``DIR/metrics.csv``; the columns of ``lanegame evaluate``,
plus the settings columns of ``lanegame batch``), every ``calibration.json`` under ``DIR``
(``lanegame calibrate``), ``DIR/manifest.json`` and the statistical tables beside them
(:mod:`lanegame.evaluation.run_data`). Contents, answers first:

1. the verdict (at most five computed sentences, :func:`lanegame.evaluation.summary.run_verdict`:
   the headline composite and why, its verdicts against the best primitive, its aggregates,
   how the backends agree) and its headline figure, every policy's reward per step per road;
2. the computed summary (:func:`lanegame.evaluation.summary.summary_lines`): each composite
   (``composite*``, thesis Algorithm 3) against the best primitive on each road and backend;
   the oracle ``optimal`` (the exact best response, a reference row, never counted as a
   learner or a primitive); how each backend's rates agree with the grid's;
3. the settings that produced the numbers, from ``manifest.json``, and per task for a batch;
4. the composites against the best primitive, at a glance (road x backend) and in detail;
5. grid against the simulators: per rate a scatter of the grid (x) against each other
   backend (y) with 95% CI bars and y = x, its agreement statistics beside it;
6. the roads' terrain (paved/unpaved legend, region boundaries);
7. per road, small multiples of the three rates (thesis 4.5, docs/model.md section 5);
8. the rank correlation (Spearman's rho) of the policies' ordering between backends;
9. the calibrated traffic parameters, with their 95% intervals;
10. the thesis's Appendix C numbers (Tables C.1, C.2) beside ours on the grid;
11. with traffic modes, the robustness sections (:mod:`lanegame.evaluation.robustness`).

A backend column is the ``backend`` value, with ``@<simulator>`` appended for the grid run
with traffic calibrated on that simulator (``calibrated_on``). When a run holds several
learners, seeds or settings, each distinct combination becomes its own "variant".
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pandas as pd

from ..errors import UserError
from ..pipeline.roles import policy_order
from ..pipeline.verdicts import (
    METRICS,
    agreement,
    agreement_counts,
    backend_order,
    composite_comparison,
    grid_pairs,
    headline_composite,
    paired_headline,
    rank_correlations,
)
from ..road import Road, natural_key
from .compare import display, equivalence_lines, thesis_pairs
from .figures import road_figure, scatter_figure, thesis_figure, thesis_rate_figure
from .robustness import equivalence_figure, robustness_sections
from .sections import Report, Section
from .tables import reference_tables

__all__ = ["build_report", "load_run", "load_stats", "verdict_section"]

from .run_data import NOT_VARIANT, load_run, load_stats, run_labels
from .summary import run_verdict, summary_lines
from .yardstick import tolerances_of, yardstick_lines, yardstick_section


def _headline(t: pd.DataFrame, comp: pd.DataFrame, stats: dict) -> str | None:
    paired = stats.get("comparisons")
    if paired is not None and len(paired):
        return paired_headline(paired)[0]
    return headline_composite(comp)[0] if len(comp) else None


def verdict_section(t: pd.DataFrame, comp: pd.DataFrame, stats: dict, agree: pd.DataFrame,
                    tolerances: dict | None = None) -> Section:
    """The verdict and the headline figure: every policy's reward per step per road on the
    grid (or the first backend), a marker per policy and road (the primitives one colour, the
    composites and the oracle a marker each), the legend beside the axes. The verdict opens
    with the demonstrator (:func:`lanegame.evaluation.yardstick.yardstick_lines`: as good as
    it in both criteria on K of N roads, per composite, and the collisions in words;
    docs/model.md section 5.6), then :func:`lanegame.evaluation.summary.run_verdict`'s
    lines, its last (what the run holds) kept."""
    label = "grid" if "grid" in set(t.label) else backend_order(t.label)[0]
    g = t[t.label == label]
    many = g["variant"].nunique() > 1
    fig = thesis_rate_figure(g, "reward_per_step", f"Reward per step per road on {label}"
                             + (" (mean over variants)" if many else ""), "reward per step")
    return Section("Verdict", [], figures=[(
        "headline", fig, f"Reward per step (higher is better) of every policy on each road, "
        f"{label}; roads by length: the primitives as dots with their average (left), the "
        f"composites and the oracle a marker each (right).")],
        verdict=_with_yardstick(yardstick_lines(t, tolerances),
                                run_verdict(t, comp, stats, agree, _headline(t, comp, stats))))


def _with_yardstick(yard: list[str], verdict: list[str]) -> list[str]:
    """The demonstrator's lines first, then the verdict's, its last line kept, at most
    five."""
    if not yard:
        return verdict
    return yard[:2] + verdict[:-1][:max(0, 4 - len(yard[:2]))] + verdict[-1:]


def _pm(v: float, h: float) -> str:
    """``value ± half-width`` (just the value when the half-width is unknown)."""
    v, h = float(v), float(h)
    if math.isnan(v):
        return ""
    return f"{v:.4f}" if math.isnan(h) else f"{v:.4f} ± {h:.4f}"


def _flatten(d: dict, prefix: str = "") -> list[tuple[str, str]]:
    out = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _flatten(v, key + ".")
        elif isinstance(v, list | tuple):
            out.append((key, " ".join(map(str, v))))
        else:
            out.append((key, "" if v is None else str(v)))
    return out


def settings_section(manifest: dict, t: pd.DataFrame) -> Section:
    """The settings that produced the numbers, from the run's ``manifest.json`` (its
    command, configuration, budgets, seed and package versions)."""
    if not manifest:
        return Section("Settings", ["The run has no manifest.json: its settings are unknown."],
                       [], [])
    rows = []
    if "argv" in manifest:
        rows.append(("command line", " ".join(map(str, manifest["argv"]))))
    for k in ("suite", "suite_source", "seed"):
        if k == "seed" and manifest.get(k) is None and "seed" in t:
            # a batch has one seed per task, not one for the run
            seeds = sorted(t["seed"].dropna().unique(), key=natural_key)
            rows.append((k, "per task: " + ", ".join(map(str, seeds))))
        elif k in manifest:
            rows.append((k, str(manifest[k])))
    if isinstance(manifest.get("settings"), dict):
        rows += _flatten(manifest["settings"], "settings.")
    if isinstance(manifest.get("config"), dict):
        rows.append(("config", ", ".join(f"{k}={v}" for k, v in _flatten(manifest["config"])
                                         if k not in ("suite", "out"))))
    run = [f"{k} {manifest[k]}" for k in ("started", "seconds", "tasks", "done", "failed")
           if k in manifest]
    if run:
        rows.append(("run", ", ".join(run)))
    if isinstance(manifest.get("versions"), dict):
        rows.append(("versions", ", ".join(f"{k} {v}" for k, v in manifest["versions"].items())))
    if "platform" in manifest:
        rows.append(("platform", str(manifest["platform"])))
    text = ["From the run's manifest.json: the budgets under settings.* produced every number "
            "below (steps and replicates per policy, Phase 1/Phase 2 iterations, demonstrations, "
            "calibration steps)."]
    per_row = [c for c in ("steps", "replicates", "learner", "seed") if c in t]
    if per_row:
        text.append("Per row of the metrics table: " + "; ".join(
            f"{c} {', '.join(map(str, sorted(t[c].dropna().unique(), key=natural_key)))}"
            for c in per_row) + ".")
    tables = [("manifest", pd.DataFrame(rows, columns=["setting", "value"]))]
    tasks = _task_settings(t)
    if tasks is not None:
        tables.append(("settings per task", tasks))
    return Section("Settings", text, tables)


def _task_settings(t: pd.DataFrame) -> pd.DataFrame | None:
    """One row per task of a batch (``task`` column): its seed, learner and the settings that
    vary between tasks; None for a run of one task."""
    if "task" not in t or t["task"].nunique() <= 1:
        return None
    skip = NOT_VARIANT - {"steps", "replicates", "calibrated_on"} | {"label", "variant"}
    cols = [c for c in t.columns if c not in skip and c != "task"]
    per = t.groupby("task", sort=False)[cols].first()
    keep = [c for c in cols if c in ("seed", "learner", "kind", "backend")
            or per[c].nunique(dropna=False) > 1]
    out = per[keep].reset_index()
    return out.iloc[sorted(range(len(out)), key=lambda i: natural_key(str(out["task"].iloc[i])))]


def overview_section(comp: pd.DataFrame, t: pd.DataFrame) -> Section:
    """Each composite against the best primitive, per road and backend (the summary's
    numbers)."""
    if comp.empty:
        return Section("Composites against the primitives",
                       ["No policy named composite* in this run."], [], [])
    ov = comp.copy()
    ov["reward ± CI"] = [_pm(v, h) for v, h in zip(ov.reward, ov.reward_ci95, strict=True)]
    ov["best primitive ± CI"] = [_pm(v, h)
                                 for v, h in zip(ov.best_reward, ov.best_ci95, strict=True)]
    ov["difference ± CI"] = [_pm(v, h) for v, h in zip(ov["diff"], ov.diff_ci95, strict=True)]
    ov["rank"] = [f"{r} of {n}" for r, n in zip(ov["rank"], ov["learners"], strict=True)]
    cols = (["variant"] if t["variant"].nunique() > 1 else []) + [
        "road", "backend", "composite", "reward ± CI", "best_primitive",
        "best primitive ± CI", "difference ± CI", "verdict", "rank"]
    if ov["oracle_reward"].notna().any():
        ov["oracle ± CI"] = [_pm(v, h)
                             for v, h in zip(ov.oracle_reward, ov.oracle_ci95, strict=True)]
        cols.append("oracle ± CI")
    order = backend_order(t["label"])
    comps = policy_order(ov["composite"])
    ov = ov.iloc[sorted(range(len(ov)), key=lambda i: (
        str(ov["variant"].iloc[i]), natural_key(ov["road"].iloc[i]),
        order.index(ov["backend"].iloc[i]), comps.index(ov["composite"].iloc[i])))]
    ov = ov[cols].rename(columns={"best_primitive": "best primitive"})
    # at a glance: one row per (road, composite), one column per backend
    mark = {"better": "better", "within CI": "≈ within CI", "worse": "worse", "": ""}
    glance = comp.assign(cell=[f"{mark[v]} ({d:+.3f})" if v else ""
                               for v, d in zip(comp.verdict, comp["diff"], strict=True)])
    index = (["variant"] if t["variant"].nunique() > 1 else []) + ["road", "composite"]
    glance = glance.pivot_table(index=index, columns="backend", values="cell",
                                aggfunc="first").reindex(columns=[
                                    b for b in order if b in set(comp.backend)])
    glance = glance.reset_index()
    glance = glance.iloc[sorted(range(len(glance)), key=lambda i: (
        natural_key(glance["road"].iloc[i]), comps.index(glance["composite"].iloc[i])))]
    glance.columns.name = None
    return Section(
        "Composites against the primitives",
        ["Per road and backend, each composite's reward per step against the best primitive's "
         "(mean ± 95% half-width over replicates; the difference's half-width combines both in "
         "quadrature): better / ≈ within CI / worse, with the difference in brackets. The "
         "detailed table gives both rewards, the best primitive's name and the rank among the "
         "learners (composites and primitives; the oracle and baselines are not counted)."],
        [("at a glance: verdict (composite - best primitive)", glance)], [],
        details=[("composites against the best primitive, in detail", ov)])


def paired_section(stats: dict[str, pd.DataFrame]) -> Section:
    """The composites against the primitives by paired verdicts (``comparisons.csv``), with
    the aggregates across roads (``aggregates.csv``) at the top."""
    comp = stats["comparisons"]
    agg = stats.get("aggregates", pd.DataFrame())
    title = "Composites against the primitives"
    if comp.empty:
        return Section(title, ["No composite and primitive driven together in this run."],
                       [], [])
    best = comp[comp["best"].astype(bool)]
    glance = best.assign(cell=[f"{v} ({d:+.4f})" for v, d in zip(best.verdict, best["diff"],
                                                                  strict=True)])
    glance = glance.pivot_table(index=["road", "policy"], columns=["backend", "traffic"],
                                values="cell", aggfunc="first")
    glance.columns = [f"{b}" + (f" ({m})" if m != "thesis" else "") for b, m in zip(
        glance.columns.get_level_values(0), glance.columns.get_level_values(1), strict=True)]
    glance = glance.reset_index()
    glance = glance.iloc[sorted(range(len(glance)), key=lambda i: (
        natural_key(glance["road"].iloc[i]),
        policy_order(glance["policy"]).index(glance["policy"].iloc[i])))]
    _, score = paired_headline(comp)
    text = ["Aggregates across roads (rliable; stratified bootstrap 95% intervals over roads "
            "and replicates): the mean gap closed (grid), the mean reward per step and the "
            "probability that the composite's drive beats the best primitive's drive of the "
            "same replicate (docs/model.md section 9.5).",
            "Paired verdicts: replicate j of every policy meets the same traffic, so the "
            "composite-minus-primitive difference is paired; its 95% t interval decides better "
            "(low > 0), worse (high < 0), equivalent (inside the margin) or tied "
            "(docs/model.md section 9.3). The detailed table has every primitive, with the "
            "Holm-adjusted p-value of 'worse'."]
    tables = [("aggregates across roads", agg)] if len(agg) else []
    tables += [("headline score", score),
               ("at a glance: verdict against the best primitive (difference)", glance)]
    return Section(title, text, tables, [], details=[("every comparison", comp)])


def grid_vs_simulators_section(pairs: pd.DataFrame, agree: pd.DataFrame,
                               t: pd.DataFrame, equiv: pd.DataFrame | None = None) -> Section:
    """Does a policy's rate on a simulator match its rate on the grid? One scatter figure per
    rate, its agreement statistics beside it; with ``equiv`` (``agreement.csv``) first the
    equivalence tests' counts per simulator and traffic mode."""
    title = "Grid against the simulators"
    if pairs.empty:
        return Section(title, ["Needs the grid and at least one other backend; this run has "
                               + ", ".join(backend_order(t.label)) + "."], [], [])
    tables, details, words, figures = [], [], [], []
    if equiv is not None and len(equiv):
        counts = agreement_counts(equiv)
        words = (["Equivalence (docs/model.md section 9.4): the simulator's per-replicate "
                  "rates against the calibrated grid's exact expectation of a drive of the same "
                  "length, two one-sided t tests at 5% with margins (per step) "
                  + ", ".join(f"{str(m).split('_')[0]} {g:g}" for m, g in
                              equiv.groupby("metric", sort=False)["margin"].first().items())
                  + "."] + equivalence_lines(counts))
        tables = [("equivalence: verdicts per simulator and traffic mode", counts)]
        details = [("every equivalence test", equiv)]
        figures = [("grid-vs-simulators-equivalence", equivalence_figure(counts))]
    beside = []
    for metric, _ci, name, _low in METRICS:
        st = agree[agree.metric == metric].drop(columns="metric")
        if st.empty:
            continue
        beside.append((f"grid-vs-{metric}", scatter_figure(pairs, metric, agree),
                       f"{name}: agreement with the grid", st))
    return Section(title, words + [
        "x: the policy's rate on the grid; y: the same policy on the same road on each other "
        "backend (highway-env, SUMO, and the grid driven with traffic calibrated on each). Points "
        "on the dashed line y = x agree; bars are 95% half-widths. Statistics: bias = mean of "
        "y - x, r = Pearson, rho = Spearman, within CI = share of points whose difference lies "
        "within its 95% half-width (descriptive; the verdicts are the equivalence tests)."],
        tables, figures, beside, details)


def roads_section(t: pd.DataFrame, manifest: dict) -> Section:
    """The terrain of the run's roads (the suite's road files, else the built-in roads)."""
    roads, missing = _run_roads(sorted(t["road"].unique(), key=natural_key), manifest)
    if not roads:
        return Section("Roads", [f"Terrain not available for {', '.join(missing)}."], [], [])
    from .figures import png_bytes, roads_figure

    text = ["Terrain per road (rows in driving order, lanes 1..L left to right), region "
            "boundaries dashed (docs/model.md section 7)."]
    if missing:
        text.append(f"Not drawn (road file not found): {', '.join(missing)}.")
    return Section("Roads", text, [], [("roads", png_bytes(roads_figure(roads)))])


def _run_roads(names: list[str], manifest: dict):
    """The roads the run names: from its suite (``manifest["suite_source"]``) when it can be
    read, else the built-in road of that name. Reading the road definitions is not a
    recomputation: the terrain is an input."""
    from ..scenarios import builtin_road_names, load_road, load_suite

    by_name: dict[str, Road] = {}
    source = str(manifest.get("suite_source", ""))
    if source:
        try:
            suite = load_suite(source.removeprefix("builtin:"))
            for road in suite.evaluation_roads() + suite.basis_roads():
                by_name.setdefault(road.name, road)
        except (UserError, OSError):
            pass
    builtin = set(builtin_road_names())
    roads, missing = [], []
    for n in names:
        if n not in by_name and n in builtin:
            by_name[n] = load_road(n)
        (roads.append(by_name[n]) if n in by_name else missing.append(n))
    return roads, missing


def _rates_long(g: pd.DataFrame) -> pd.DataFrame:
    """Rows: (policy, backend) in the figure's order; columns: the three rates, ``value ±
    ci95``."""
    m = g.groupby(["policy", "label"]).mean(numeric_only=True)
    rows = []
    for p in policy_order(g["policy"]):
        for label in backend_order(g["label"]):
            if (p, label) not in m.index:
                continue
            row = {"policy": display(p), "backend": label}
            for metric, ci, name, _low in METRICS:
                row[name] = _pm(m[metric].at[(p, label)], m[ci].at[(p, label)])
            rows.append(row)
    return pd.DataFrame(rows)


def _no_rows(run_dir: Path, manifest: dict) -> str:
    """What to do about a run whose metrics have no row: a batch's tasks failed (its ledger
    says why); an evaluate run (it has no ledger) is run again."""
    name = "metrics.parquet" if (run_dir / "metrics.parquet").is_file() else "metrics.csv"
    if (run_dir / "ledger.sqlite").is_file():
        return (f"{run_dir / name}: no rows (did every task fail? see "
                f"{run_dir / 'ledger.sqlite'}, table tasks)")
    command = str(manifest.get("command") or "evaluate")
    return (f"{run_dir / name}: no rows: the run wrote no metrics; run `lanegame {command} "
            f"... --out {run_dir} --overwrite` again, then `lanegame report {run_dir}`")


def build_report(run_dir: Path) -> Report:
    """Everything the report shows, computed from ``run_dir``'s files: the verdict and its
    headline figure first, then the summary, the settings and the detailed sections."""
    table, calibrations, manifest = load_run(run_dir)
    if table.empty:
        raise UserError(_no_rows(Path(run_dir), manifest))
    t = run_labels(table)
    reference = reference_tables()
    rho = rank_correlations(t)
    comp = composite_comparison(t)
    pairs = grid_pairs(t)
    agree = agreement(pairs)
    stats = load_stats(run_dir)
    title = f"lanegame report: {manifest.get('suite', Path(run_dir).name)}"
    summary = summary_lines(t, rho, comp, reference, agree, stats)
    # the demonstrator's tolerances: an evaluate run's config, a batch's suite settings
    cfg: dict = manifest["config"] if isinstance(manifest.get("config"), dict) else {}
    tolerances = tolerances_of(cfg if "off_paved_tolerance" in cfg
                               else manifest.get("settings"))
    sections = [verdict_section(t, comp, stats, agree, tolerances),
                Section("Summary", summary, bullets=True),
                *_yardstick(t, stats, run_dir, manifest, tolerances),
                settings_section(manifest, t),
                paired_section(stats) if "comparisons" in stats else overview_section(comp, t),
                grid_vs_simulators_section(pairs, agree, t, stats.get("agreement")),
                roads_section(t, manifest)]
    sections += road_sections(t)
    sections.append(rank_section(rho, t))
    sections.append(calibration_section(calibrations))
    sections.append(thesis_section(t, reference))
    sections.extend(robustness_sections(table, stats))
    return Report(title, sections)


def _yardstick(t: pd.DataFrame, stats: dict, run_dir: Path, manifest: dict,
               tolerances: dict) -> list[Section]:
    """The section on the demonstrator and the exact front
    (:func:`lanegame.evaluation.yardstick.yardstick_section`), from the run's gaps.csv and
    front.csv where it has them (an evaluate run; a batch has neither)."""
    def read(name: str) -> pd.DataFrame | None:
        path = Path(run_dir) / name
        try:
            return pd.read_csv(path) if path.is_file() else None
        except Exception as exc:
            raise UserError(f"{path}: cannot read: {exc}") from None

    sec = yardstick_section(t, stats, read("gaps.csv"), read("front.csv"), tolerances,
                            manifest.get("basis_dir"))
    return [sec] if sec is not None else []


def road_sections(t: pd.DataFrame) -> list[Section]:
    """Per road (and variant): the three rates' small multiples and their numbers."""
    out = []
    for (variant, road), g in sorted(t.groupby(["variant", "road"], sort=False),
                                     key=lambda kv: (kv[0][0], natural_key(str(kv[0][1])))):
        name = str(road) + (f" ({variant})" if variant else "")
        steps = sorted(g["steps"].unique()) if "steps" in g else []
        reps = sorted(g["replicates"].unique()) if "replicates" in g else []
        text = [(f"{len(g['policy'].unique())} policies on {', '.join(backend_order(g.label))}; "
                f"steps {', '.join(map(str, steps))}; replicates {', '.join(map(str, reps))}. "
                 "Composites (shaded, bold) on top; the oracle, when present, at the bottom.")]
        tables = [("rates (the figure's numbers)", _rates_long(g))]
        exact = [c for c in ("exact_off_paved_rate", "exact_collision_rate") if c in g]
        if exact and g[exact].notna().any().any():
            e = g.dropna(subset=exact).groupby(["policy", "label"], as_index=False)[exact].mean()
            tables.append(("exact long-run rates (road model)", e))
        out.append(Section(f"Road {name}", text, [],
                           [(f"{road}-{variant}" if variant else str(road), road_figure(g, name))],
                           details=tables))
    return out


def rank_section(rho: pd.DataFrame, t: pd.DataFrame) -> Section:
    """Spearman's rho of the policies' orderings between backends: the mean over roads per
    pair of backends, and per road folded."""
    title = "Rank correlation between backends"
    r = rho.copy()
    if r.empty or not r["rho"].notna().any():
        return Section(title, ["Needs at least two backends with 3 or more shared policies; "
                               "this run has " + ", ".join(backend_order(t.label)) + "."])
    r["pair"] = r["a"] + " vs " + r["b"]
    wide = r.pivot_table(index=["variant", "road"], columns=["metric", "pair"],
                         values="rho", aggfunc="mean", dropna=False)
    wide.columns = [f"{m.split('_')[0]} {p}" for m, p in zip(
        wide.columns.get_level_values(0), wide.columns.get_level_values(1), strict=True)]
    wide = wide.reset_index()
    wide = wide.iloc[sorted(range(len(wide)), key=lambda i: natural_key(wide["road"].iloc[i]))]
    if t["variant"].nunique() <= 1:
        wide = wide.drop(columns="variant")
    # one row per pair of backends, a column per rate (and how many roads it averages)
    agg = r.groupby(["pair", "metric"])["rho"].agg(["mean", "count"])
    mean = agg["mean"].unstack("metric")
    mean = mean[[m for m, *_ in METRICS if m in mean.columns]]
    mean.columns = [f"{n.split(' rate')[0].split(' per')[0]} rho" for m, _c, n, _l in METRICS
                    if m in mean.columns]
    mean["roads"] = agg["count"].groupby(level="pair").max()
    pairs_order = [f"{a} vs {b}" for a, b in itertools.combinations(
        backend_order(t["label"]), 2)]
    mean = mean.reindex([p for p in pairs_order if p in mean.index]).reset_index()
    return Section(title, [("Spearman's rho of the policies' ordering on each road (1: the "
                            "same order; -1: reversed; blank: fewer than 3 shared policies or "
                            "a constant column).")],
                   [("mean over roads", mean)], [], details=[("per road", wide)])


def calibration_section(calibrations: list[dict]) -> Section:
    """The calibrated traffic parameters with their 95% intervals."""
    if not calibrations:
        return Section("Calibrated traffic", ["This run holds no calibration."])
    rows = []
    for c in calibrations:
        lo, hi = c.get("spawn_ci95", [float("nan")] * 2)
        row = {"backend": c.get("backend", ""), "file": c["_file"],
               "spawn p": _pm(c.get("spawn_probability", float("nan")), float("nan")),
               "spawn p 95% CI": f"[{lo:.4f}, {hi:.4f}]",
               "configured p": c.get("configured", {}).get("spawn_probability", "")}
        for j, (w, ci) in enumerate(zip(c.get("lane_weights", []),
                                        c.get("lane_weights_ci95", []), strict=False)):
            row[f"lane {j + 1}"] = f"{w:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]"
        row["arrivals"] = c.get("arrivals", "")
        rows.append(row)
    return Section("Calibrated traffic",
                   [("Grid traffic estimated from each simulator's observed arrivals (maximum "
                     "likelihood, Wilson 95% intervals); the grid@<simulator> rows are driven "
                     "with it.")], [("calibration", pd.DataFrame(rows))])


def thesis_section(t: pd.DataFrame, reference: dict[str, pd.DataFrame]) -> Section:
    """The thesis's Appendix C beside our grid rates: a scatter, the tables folded."""
    grid = t[t.label == "grid"]
    pairs = {m: thesis_pairs(grid, ref, m) for m, ref in reference.items()}
    pairs = {m: p for m, p in pairs.items() if len(p)}
    if not pairs:
        why = ("the reference tables are not installed" if not reference else
               "no grid rows with the thesis's roads and policies")
        return Section("Thesis beside ours", [f"Nothing to compare: {why}."])
    tables = []
    for metric, p in pairs.items():
        wide = p.assign(diff=p["ours"] - p["thesis"])
        wide = wide.iloc[sorted(range(len(wide)), key=lambda i: (
            natural_key(wide["road"].iloc[i]), policy_order(p.policy).index(
                wide["policy"].iloc[i])))]
        tables.append((metric.replace("_", " "), wide))
    return Section(
        "Thesis beside ours",
        [("Thesis Appendix C (Table C.1 off-paved, C.2 collisions; 4,500 steps per policy) "
          "beside our grid rates (means over replicates).")],
        [], [("thesis-vs-ours", thesis_figure(pairs))], details=tables)
