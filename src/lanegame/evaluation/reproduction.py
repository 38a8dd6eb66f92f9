"""The report of a ``lanegame reproduce`` run (the thesis's Chapter 4), built through the report
engine (:func:`lanegame.evaluation.report.write_report`).

- :func:`reproduction_data` takes the tables the report shows from a
  :class:`lanegame.pipeline.results.ReproductionResult` in memory (``lanegame reproduce``);
  :func:`load_reproduction_data` reads the same from a reproduce run directory
  (``DIR/manifest.json``, ``DIR/basis/``, ``DIR/experiments/<id>/``, ``DIR/evaluation/``;
  ``lanegame report DIR``). Both give a :class:`ReproductionData`, plain tables, and the
  same report;
- :func:`reproduction_report` lays it out, answers first: a verdict of at most five lines
  (did the thesis reproduce; which of Tables C.1/C.2 agree and by how much; where ours differ
  and why; how the composites beyond the thesis do), then thesis Figures 4.24 and 4.25, then
  the detailed sections, every long table folded below its figures.

The sentences (:func:`statements`) are those of the report ``lanegame reproduce`` has written
so far; the per-road targets they state are :mod:`lanegame.evaluation.thesis_targets`.
A little over 500 lines: the loading, the sentences, the verdict and the sections of one
report, each a function of its own.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import pandas as pd

from ..errors import UserError
from ..fmt import small_rate
from ..pipeline.compose import EXPERIMENTS
from ..pipeline.results import EvaluationResult, ReproductionResult
from ..pipeline.roles import Role, is_primitive, role_of
from .figures import THESIS_RATE_FIGURES, thesis_figure, thesis_rate_figure
from .sections import Report, Section
from .tables import reference_tables
from .thesis_targets import targets, thesis_tables
from .yardstick import collisions_in_words, tolerances_of, yardstick_lines, yardstick_section

__all__ = ["STATEMENTS", "ExperimentData", "ReproductionData", "is_reproduction_run",
           "load_reproduction_data", "reproduction_data", "reproduction_report",
           "settings_lines", "statements", "worst_table",
           "targets", "thesis_tables"]


#: The title of the report's section of statements (what ``lanegame reproduce`` prints after
#: the verdict).
STATEMENTS = "Where we agree and where we differ"


@dataclass(frozen=True, eq=False)
class ExperimentData:
    """One section 4.4 experiment: its id, the thesis figure it reproduces, its description,
    the final weights (``{"region 1": {"R1": w, ...}, ...}``), its final games (``games.csv``:
    ``lp_value``, ``mw_check`` per region) and its figure (PNG)."""

    id: str
    figure: str
    description: str
    final_weights: Mapping[str, Mapping[str, float]]
    games: pd.DataFrame
    png: bytes


@dataclass(frozen=True, eq=False)
class ReproductionData:
    """Everything the reproduction report shows, as plain tables.

    metrics       evaluation/metrics.csv (one row per road and policy)
    worst         the compositions' worst_case.csv, a ``road`` column in front (or None)
    gaps          evaluation/gaps.csv (or None)
    comparisons   evaluation/comparisons.csv, the paired verdicts (or None)
    search        evaluation/assignment_search.csv (or None)
    experiments   the section 4.4 experiments
    basis_config  Phase 1 settings (the basis manifest's ``config``)
    composition_config  Phase 2 settings (a composition manifest's ``config.composition``)
    evaluation    the drive budget: ``steps``, ``replicates``, ``backend``
    times         seconds per step of the run (``basis``, ``compositions``, ...)
    basis         the basis directory as shown (relative to the run when inside it)
    thesis_figures  thesis Figures 4.24/4.25 already drawn (PNG by file stem,
                  :func:`lanegame.evaluation.figures.thesis_rate_pngs`); drawn from
                  ``metrics`` where missing
    front         evaluation/front.csv, each road's exact front (or None)
    stats         the statistics tables by name (``expert``, ``model_check``, ...)
    tolerances    the demonstrator's tolerances per rate (docs/model.md section 5.6)
    basis_dir     the basis directory itself (its manifest says where its demonstrations
                  came from)
    """

    metrics: pd.DataFrame
    worst: pd.DataFrame | None = None
    gaps: pd.DataFrame | None = None
    comparisons: pd.DataFrame | None = None
    search: pd.DataFrame | None = None
    experiments: tuple[ExperimentData, ...] = ()
    basis_config: Mapping = field(default_factory=dict)
    composition_config: Mapping = field(default_factory=dict)
    evaluation: Mapping = field(default_factory=dict)
    times: Mapping[str, float] = field(default_factory=dict)
    basis: str = "basis"
    thesis_figures: Mapping[str, bytes] = field(default_factory=dict)
    front: pd.DataFrame | None = None
    stats: Mapping[str, pd.DataFrame] = field(default_factory=dict)
    tolerances: Mapping[str, float] = field(default_factory=dict)
    basis_dir: str = ""


# ---------------------------------------------------------------------------------------------
# Loading


def worst_table(evaluation: EvaluationResult) -> pd.DataFrame | None:
    """Every road's worst case over nature (its composition's ``worst_case.csv`` with the road
    in front), in the order of the metrics; None when no road has one."""
    rows = []
    for road in dict.fromkeys(evaluation.metrics.road):
        rc = evaluation.compositions.get(str(road))
        if rc is not None and rc.worst_case is not None:
            w = rc.worst_case.copy()
            w.insert(0, "road", road)
            rows.append(w)
    return pd.concat(rows, ignore_index=True) if rows else None


def _shown(basis_dir: str | Path, run_dir: Path) -> str:
    # a basis inside the run is named relative to it (the run is written in a staging
    # directory and moved into place, lanegame.runio)
    try:
        return str(Path(basis_dir).resolve().relative_to(Path(run_dir).resolve()))
    except ValueError:
        return str(basis_dir)


def _budget(metrics: pd.DataFrame) -> dict:
    return {"steps": int(metrics.steps.iloc[0]) if len(metrics) else None,
            "replicates": int(metrics.replicates.iloc[0]) if len(metrics) else None,
            "backend": str(metrics.backend.iloc[0]) if len(metrics) else ""}


def reproduction_data(result: ReproductionResult, comparisons: pd.DataFrame | None,
                      figures: Mapping[str, bytes], run_dir: Path,
                      thesis_figures: Mapping[str, bytes] | None = None,
                      stats: Mapping[str, pd.DataFrame] | None = None) -> ReproductionData:
    """The report's tables from a reproduction computed in memory: ``comparisons`` the paired
    verdicts (:func:`lanegame.pipeline.verdicts.comparisons`), ``figures`` each experiment's
    figure (PNG) by id, ``run_dir`` the run directory the report is written into (the basis
    is named relative to it), ``thesis_figures`` Figures 4.24/4.25 already drawn. The basis's
    own settings are read from its manifest: the basis is Phase 2's input, written before it
    (``--basis DIR`` reuses one)."""
    ev = result.evaluation
    basis_man = Path(result.basis_dir) / "manifest.json"
    basis_config = (_json(basis_man).get("config", {}) if basis_man.is_file() else {})
    exps = tuple(ExperimentData(e.id, e.figure, e.description,
                                result.compositions[e.id].summary()["final_weights"],
                                result.compositions[e.id].games, figures.get(e.id, b""))
                 for e in result.experiments)
    comp = json.loads(json.dumps(asdict(result.config.evaluate.composition)))
    return ReproductionData(
        metrics=ev.metrics, worst=worst_table(ev), gaps=ev.gaps,
        comparisons=comparisons, search=ev.search if len(ev.search) else None,
        experiments=exps, basis_config=basis_config, composition_config=comp,
        evaluation=_budget(ev.metrics), times=dict(result.times),
        basis=_shown(result.basis_dir, run_dir), thesis_figures=dict(thesis_figures or {}),
        front=ev.front if len(ev.front) else None, stats=dict(stats or {}),
        tolerances=tolerances_of(asdict(result.config.evaluate)),
        basis_dir=str(result.basis_dir))


def is_reproduction_run(run_dir: Path) -> bool:
    """Whether ``run_dir`` is the top directory of a ``lanegame reproduce`` run."""
    run_dir = Path(run_dir)
    man = run_dir / "manifest.json"
    if man.is_file():
        try:
            if json.loads(man.read_text()).get("command") == "reproduce":
                return True
        except (OSError, ValueError, AttributeError):
            pass
    return (run_dir / "evaluation" / "metrics.csv").is_file() and (
        run_dir / "experiments").is_dir()


def _json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: cannot read: {exc}") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a JSON object")
    return data


def _csv(path: Path, required: bool = False) -> pd.DataFrame | None:
    if not path.is_file():
        if required:
            raise UserError(f"{path}: no such file (is this a lanegame reproduce run?)")
        return None
    try:
        return pd.read_csv(path)
    except Exception as exc:
        raise UserError(f"{path}: cannot read: {exc}") from None


def _experiment(d: Path, figure: str, description: str) -> ExperimentData:
    man = _json(d / "manifest.json")
    games = _csv(d / "games.csv", required=True)
    assert games is not None  # required=True raises instead
    png = d / "figure.png"
    return ExperimentData(d.name, figure, description, man.get("final_weights", {}), games,
                          png.read_bytes() if png.is_file() else b"")


def load_reproduction_data(run_dir: Path, experiments: Mapping[str, tuple[str, str]] | None
                           = None, basis_dir: Path | None = None) -> ReproductionData:
    """Read a reproduce run directory as ``lanegame reproduce`` writes it. ``experiments``:
    each experiment id's (thesis figure, description), which the run's files do not hold
    (default :data:`lanegame.pipeline.compose.EXPERIMENTS`), in the order to show them when
    the run's manifest does not list them; unknown ids get blanks. ``basis_dir``: the basis,
    when it is neither ``run_dir/basis`` nor named by the run's manifest (a reused basis,
    before the manifest is written)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"{run_dir}: DIR: no such run directory")
    eval_dir = run_dir / "evaluation"
    metrics = _csv(eval_dir / "metrics.csv", required=True)
    assert metrics is not None
    man = _json(run_dir / "manifest.json") if (run_dir / "manifest.json").is_file() else {}
    config = man.get("config", {}) if isinstance(man.get("config"), dict) else {}
    worst_rows = []
    for road in dict.fromkeys(metrics.road):
        w = _csv(eval_dir / "compositions" / str(road) / "worst_case.csv")
        if w is not None:
            w.insert(0, "road", road)
            worst_rows.append(w)
    # the run's own basis first (a copied run still names where it was written)
    if basis_dir is None:
        basis_dir = run_dir / "basis"
        if not (basis_dir / "manifest.json").is_file() and man.get("basis_dir"):
            basis_dir = Path(man["basis_dir"])
    basis_dir = Path(basis_dir)
    basis_config = (_json(basis_dir / "manifest.json").get("config", {})
                    if (basis_dir / "manifest.json").is_file() else {})
    comp = next(iter(sorted((eval_dir / "compositions").glob("*/manifest.json"))), None)
    comp_config = (_json(comp).get("config", {}).get("composition", {}) if comp else {})
    if experiments is None:
        experiments = {e.id: (e.figure, e.description) for e in EXPERIMENTS}
    known = dict(experiments)
    found = sorted(p.name for p in (run_dir / "experiments").glob("*") if p.is_dir())
    ids = list(config.get("experiments") or [i for i in known if i in found]
               + [i for i in found if i not in known])
    exps = tuple(_experiment(run_dir / "experiments" / i, *known.get(i, ("", "")))
                 for i in ids if (run_dir / "experiments" / i / "manifest.json").is_file())
    shown = _shown(basis_dir, run_dir)
    evaluation = _budget(metrics)
    return ReproductionData(
        metrics=metrics,
        worst=pd.concat(worst_rows, ignore_index=True) if worst_rows else None,
        gaps=_csv(eval_dir / "gaps.csv"), comparisons=_csv(eval_dir / "comparisons.csv"),
        search=_csv(eval_dir / "assignment_search.csv"), experiments=exps,
        basis_config=basis_config, composition_config=comp_config, evaluation=evaluation,
        times={k: float(v) for k, v in (man.get("times") or {}).items()}, basis=shown,
        # the evaluation's own drawing of Figures 4.24/4.25 (the same as the report's)
        thesis_figures={name: (eval_dir / f"{name}.png").read_bytes()
                        for name, *_ in THESIS_RATE_FIGURES
                        if (eval_dir / f"{name}.png").is_file()},
        front=_csv(eval_dir / "front.csv"),
        stats={n: t for n in ("expert", "model_check")
               if (t := _csv(eval_dir / f"{n}.csv")) is not None},
        tolerances=tolerances_of(config.get("evaluate")), basis_dir=str(basis_dir))


# ---------------------------------------------------------------------------------------------
# The sentences


def _composite_names(policies) -> list[str]:
    return [p for p in dict.fromkeys(policies) if role_of(p) is Role.COMPOSITE]


def _not_primitives(policies) -> list[str]:
    """The composites and the oracle: every column that is not a basis primitive."""
    return [p for p in dict.fromkeys(policies) if not is_primitive(p)]


_LABELS = {"composite": "The composite (the thesis's per-state mixture)",
           "composite-purified": "The purified composite (each region's largest-weight "
                                 "primitive; beyond the thesis)",
           "composite-assigned": "The assigned composite (exact search, one primitive per "
                                 "region; beyond the thesis)",
           "composite-assigned-rows": "The per-row assigned composite (exact search, one "
                                      "primitive per row; beyond the thesis)",
           "composite-gpi": "The GPI composite (generalised policy improvement over the "
                            "primitives and the region composites; beyond the thesis)",
           "composite-gated": "The gated composite (one primitive per state by restricted "
                              "policy iteration; beyond the thesis)"}


def statements(metrics: pd.DataFrame, worst: pd.DataFrame | None,
               gaps: pd.DataFrame | None = None,
               comparisons: pd.DataFrame | None = None) -> list[str]:
    """Computed sentences: where lanegame agrees with the thesis and where it differs (the
    thesis named only where it has a number: a road of the user's own has none). With
    ``comparisons`` (``comparisons.csv``) "at least every primitive's" is the paired verdict
    against the best primitive (not ``worse``; docs/model.md section 9)."""
    out = _target_statements(metrics, "composite", "The composite", gaps, comparisons)
    for name in _composite_names(metrics.policy):
        if name == "composite":
            continue
        pt = targets(metrics, name, gaps, comparisons)
        tab = pt["table"]
        lost = tab[tab.reward_ok == False].road  # noqa: E712 (None: undecided, not lost)
        line = (f"{_LABELS.get(name, name)} has reward per step at least every primitive's on "
                f"{pt['reward_ok']} of {pt['decided']} roads and the lowest off-paved rate on "
                f"{pt['off_paved_best']}"
                + ("" if lost.empty else f" (reward not on {', '.join(lost)})"))
        if "gap_closed" in tab:
            line += (f"; it closes {tab.gap_closed.mean():.1%} of the random-to-optimal gap "
                     f"on average (least {tab.gap_closed.min():.1%}, on "
                     f"{tab.road[tab.gap_closed.idxmin()]})")
        # beside the score, its collisions (docs/model.md section 5.6)
        rows = metrics[metrics.policy == name]
        col = ("exact_collision_rate" if "exact_collision_rate" in rows
               and rows["exact_collision_rate"].notna().all() else "collision_rate")
        if len(rows):
            c = float(rows[col].mean())
            line += f", colliding {small_rate(c)} per step ({collisions_in_words(c)})"
        out.append(line + ".")
    coll = metrics.pivot_table(index="road", columns="policy", values="collision_rate")
    parts = [f"{n} {small_rate(coll[n].mean())}" for n in _not_primitives(metrics.policy)]
    prim = coll.drop(columns=_not_primitives(coll.columns)).mean().mean()
    out.append(f"Mean collision rate per step: {', '.join(parts)}, primitives {small_rate(prim)}. "
               f"The state-level composites and the optimum price a collision by the "
               f"collision weight, so that none is traded for terrain; the region composites "
               f"keep the thesis's reward (docs/model.md section 4.9).")
    return out + _other_statements(metrics, worst)


def _target_statements(metrics: pd.DataFrame, name: str, label: str,
                       gaps: pd.DataFrame | None = None,
                       comparisons: pd.DataFrame | None = None) -> list[str]:
    t = targets(metrics, name, gaps, comparisons)
    tab = t["table"]
    lost = tab[tab.reward_ok == False].road  # noqa: E712 (None: undecided, not lost)
    how = ("the best primitive's (not worse by the paired 95% interval of the difference)"
           if comparisons is not None else "every primitive's (within its 95% interval)")
    thesis = (f"; the thesis: {t['thesis_off_paved_best']} of {t['thesis_roads']} (Table C.1)"
              if t["thesis_roads"] else "")
    out = [f"{label}'s reward per step is at least {how} on "
           f"{t['reward_ok']} of {t['decided']} roads"
           + ("." if lost.empty else f"; not on {', '.join(lost)}."),
           (f"The composite has the best (lowest) off-paved rate on {t['off_paved_best']} of "
            f"{t['roads']} roads{thesis}.")]
    ref = reference_tables()["off_paved_rate"]
    for road in ("road10", "road11"):
        row = tab[tab.road == road]
        if len(row) and road in ref.columns:
            ok = bool(row.off_paved_best.iloc[0])
            out.append(f"On {road} {label.lower()}'s off-paved rate is "
                       f"{'below' if ok else 'not below'} every primitive's "
                       f"(the thesis: below on {road}).")
    return out


def _other_statements(metrics: pd.DataFrame, worst: pd.DataFrame | None) -> list[str]:
    out = []
    ref = thesis_tables(metrics)["c1"]
    agree = compared = 0
    for road in dict.fromkeys(metrics.road):
        ours = metrics[(metrics.road == road)].set_index("policy").off_paved_rate
        theirs = ref[f"{road} thesis"].dropna()
        if len(theirs):
            compared += 1
            agree += int(ours.drop(_not_primitives(ours.index)).idxmin() == theirs.drop(
                "composite", errors="ignore").idxmin())
    if compared:
        out.append(f"The best primitive by off-paved rate is the same as the thesis's on "
                   f"{agree} of {compared} roads.")
    coll = metrics.pivot_table(index="road", columns="policy", values="collision_rate")
    prim = coll.drop(columns=_not_primitives(coll.columns))
    between = int(((coll.composite >= prim.min(axis=1)) &
                   (coll.composite <= prim.max(axis=1))).sum())
    out.append(f"The composite's collision rate lies within the primitives' range on {between} "
               f"of {len(coll)} roads"
               + (" (the thesis: between its 'broad' and 'narrow' bands on every road)."
                  if compared else "."))
    better, n = _worst_count(worst)
    if n:
        out.append(f"Against nature's 12 traffic processes, the composite's worst-case reward "
                   f"per step is at least every primitive's worst case on {better} of {n} roads.")
    return out


def _worst_count(worst: pd.DataFrame | None) -> tuple[int, int]:
    """(roads where the composite's worst case over nature is at least every primitive's,
    roads with a composite row) of the worst-case table."""
    better = n = 0
    for _road, g in ([] if worst is None else worst.groupby("road")):
        g = g.set_index("policy")
        if "composite" in g.index:
            n += 1
            better += int(g.at["composite", "reward_per_step"] >= g.drop(
                _not_primitives(g.index)).reward_per_step.max() - 1e-9)
    return better, n


def settings_lines(basis_config: Mapping, composition_config: Mapping,
                   metrics: pd.DataFrame) -> list[str]:
    """The settings of the basis, the compositions and the drives (the report states which
    settings produced its numbers)."""
    out = []
    c = basis_config
    if c:
        out.append(f"Phase 1 (lanegame basis): learners {', '.join(c.get('learners', []))}, "
                   f"{c.get('solver')} best responses, T = {c.get('iterations')}, "
                   f"{c.get('step_size')} step, {c.get('demos')} demonstrations of "
                   f"{c.get('demo_steps')} steps, seed {c.get('seed')}.")
    c = composition_config
    if c:
        out.append(f"Phase 2 (lanegame compose): T = {c.get('iterations')} Hedge iterations, "
                   f"{c.get('step_size')} step, {c.get('values')} values, {c.get('nature')} "
                   f"nature, {c.get('solver')} solver, region values refreshed every "
                   f"{c.get('refresh_every')} iterations; exact assignment search per region"
                   + (" and per row" if c.get("assign_rows") else "") + "; "
                   + _collision_setting(c) + ".")
    if len(metrics):
        out.append(f"Evaluation: {int(metrics.steps.iloc[0])} steps x "
                   f"{int(metrics.replicates.iloc[0])} drives per policy on "
                   f"{metrics.backend.iloc[0]}; 'optimal' is the oracle (the optimal policy "
                   f"of each road's own reward, collision-aware as the state-level "
                   f"composites, on the exact model), not a learner.")
    return out


def _collision_setting(c: Mapping) -> str:
    """How the state-level composites and the oracle price a collision (docs/model.md section
    4.9), from a composition's settings."""
    w, budget = c.get("collision_weight"), c.get("collision_budget")
    if w is None:
        return "the collision weight not recorded"
    return (f"the state-level composites and the oracle price a collision at weight {w:g}"
            + (f", doubled while a policy collides more than {budget:g} per step"
               if budget is not None else " (no collision budget)"))


# ---------------------------------------------------------------------------------------------
# The verdict


def _primitive_pairs(metrics: pd.DataFrame, metric: str) -> pd.DataFrame:
    """(road, primitive) rows with our rate and the thesis's (Appendix C), where it has one."""
    ref = reference_tables()[metric]
    rows = [{"road": r.road, "policy": r.policy, "ours": getattr(r, metric),
             "thesis": float(ref[r.road].at[r.policy])}
            for r in metrics.itertuples(index=False)
            if is_primitive(str(r.policy)) and r.policy in ref.index and r.road in ref.columns
            and not math.isnan(float(ref[r.road].at[r.policy]))]
    return pd.DataFrame(rows, columns=["road", "policy", "ours", "thesis"])


def _off_paved_line(metrics: pd.DataFrame) -> str | None:
    p = _primitive_pairs(metrics, "off_paved_rate")
    if len(p) < 2:
        return None
    r = float(p.ours.corr(p.thesis))
    mad = float((p.ours - p.thesis).abs().mean())
    ours_c = metrics[metrics.policy == "composite"].set_index("road").off_paved_rate
    ref = reference_tables()["off_paved_rate"]
    roads = [x for x in ours_c.index if x in ref.columns]
    lower = sum(float(ours_c[x]) < float(ref[x].at["composite"]) for x in roads)
    return (f"Table C.1 (off-paved) {'agrees' if r >= 0.7 else 'differs'}: our primitives are "
            f"{mad:.3f} from the thesis's on average (r {r:.2f}, {len(p)} cells); our "
            f"composite is below the thesis's on {lower} of {len(roads)} roads.")


def _collision_line(metrics: pd.DataFrame, basis_config: Mapping) -> str | None:
    p = _primitive_pairs(metrics, "collision_rate")
    if len(p) < 2:
        return None
    ours, theirs = float(p.ours.mean()), float(p.thesis.mean())
    per = p.groupby("policy").ours.max()
    never = int((per == 0).sum())
    rates = f"{ours:.4f} vs {theirs:.4f} per step"
    if ours > 0 and 0.5 <= theirs / ours <= 2:
        return (f"Table C.2 (collisions) agrees within a factor of "
                f"{max(theirs / ours, ours / theirs):.1f}: our primitives {rates}.")
    if ours < theirs:
        why = (": exact best responses keep their lanes"
               if basis_config.get("solver") == "exact" else "")
        times = f"{theirs / ours:.0f}x" if ours > 0 else "far"
        return (f"Table C.2 (collisions) differs: ours {times} fewer (primitives {rates}; "
                f"{never} of {len(per)} never collide){why}.")
    return (f"Table C.2 (collisions) differs: our primitives collide "
            f"{ours / max(theirs, 1e-12):.1f}x more ({rates}).")


def _composites_line(data: ReproductionData) -> str | None:
    names = _composite_names(data.metrics.policy)

    def short(n: str) -> str:
        return "mixture" if n == "composite" else n.removeprefix("composite-")

    if data.gaps is not None and len(data.gaps):
        gaps = data.gaps[data.gaps.policy.isin(names)]
        mean = gaps.groupby("policy", sort=False).gap_closed.mean().sort_values(
            ascending=False)
        # every score beside its collision rate (docs/model.md section 5.6)
        coll = (gaps.groupby("policy", sort=False).collision_rate.mean().to_dict()
                if "collision_rate" in gaps else {})
        line = ("Random-to-optimal gap closed" + (" (mean over roads)" if gaps.road.nunique() > 1
                                                 else "") + ": "
                + ", ".join(f"{short(str(n))} {v:.1%}"
                            + (f" ({small_rate(coll[n])} collisions/step)" if n in coll
                               else "")
                            for n, v in mean.items()))
        if gaps.road.nunique() > 1 and len(gaps):
            # pandas-stubs types idxmin as Hashable, which its .loc does not accept
            worst = gaps.loc[gaps.gap_closed.idxmin()]  # type: ignore[call-overload]
            line += f"; least {worst.gap_closed:.1%} ({short(worst.policy)}, {worst.road})"
        return line + "."
    if not names:
        return None
    parts = [f"{short(n)} {targets(data.metrics, n)['mean_margin']:+.4f}" for n in names]
    return "Composites, mean reward margin over the best primitive: " + ", ".join(parts) + "."


def _worst_line(worst: pd.DataFrame | None) -> str | None:
    better, n = _worst_count(worst)
    return (f"Against nature's 12 traffic processes the composite's worst case is at least "
            f"every primitive's on {better} of {n} roads.") if n else None


def verdict_lines(data: ReproductionData) -> list[str]:
    """At most five computed lines: did the thesis reproduce (the composite's targets), how
    Tables C.1 and C.2 compare with ours and why they differ, how the composites do and their
    worst case over nature's traffic processes."""
    m = data.metrics
    t = targets(m, "composite", data.gaps, data.comparisons)
    reward = t["decided"] > 0 and t["reward_ok"] == t["decided"]
    if t["thesis_roads"]:
        off = t["off_paved_best"] >= t["thesis_off_paved_best"]
        word = ("Reproduced" if reward and off else
                "Partly reproduced" if reward or off else "Not reproduced")
        thesis = f" (thesis: {t['thesis_off_paved_best']} of {t['thesis_roads']})"
    else:
        word, thesis = "No thesis numbers for these roads", ""
    how = "not worse than" if data.comparisons is not None else "at least"
    # the demonstrator first: as good as it in both criteria, and the collisions in words
    # (docs/model.md section 5.6)
    lines = yardstick_lines(m, data.tolerances)
    lines.append(f"{word}: the composite's reward is {how} the best primitive's on "
                 f"{t['reward_ok']} of {t['decided']} roads; its off-paved rate is the lowest "
                 f"on {t['off_paved_best']} of {t['roads']}{thesis}.")
    for line in (_composites_line(data), _off_paved_line(m),
                 _collision_line(m, data.basis_config), _worst_line(data.worst)):
        if line:
            lines.append(line)
    return lines[:5]


# ---------------------------------------------------------------------------------------------
# The report


def _figures_section(m: pd.DataFrame, drawn: Mapping[str, bytes]) -> Section:
    figures = []
    for name, metric, title, ylabel in THESIS_RATE_FIGURES:
        png = drawn.get(name) or thesis_rate_figure(m, metric, title, ylabel)
        figures.append((name, png,
                        f"{title}: every policy per road, roads by length; the thesis's "
                        f"composite and primitive average in grey (Appendix C)."))
    return Section("Thesis Figures 4.24 and 4.25", [], figures=figures)


def _tables_section(m: pd.DataFrame) -> Section:
    tabs = thesis_tables(m)
    ref = reference_tables()
    pairs = {}
    for metric, key in (("off_paved_rate", "c1"), ("collision_rate", "c2")):
        t = tabs[key]
        rows = [{"road": c, "policy": p, "thesis": t.at[p, f"{c} thesis"], "ours": t.at[p, c]}
                for c in t.columns if not c.endswith(" thesis") for p in t.index
                if p in ref[metric].index and not math.isnan(t[f"{c} thesis"].at[p])]
        if rows:
            pairs[metric] = pd.DataFrame(rows)
    figures = [("thesis-vs-ours", thesis_figure(pairs),
                "Each (road, policy) of Appendix C: the thesis's rate (x) against ours (y); "
                "on the line they agree.")] if pairs else []
    return Section("Tables C.1 and C.2: lanegame beside the thesis",
                   ["Columns: each road's rate ours, then the thesis's (Appendix C, 4,500 steps "
                    "per policy); blank where the thesis has no such policy."],
                   [("Table C.1: off-paved rate", tabs["c1"].reset_index()),
                    ("Table C.2: collision rate", tabs["c2"].reset_index())], figures)


def _experiment_sections(exps: tuple[ExperimentData, ...]) -> list[Section]:
    if not exps:
        return []
    rows = []
    for e in exps:
        top = "; ".join(f"region {r[-1]}: {max(w, key=w.__getitem__)} ({max(w.values()):.2f})"
                        for r, w in e.final_weights.items())
        gap = float((e.games.lp_value - e.games.mw_check).abs().max())
        rows.append({"experiment": e.id, "thesis figure": e.figure,
                     "description": e.description, "dominant primitive per region": top,
                     "max |LP - MW| on the final games": gap})
    figures = [(f"experiment_{e.id}", e.png, f"Experiment {e.id}"
                + (f" (thesis Figure {e.figure})" if e.figure else "")
                + (f": {e.description}" if e.description else "")) for e in exps if e.png]
    return [Section("Section 4.4 experiments",
                    ["Each experiment's final weights (the dominant primitive of each region) "
                     "and how far the multiplicative-weights value is from the linear "
                     "programme's on its final games."], [("experiments", pd.DataFrame(rows))]),
            Section("Section 4.4 experiments: figures", [], figures=figures)]


def _detail_sections(data: ReproductionData) -> list[Section]:
    out = []
    if data.gaps is not None and len(data.gaps):
        gt = data.gaps.pivot_table(index="road", columns="policy", values="gap_closed",
                                   sort=False).reset_index()
        gt.columns.name = None
        out.append(Section("Share of the random-to-optimal gap closed",
                           ["Exact long-run reward; optimal = 100%, random = 0%."],
                           [("gap closed per road and policy", gt,
                             {c: "share" for c in gt.columns if c != "road"})]))
    if data.search is not None and len(data.search):
        out.append(Section("Exact assignment search: cost per road", [],
                           [("assignment search", data.search)]))
    if data.worst is not None and len(data.worst):
        out.append(Section("Worst case over nature's 12 traffic processes",
                           ["Exact long-run rates of each policy under each of nature's "
                            "processes."], [("worst case per road, policy and process",
                                             data.worst)]))
    out.append(Section("Evaluation metrics (all policies)",
                       [f"{len(data.metrics)} rows: per road and policy the rates per step "
                        f"with their 95% half-widths, and the exact long-run rates."],
                       [("metrics", data.metrics)]))
    if data.times:
        out.append(Section("Timings", [], [("seconds per step of the run", pd.DataFrame(
            [{"step": k, "seconds": v} for k, v in data.times.items()]))]))
    return out


def reproduction_report(data: ReproductionData) -> Report:
    """The reproduction report: the verdict, thesis Figures 4.24/4.25, the statements and
    settings, Tables C.1/C.2 with their figure, the section 4.4 experiments, then the detailed
    tables (long ones folded)."""
    m = data.metrics
    if m.empty:
        raise UserError("evaluation/metrics.csv: no rows")
    sections = [Section("Verdict", [], verdict=verdict_lines(data))]
    yard = yardstick_section(m, dict(data.stats), data.gaps, data.front, data.tolerances,
                             data.basis_dir)
    if yard is not None:
        sections.append(yard)
    sections += [_figures_section(m, data.thesis_figures),
                Section(STATEMENTS,
                        statements(m, data.worst, data.gaps, data.comparisons), bullets=True),
                Section("Settings behind these numbers",
                        settings_lines(data.basis_config, data.composition_config, m)
                        + [f"Basis: {data.basis}. Outputs: experiments/, evaluation/."],
                        bullets=True),
                _tables_section(m)]
    sections += _experiment_sections(data.experiments)
    sections += _detail_sections(data)
    return Report("lanegame reproduction of the thesis's Chapter 4", sections)
