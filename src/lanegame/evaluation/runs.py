"""Run directories of ``lanegame compose``, ``evaluate`` and ``reproduce``: the one writer of
the pipeline's Phase 2 results (:mod:`lanegame.pipeline.results`) and their loaders.

The pipeline computes and writes nothing; this module writes what it computed, file by file as
the commands' ``--help`` lists (:func:`write_composition`, :func:`write_evaluation`,
:func:`write_reproduction`), and reads a run directory back into the same result types
(:func:`load_composition`, :func:`load_evaluation`, :func:`load_reproduction`): enough for the
reports, for ``lanegame report``, and for the reuse of a composition already in an output
directory (:func:`reusable_composition`: composed from the same basis files, SHA-256, with the
same settings). Beside them: the thesis's Tables C.1/C.2 beside ours and the targets
(:func:`lanegame.evaluation.thesis_targets.thesis_tables` and ``targets``, re-exported), the
statistics tables (:func:`write_stat_tables`) and
the reproduction's report (:func:`build_report` and its statements, built from the written
files only).

The module is above 500 lines because it holds every writer and loader of the three
commands together with the reproduction's report, which reads exactly the files written here;
split, each half would need the other's file names.
"""

from __future__ import annotations

import base64
import html
import io
import json
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import UserError
from ..grid.space import Policy
from ..learning.composition import CompositionConfig
from ..pipeline.compose import EXPERIMENTS, load_basis
from ..pipeline.evaluate import (
    COMPOSITE_FILES,
    GAP_COLUMNS,
    REPLICATE_COLUMNS,
    EvaluateConfig,
    composite_names,
    is_primitive,
)
from ..pipeline.reproduce import ReproduceConfig
from ..pipeline.results import (
    COMPOSITION_FILES,
    EvaluationResult,
    ReproductionResult,
    RoadComposition,
)
from ..runio import atomic_write_bytes, atomic_write_text, prepare_output_dir, write_manifest
from ..scenarios import load_road
from .tables import html_table, md_table
from .thesis_targets import targets, thesis_tables

__all__ = ["build_report", "load_composition", "load_evaluation", "load_reproduction",
           "render_composites", "reproduction_statements", "reusable_composition",
           "run_basis_step", "statements", "targets", "thesis_tables", "write_composites",
           "write_composition", "write_evaluation", "write_reproduction", "write_stat_tables",
           "write_table"]


def _csv(out: Path, name: str, table: pd.DataFrame) -> None:
    atomic_write_text(out / name, table.to_csv(index=False))


def _npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _read_csv(path: Path) -> pd.DataFrame | None:
    return pd.read_csv(path) if path.is_file() else None


def _manifest(d: Path) -> dict:
    path = d / "manifest.json"
    try:
        return json.loads(path.read_text())
    except OSError:
        raise UserError(f"{path}: manifest: missing (not a finished lanegame run)") from None
    except ValueError as exc:
        raise UserError(f"{path}: manifest: not JSON ({exc})") from None


def _config(cls, data: dict | None, **nested):
    """A frozen config of ``cls`` from its manifest dict (unknown keys ignored, nested configs
    built by ``nested[name]``; lists back to tuples where the default is a tuple)."""
    if not data:
        return cls()
    fields = cls.__dataclass_fields__
    kw = {}
    for k, v in data.items():
        if k not in fields:
            continue
        if k in nested:
            v = nested[k](v)
        elif isinstance(v, list):
            v = tuple(v)
        kw[k] = v
    return cls(**kw)


# ---------------------------------------------------------------------------------------------
# lanegame compose


def write_composition(rc: RoadComposition, out: Path, figures: bool = True) -> Path:
    """Every output of ``lanegame compose`` (:mod:`lanegame.pipeline.compose`) for ``rc`` into
    the directory ``out`` (made if missing): the tables, the composites, ``gate.npz``, the
    figure (``figures``) and ``manifest.json``. Returns ``out``."""
    from .figures import composition_figure

    out = prepare_output_dir(out, "--out")
    _csv(out, "weights.csv", rc.weights)
    _csv(out, "game_values.csv", rc.game_values)
    _csv(out, "games.csv", rc.games)
    for name, pol in rc.composites.items():
        pol.save(out / COMPOSITION_FILES[name])
    _csv(out, "assignment.csv", rc.assignment)
    _csv(out, "gate.csv", rc.gate)
    atomic_write_bytes(out / "gate.npz", _npz(**rc.gate_arrays))
    if rc.nature is not None and rc.worst_case is not None:
        _csv(out, "nature.csv", rc.nature)
        _csv(out, "worst_case.csv", rc.worst_case)
    if figures and rc.result is not None:
        cfg = rc.config
        atomic_write_bytes(out / "figure.png", composition_figure(
            rc.road, rc.result, rc.usage, rc.collisions,
            rc.label or f"{rc.road.name}: basis {', '.join(rc.names)} ({cfg.values} values, "
            f"{cfg.nature} nature, {cfg.solver})", rc.gate_arrays["gated_occupancy"]))
    write_manifest(out, "compose", {"composition": asdict(rc.config), "road": rc.road.name,
                                    "basis_dir": rc.basis_dir, "use": list(rc.names),
                                    "values_from": rc.values_from}, rc.config.seed,
                   rc.started, {"seconds": rc.seconds, **rc.summary()})
    return out


def load_composition(d: Path) -> RoadComposition:
    """A ``lanegame compose`` run directory read back: the tables, the composites, the gate
    arrays and the manifest's costs (``result`` is None: the learning step's arrays are in
    the tables; ``usage`` and ``collisions`` are empty, (0, L) and (0,))."""
    d = Path(d)
    man = _manifest(d)
    c = man.get("config", {})
    cfg = _config(CompositionConfig, c.get("composition"))
    road = load_road(c.get("road", d.name))
    composites = {}
    for name, fname in COMPOSITION_FILES.items():
        if (d / fname).is_file():
            try:
                composites[name] = Policy.load(d / fname)
            except ValueError as exc:
                raise UserError(f"{d / fname}: composite: {exc}") from None
    with np.load(d / "gate.npz", allow_pickle=False) as z:
        gate_arrays = {k: z[k] for k in z.files}
    def table(name: str) -> pd.DataFrame:
        return pd.read_csv(d / f"{name}.csv")

    return RoadComposition(
        road=road, config=cfg, basis_dir=str(c.get("basis_dir", "")),
        names=tuple(man.get("basis", c.get("use", []))), basis_hash=man.get("basis_hash", ""),
        values_from=c.get("values_from", "grid"), label=None, result=None,
        composites=composites, weights=table("weights"), game_values=table("game_values"),
        games=table("games"), assignment=table("assignment"), gate=table("gate"),
        gate_arrays=gate_arrays, nature=_read_csv(d / "nature.csv"),
        worst_case=_read_csv(d / "worst_case.csv"), usage=np.zeros((0, road.lanes)),
        collisions=np.zeros(0), search=man.get("assignment_search", {}),
        state_cost=man.get("state_composition", {}),
        composition_seconds=float(man.get("composition_seconds", 0.0)),
        solver_stats=man.get("solver_stats", {}), seconds=float(man.get("seconds", 0.0)))


# ---------------------------------------------------------------------------------------------
# The composites' reuse cache: DIR/composites/<road><suffix>.npz


def _cache_paths(out: Path, road: str, cfg: EvaluateConfig) -> dict[str, Path]:
    return {n: out / "composites" / f"{road}{COMPOSITE_FILES[n][1]}.npz"
            for n in composite_names(cfg)}


def write_composites(out: Path, road: str, composites: dict[str, Policy],
                     cfg: EvaluateConfig) -> None:
    """``out/composites/<road>.npz``, ``<road>_purified.npz``, ... (the composites of
    :func:`lanegame.pipeline.evaluate.composite_names`): what :func:`reusable_composition`
    reads back."""
    for n, path in _cache_paths(out, road, cfg).items():
        composites[n].save(path)


def _load_matching(path: Path, digest: str, want: dict, rows: int) -> Policy | None:
    try:
        pol = Policy.load(path)
    except (OSError, ValueError, KeyError):
        return None
    ok = (pol.meta.get("basis_hash") == digest and pol.meta.get("config") == want
          and pol.table.shape[2] == rows)
    return pol if ok else None


def reusable_composition(out: Path, road, basis_dir, cfg: EvaluateConfig
                         ) -> RoadComposition | None:
    """The composition of ``road`` already in ``out`` (``out/composites/<road>*.npz`` and
    ``out/compositions/<road>/``) when its composites were composed from the same basis files
    (SHA-256) with the same settings, with those composites; else None (compose again)."""
    out = Path(out)
    digest = load_basis(basis_dir)[2]
    want = json.loads(json.dumps(asdict(cfg.composition)))
    paths = _cache_paths(out, road.name, cfg)
    comp_dir = out / "compositions" / road.name
    if not (all(p.exists() for p in paths.values()) and (comp_dir / "manifest.json").is_file()):
        return None
    found: dict[str, Policy] = {}
    for n, p in paths.items():
        pol = _load_matching(p, digest, want, road.rows)
        if pol is None:
            return None
        found[n] = pol
    try:
        rc = load_composition(comp_dir)
    except (UserError, OSError, ValueError, KeyError):
        return None
    return replace(rc, composites={**rc.composites, **found})


# ---------------------------------------------------------------------------------------------
# lanegame evaluate


def write_table(out: Path, name: str, table: pd.DataFrame, parquet: bool = False) -> None:
    """``out/<name>.csv`` (and ``.parquet``), atomically."""
    atomic_write_text(out / f"{name}.csv", table.to_csv(index=False))
    if parquet:
        buf = io.BytesIO()
        table.to_parquet(buf, index=False)
        atomic_write_bytes(out / f"{name}.parquet", buf.getvalue())


def write_stat_tables(out: Path, replicates: pd.DataFrame, metrics: pd.DataFrame,
                      gaps: pd.DataFrame | None = None, margin: float = 0.01,
                      margins: dict | None = None) -> dict[str, pd.DataFrame]:
    """replicates.csv/.parquet and the tables computed from them
    (:func:`lanegame.evaluation.compare.stat_tables`): comparisons.csv (paired verdicts),
    aggregates.csv (across roads, stratified bootstrap) and, when the run holds a simulator
    and the grid calibrated on it, agreement.csv (TOST against the grid's exact expectation).
    Returns the tables."""
    from .compare import stat_tables

    write_table(out, "replicates", replicates, parquet=True)
    tabs = stat_tables(replicates, metrics, gaps, margin, margins)
    for name, table in tabs.items():
        if name != "agreement" or len(table):
            write_table(out, name, table)
    return tabs


def write_evaluation(result: EvaluationResult, out: Path, manifest: bool = True
                     ) -> dict[str, pd.DataFrame]:
    """Every output of ``lanegame evaluate`` (:mod:`lanegame.pipeline.evaluate`) into the
    directory ``out``: each road's composition into ``compositions/<road>/``
    (:func:`write_composition`) and its composites into ``composites/``, metrics.csv/.parquet,
    replicates.csv/.parquet, comparisons.csv, aggregates.csv (:func:`write_stat_tables`),
    gaps.csv, assignment_search.csv, table_c1.csv, table_c2.csv, tables.md, the two figures
    and (``manifest``) manifest.json with the targets. Returns the statistics tables."""
    from .figures import performance_figure

    cfg, metrics = result.config, result.metrics
    out = prepare_output_dir(out, "--out")
    for road, rc in result.compositions.items():
        if road not in result.reused:
            write_composition(rc, out / "compositions" / road)
    for road, comps in result.composites.items():
        if road not in result.reused:  # a reused composition's files are in place
            write_composites(out, road, comps, cfg)
    atomic_write_text(out / "metrics.csv", metrics.to_csv(index=False))
    tabs = write_stat_tables(out, result.replicates, metrics, result.gaps, cfg.margin)
    atomic_write_text(out / "gaps.csv", result.gaps.to_csv(index=False))
    if len(result.search):
        atomic_write_text(out / "assignment_search.csv", result.search.to_csv(index=False))
    buf = io.BytesIO()
    metrics.to_parquet(buf, index=False)
    atomic_write_bytes(out / "metrics.parquet", buf.getvalue())
    thesis = thesis_tables(metrics)
    for key, t in thesis.items():
        atomic_write_text(out / f"table_{key}.csv", t.to_csv())
    md = ["# Thesis Tables C.1 and C.2 beside lanegame", "",
          ("Table C.1: off-paved steps per step (lower is better); `<road>` ours, "
           "`<road> thesis` the thesis's Appendix C."), "", md_table(thesis["c1"], index=True),
          "", "Table C.2: collisions per step (lower is better).", "",
          md_table(thesis["c2"], index=True), ""]
    atomic_write_text(out / "tables.md", "\n".join(md))
    atomic_write_bytes(out / "figure_4_24.png", performance_figure(
        metrics, "off_paved_rate", "Performance: off-paved rate (thesis Figure 4.24)",
        "off-paved steps per step"))
    atomic_write_bytes(out / "figure_4_25.png", performance_figure(
        metrics, "collision_rate", "Performance: collisions (thesis Figure 4.25)",
        "collisions per step"))
    if manifest:
        tg = targets(metrics, gaps=result.gaps, comparisons=tabs["comparisons"])
        write_manifest(out, "evaluate", cfg, cfg.seed, result.started,
                       {"roads": list(result.roads), "basis_dir": result.basis_dir,
                        "basis_hash": result.basis_hash,
                        "targets": {k: v for k, v in tg.items() if k != "table"}})
    return tabs


def _evaluate_config(data: dict | None) -> EvaluateConfig:
    return _config(EvaluateConfig, data,
                   composition=lambda v: _config(CompositionConfig, v))


def _exact_from_gaps(gaps: pd.DataFrame | None) -> dict[str, dict[str, float]]:
    """road -> policy (and ``random``) -> exact long-run reward per step, from gaps.csv."""
    exact: dict[str, dict[str, float]] = {}
    if gaps is None:
        return exact
    for road, g in gaps.groupby("road", sort=False):
        ex = dict(zip(g.policy, g.exact_reward_per_step.astype(float), strict=True))
        ex["random"] = float(g.random_reward_per_step.iloc[0])
        exact[str(road)] = ex
    return exact


def load_evaluation(d: Path, config: EvaluateConfig | None = None) -> EvaluationResult:
    """A ``lanegame evaluate`` run directory (or a reproduction's ``evaluation/``) read back:
    the tables, the composites of ``composites/`` and the compositions of
    ``compositions/<road>/`` (:func:`load_composition`). ``config``: the settings when the
    directory has no manifest of its own (a reproduction's evaluation)."""
    d = Path(d)
    man = _manifest(d) if (d / "manifest.json").is_file() else {}
    cfg = config or _evaluate_config(man.get("config"))
    if not (d / "metrics.csv").is_file():
        raise UserError(f"{d}: metrics.csv: missing (not a lanegame evaluate run)")
    metrics = pd.read_csv(d / "metrics.csv")
    roads = tuple(str(r) for r in man.get("roads", list(dict.fromkeys(metrics.road))))
    reps = _read_csv(d / "replicates.csv")
    gaps = _read_csv(d / "gaps.csv")
    search = _read_csv(d / "assignment_search.csv")
    compositions = {r: load_composition(d / "compositions" / r) for r in roads
                    if (d / "compositions" / r / "manifest.json").is_file()}
    composites = {}
    for r in roads:
        paths = _cache_paths(d, r, cfg)
        if all(p.is_file() for p in paths.values()):
            composites[r] = {n: Policy.load(p) for n, p in paths.items()}
    return EvaluationResult(
        config=cfg, roads=roads, basis_dir=str(man.get("basis_dir", "")),
        basis_hash=str(man.get("basis_hash", "")), metrics=metrics,
        replicates=reps if reps is not None else pd.DataFrame(columns=list(REPLICATE_COLUMNS)),
        gaps=gaps if gaps is not None else pd.DataFrame(columns=list(GAP_COLUMNS)),
        search=search if search is not None else pd.DataFrame(), exact=_exact_from_gaps(gaps),
        composites=composites, compositions=compositions, seed=int(man.get("seed", cfg.seed)))


def render_composites(result: EvaluationResult, render_dir: Path, steps: int = 60) -> None:
    """Save a few PNG frames of each road's composite driving ``steps`` steps in highway-env,
    into ``render_dir/<road>/``."""
    from ..adapters.highway import render_drive
    from ..pipeline.evaluate import _calibrated_road

    cfg = result.config
    for road_name in result.roads:
        road = load_road(road_name) if road_name not in result.compositions else \
            result.compositions[road_name].road
        policy = result.composites[road_name]["composite"]
        target = prepare_output_dir(render_dir / road.name, "--render")
        paths = render_drive(_calibrated_road(road, cfg.calibrated), policy,
                             min(steps, cfg.steps), cfg.seed, target)
        print(f"rendered {len(paths)} frames of {road.name} into {render_dir.name}/{road.name}")


# ---------------------------------------------------------------------------------------------
# lanegame reproduce


def run_basis_step(out: Path, cfg: ReproduceConfig, workers: int) -> Path:
    """Phase 1 on the thesis suite's basis roads (R1..R8) into ``out/basis``, a run directory
    as ``lanegame basis R1..R8 --out DIR/basis`` writes it (step 1 of
    :mod:`lanegame.pipeline.reproduce`). Returns that directory."""
    from ..grid.size import check_size
    from ..pipeline.basis import basis_roads
    from ..runio import run_directory
    from ..scenarios import load_suite
    from .basis_runs import learn_and_write

    started = time.time()
    roads = basis_roads(list(load_suite("thesis").basis))
    for road in roads:  # the size guard, before any model is built
        check_size(road)
    bcfg = replace(cfg.basis, workers=workers)
    with run_directory(out / "basis", "basis") as rd:
        learn_and_write(roads, bcfg, rd.staging, started)
    return rd.path


def _worst_of(evaluation: EvaluationResult) -> pd.DataFrame | None:
    """Every road's worst case over nature (worst_case.csv with the road in front), in the
    order of the metrics: the table the report's statements read."""
    rows = []
    for road in dict.fromkeys(evaluation.metrics.road):
        rc = evaluation.compositions.get(str(road))
        if rc is not None and rc.worst_case is not None:
            w = rc.worst_case.copy()
            w.insert(0, "road", road)
            rows.append(w)
    return pd.concat(rows, ignore_index=True) if rows else None


def reproduction_statements(result: ReproductionResult,
                            comparisons: pd.DataFrame | None) -> list[str]:
    """The report's statements (:func:`statements`) of ``result``: the metrics, the worst
    cases over nature, the gaps and the paired ``comparisons`` (comparisons.csv)."""
    ev = result.evaluation
    return statements(ev.metrics, _worst_of(ev), ev.gaps if len(ev.gaps) else None,
                      comparisons)


def write_reproduction(result: ReproductionResult, out: Path) -> dict[str, pd.DataFrame]:
    """Everything ``lanegame reproduce`` writes beside its basis into ``out``: each
    experiment into ``experiments/<id>/`` (:func:`write_composition`), the evaluation into
    ``evaluation/`` (:func:`write_evaluation`, no manifest of its own), then the report from
    those files (:func:`build_report`) and ``manifest.json``. Returns the evaluation's
    statistics tables; ``result.times`` gains ``report`` and ``total``."""
    out = Path(out)
    for e in result.experiments:
        write_composition(result.compositions[e.id], out / "experiments" / e.id)
    tabs = write_evaluation(result.evaluation, out / "evaluation", manifest=False)
    times = result.times
    t3 = time.time()
    build_report(out, result.basis_dir, list(result.experiments), times)
    times["report"] = time.time() - t3
    times["total"] = time.time() - result.started
    cfg = result.config
    write_manifest(out, "reproduce", asdict(cfg), cfg.evaluate.seed, result.started,
                   {"times": times, "basis_hash": result.basis_hash,
                    "basis_dir": str(result.basis_dir)})
    return tabs


def load_reproduction(d: Path) -> ReproductionResult:
    """A ``lanegame reproduce`` run directory read back (the experiments' compositions and
    the evaluation)."""
    from ..pipeline.basis import BasisConfig

    d = Path(d)
    man = _manifest(d)
    cfg = _config(ReproduceConfig, man.get("config"), evaluate=_evaluate_config,
                  basis=lambda v: _config(BasisConfig, v))
    exps = tuple(e for e in EXPERIMENTS if e.id in cfg.experiments
                 and (d / "experiments" / e.id).is_dir())
    basis_dir = Path(man.get("basis_dir", d / "basis"))
    names = load_basis(basis_dir)[0] if (basis_dir / "policies").is_dir() else []
    return ReproductionResult(
        config=cfg, basis_dir=basis_dir, names=tuple(names),
        basis_hash=str(man.get("basis_hash", "")), experiments=exps,
        compositions={e.id: load_composition(d / "experiments" / e.id) for e in exps},
        evaluation=load_evaluation(d / "evaluation", cfg.evaluate),
        times=dict(man.get("times", {})))


# ---------------------------------------------------------------------------------------------
# The report (only from the run's outputs)


def _composite_names(policies) -> list[str]:
    return [p for p in dict.fromkeys(policies) if str(p).startswith("composite")]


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
    """Computed sentences: where lanegame agrees with the thesis and where it differs. With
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
        out.append(line + ".")
    coll = metrics.pivot_table(index="road", columns="policy", values="collision_rate")
    parts = [f"{n} {coll[n].mean():.4f}" for n in _not_primitives(metrics.policy)]
    prim = coll.drop(columns=_not_primitives(coll.columns)).mean().mean()
    out.append(f"Mean collision rate per step: {', '.join(parts)}, primitives {prim:.4f}. "
               f"The optimum accepts collisions where the terrain pays for them; lower "
               f"collisions are not the goal in themselves.")
    return out + _other_statements(metrics, worst)


def _target_statements(metrics: pd.DataFrame, name: str, label: str,
                       gaps: pd.DataFrame | None = None,
                       comparisons: pd.DataFrame | None = None) -> list[str]:
    t = targets(metrics, name, gaps, comparisons)
    tab = t["table"]
    lost = tab[tab.reward_ok == False].road  # noqa: E712 (None: undecided, not lost)
    how = ("the best primitive's (not worse by the paired 95% interval of the difference)"
           if comparisons is not None else "every primitive's (within its 95% interval)")
    out = [f"{label}'s reward per step is at least {how} on "
           f"{t['reward_ok']} of {t['decided']} roads"
           + ("." if lost.empty else f"; not on {', '.join(lost)}."),
           (f"The composite has the best (lowest) off-paved rate on {t['off_paved_best']} of "
           f"{t['roads']} roads; the thesis: {t['thesis_off_paved_best']} of "
           f"{t['thesis_roads']} (Table C.1).")]
    for road in ("road10", "road11"):
        row = tab[tab.road == road]
        if len(row):
            ok = bool(row.off_paved_best.iloc[0])
            out.append(f"On {road} {label.lower()}'s off-paved rate is "
                       f"{'below' if ok else 'not below'} every primitive's "
                       f"(the thesis: below on {road}).")
    return out


def _other_statements(metrics: pd.DataFrame, worst: pd.DataFrame | None) -> list[str]:
    out = []
    ref = thesis_tables(metrics)["c1"]
    roads = list(dict.fromkeys(metrics.road))
    agree = 0
    for road in roads:
        ours = metrics[(metrics.road == road)].set_index("policy").off_paved_rate
        theirs = ref[f"{road} thesis"].dropna()
        if len(theirs):
            agree += int(ours.drop(_not_primitives(ours.index)).idxmin() == theirs.drop(
                "composite", errors="ignore").idxmin())
    out.append(f"The best primitive by off-paved rate is the same as the thesis's on {agree} "
               f"of {len(roads)} roads.")
    coll = metrics.pivot_table(index="road", columns="policy", values="collision_rate")
    prim = coll.drop(columns=_not_primitives(coll.columns))
    between = int(((coll.composite >= prim.min(axis=1)) &
                   (coll.composite <= prim.max(axis=1))).sum())
    out.append(f"The composite's collision rate lies within the primitives' range on {between} "
               f"of {len(coll)} roads (the thesis: between its 'broad' and 'narrow' bands "
               f"on every road).")
    if worst is not None and len(worst):
        better = 0
        n = 0
        for _road, g in worst.groupby("road"):
            g = g.set_index("policy")
            if "composite" in g.index:
                n += 1
                better += int(g.at["composite", "reward_per_step"] >= g.drop(
                    _not_primitives(g.index)).reward_per_step.max() - 1e-9)
        out.append(f"Against nature's 12 traffic processes, the composite's worst-case reward "
                   f"per step is at least every primitive's worst case on {better} of {n} roads.")
    return out


def settings_lines(basis_dir: Path, eval_dir: Path, metrics: pd.DataFrame) -> list[str]:
    """The settings of the basis, the compositions and the drives, read from the run's
    manifests (the report states which settings produced its numbers)."""
    out = []
    man = Path(basis_dir) / "manifest.json"
    if man.is_file():
        c = json.loads(man.read_text()).get("config", {})
        out.append(f"Phase 1 (lanegame basis): learners {', '.join(c.get('learners', []))}, "
                   f"{c.get('solver')} best responses, T = {c.get('iterations')}, "
                   f"{c.get('step_size')} step, {c.get('demos')} demonstrations of "
                   f"{c.get('demo_steps')} steps, seed {c.get('seed')}.")
    comp = next(iter(sorted((eval_dir / "compositions").glob("*/manifest.json"))), None)
    if comp is not None:
        c = json.loads(comp.read_text()).get("config", {}).get("composition", {})
        out.append(f"Phase 2 (lanegame compose): T = {c.get('iterations')} Hedge iterations, "
                   f"{c.get('step_size')} step, {c.get('values')} values, {c.get('nature')} "
                   f"nature, {c.get('solver')} solver, region values refreshed every "
                   f"{c.get('refresh_every')} iterations; exact assignment search per region"
                   + (" and per row" if c.get("assign_rows") else "") + ".")
    if len(metrics):
        out.append(f"Evaluation: {int(metrics.steps.iloc[0])} steps x "
                   f"{int(metrics.replicates.iloc[0])} drives per policy on "
                   f"{metrics.backend.iloc[0]}; 'optimal' is the oracle (the optimal policy "
                   f"of each road's own reward on the exact model), not a learner.")
    return out


def _shown(path: Path, out: Path) -> str:
    # a basis inside the run is named relative to it (the run is written in a staging
    # directory and moved, lanegame.runio)
    try:
        return str(Path(path).relative_to(out))
    except ValueError:
        return str(path)


def build_report(out: Path, basis_dir: Path, exps, times: dict) -> tuple[Path, Path]:
    """Write ``report.md`` (+ ``report/*.png``) and a self-contained ``report.html``."""
    eval_dir = out / "evaluation"
    metrics = pd.read_csv(eval_dir / "metrics.csv")
    tabs = thesis_tables(metrics)
    worst_rows = []
    for road in dict.fromkeys(metrics.road):
        p = eval_dir / "compositions" / road / "worst_case.csv"
        if p.exists():
            w = pd.read_csv(p)
            w.insert(0, "road", road)
            worst_rows.append(w)
    worst = pd.concat(worst_rows, ignore_index=True) if worst_rows else None
    fig_dir = out / "report"
    fig_dir.mkdir(parents=True, exist_ok=True)
    figures: list[tuple[str, str, bytes]] = []  # (name, caption, png)
    for name, cap in (("figure_4_24.png", "Off-paved rate per road (thesis Figure 4.24)"),
                      ("figure_4_25.png", "Collisions per road (thesis Figure 4.25)")):
        figures.append((name, cap, (eval_dir / name).read_bytes()))
    exp_rows = []
    for e in exps:
        d = out / "experiments" / e.id
        man = json.loads((d / "manifest.json").read_text())
        games = pd.read_csv(d / "games.csv")
        top = "; ".join(f"region {r[-1]}: {max(w, key=w.get)} ({max(w.values()):.2f})"
                        for r, w in man["final_weights"].items())
        gap = float((games.lp_value - games.mw_check).abs().max())
        exp_rows.append({"experiment": e.id, "thesis figure": e.figure,
                         "description": e.description, "dominant primitive per region": top,
                         "max |LP - MW| on the final games": gap})
        figures.append((f"experiment_{e.id}.png", (f"Experiment {e.id} (thesis Figure "
                        f"{e.figure}): {e.description}"), (d / "figure.png").read_bytes()))
    for name, _, png in figures:
        atomic_write_bytes(fig_dir / name, png)
    gaps_path = eval_dir / "gaps.csv"
    gaps = pd.read_csv(gaps_path) if gaps_path.exists() else None
    comp_path = eval_dir / "comparisons.csv"
    state = statements(metrics, worst, gaps,
                       pd.read_csv(comp_path) if comp_path.exists() else None)
    exp_table = pd.DataFrame(exp_rows)
    time_table = pd.DataFrame([{"step": k, "seconds": round(v, 1)} for k, v in times.items()])
    sections: list[tuple[str, list]] = [
        ("Where we agree and where we differ", [("list", state)]),
        ("Settings behind these numbers", [("list", settings_lines(basis_dir, eval_dir,
                                                                   metrics))]),
        ("Table C.1: off-paved rate, lanegame beside the thesis", [("table", tabs["c1"])]),
        ("Table C.2: collision rate, lanegame beside the thesis", [("table", tabs["c2"])]),
        ("Section 4.4 experiments", [("table", exp_table)]),
    ]
    if worst is not None:
        sections.append(("Worst case over nature's 12 traffic processes (exact long-run rates)",
                         [("table", worst)]))
    if gaps is not None and len(gaps):
        gt = gaps.pivot_table(index="road", columns="policy", values="gap_closed", sort=False)
        sections.append(("Share of the random-to-optimal gap closed (exact long-run reward; "
                         "optimal = 1, random = 0)", [("table", gt.round(3))]))
    search_path = eval_dir / "assignment_search.csv"
    if search_path.exists():
        sections.append(("Exact assignment search: cost per road", [
            ("table", pd.read_csv(search_path))]))
    sections.append(("Evaluation metrics (all policies)", [("table", metrics)]))
    sections.append(("Figures", [("figure", f) for f in figures]))
    sections.append(("Timings", [("table", time_table)]))
    md = ["# lanegame reproduction of the thesis's Chapter 4", "",
          f"Basis: `{_shown(basis_dir, out)}`. Outputs: `experiments/`, `evaluation/`.", ""]
    body = []
    for title, items in sections:
        md += [f"## {title}", ""]
        body.append(f"<h2>{html.escape(title)}</h2>")
        for kind, item in items:
            if kind == "list":
                md += [f"- {s}" for s in item] + [""]
                body.append("<ul>" + "".join(f"<li>{html.escape(s)}</li>" for s in item)
                            + "</ul>")
            elif kind == "table":
                idx = item.index.name is not None
                md += [md_table(item, index=idx), ""]
                body.append(html_table(item, index=idx))
            else:
                name, cap, png = item
                md += [f"![{cap}](report/{name})", "", f"*{cap}*", ""]
                b64 = base64.b64encode(png).decode("ascii")
                body.append(f"<figure><img alt=\"{html.escape(cap)}\" "
                            f"src=\"data:image/png;base64,{b64}\"><figcaption>"
                            f"{html.escape(cap)}</figcaption></figure>")
    md_path = out / "report.md"
    atomic_write_text(md_path, "\n".join(md) + "\n")
    style = ("body{font-family:sans-serif;max-width:1300px;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse;font-size:12px;margin:1em 0}"
             "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}"
             "img{max-width:100%}figcaption{font-style:italic}")
    page = (f"<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>lanegame reproduction"
            f"</title><style>{style}</style></head><body><h1>lanegame reproduction of the "
            f"thesis's Chapter 4</h1>{''.join(body)}</body></html>\n")
    html_path = out / "report.html"
    atomic_write_text(html_path, page)
    return md_path, html_path
