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
verdicts' tables (:func:`write_stat_tables`) and
the reproduction's report (:func:`build_report` and its statements, built from the written
files only).

The module is above 500 lines because it holds every writer and loader of the three
commands together with the reproduction's report, which reads exactly the files written here;
split, each half would need the other's file names.
"""

from __future__ import annotations

import io
import json
import pickle
import shutil
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import UserError
from ..grid.space import Policy
from ..learning.composition import CompositionConfig
from ..pipeline.evaluate import (
    CEILING,
    GAP_COLUMNS,
    REPLICATE_COLUMNS,
    EvaluateConfig,
    composite_names,
)
from ..pipeline.reproduce import pool_map
from ..pipeline.results import (
    COMPOSITION_NAMES,
    EXPERIMENTS,
    EvaluationResult,
    ReproduceConfig,
    ReproductionResult,
    RoadComposition,
)
from ..pipeline.values import Basis, Calibration
from ..pipeline.verdicts import (
    AGGREGATE_COLUMNS,
    AGREEMENT_COLUMNS,
    COMPARISON_COLUMNS,
    EXPERT_COLUMNS,
    MODEL_CHECK_COLUMNS,
    Verdicts,
    evaluation_verdicts,
)
from ..runio import (
    atomic_write_bytes,
    atomic_write_text,
    npz_bytes,
    prepare_output_dir,
    read_checkpoint,
    write_manifest,
)
from ..scenarios import load_road
from ..traffic import parse_traffic
from .basis_runs import POLICIES, load_basis
from .files import write_policy
from .sections import Report
from .tables import md_table
from .thesis_targets import targets, thesis_tables

__all__ = ["COMPOSITE_FILES", "COMPOSITION_FILES", "ROAD_CHECKPOINTS", "ReproductionWriter",
           "composition_png", "load_composition",
           "load_evaluation", "load_finished_roads", "load_reproduction", "render_composites",
           "reusable_composition", "road_checkpointer",
           "run_basis_step", "targets", "thesis_tables", "write_composites",
           "write_composition", "write_evaluation", "write_reproduction", "write_stat_tables",
           "write_table"]


#: A composition run's composites (``lanegame compose``'s outputs), by name, in the order of
#: :data:`lanegame.pipeline.results.COMPOSITION_NAMES`.
COMPOSITION_FILES = {name: name.replace("-", "_") + ".npz" for name in COMPOSITION_NAMES}

#: Each composite's file in a composition directory and its suffix in ``DIR/composites/<road>``
#: (``composite-purified``: ``composite_purified.npz`` and ``<road>_purified.npz``).
COMPOSITE_FILES = {name: (fname, fname[len("composite"):-len(".npz")])
                   for name, fname in COMPOSITION_FILES.items()}


def _csv(out: Path, name: str, table: pd.DataFrame) -> None:
    atomic_write_text(out / name, table.to_csv(index=False))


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


def _composition_config(data: dict | None) -> CompositionConfig:
    """:func:`_config` of a composition's settings; a run written before the collision weight
    existed composed under the equal-weights reward, so its weight reads as 1."""
    if data and "collision_weight" not in data:
        data = {**data, "collision_weight": 1.0}
    return _config(CompositionConfig, data)


# ---------------------------------------------------------------------------------------------
# lanegame compose


def write_composition(rc: RoadComposition, out: Path, figures: bool | bytes = True) -> Path:
    """Every output of ``lanegame compose`` (:mod:`lanegame.pipeline.compose`) for ``rc`` into
    the directory ``out`` (made if missing): the tables, the composites, ``gate.npz``, the
    figure (``figures``) and ``manifest.json``. Returns ``out``."""
    out = prepare_output_dir(out)
    _csv(out, "weights.csv", rc.weights)
    _csv(out, "game_values.csv", rc.game_values)
    _csv(out, "games.csv", rc.games)
    for name, pol in rc.composites.items():
        write_policy(pol, out / COMPOSITION_FILES[name])
    _csv(out, "assignment.csv", rc.assignment)
    _csv(out, "gate.csv", rc.gate)
    atomic_write_bytes(out / "gate.npz", npz_bytes(**rc.gate_arrays))
    if rc.nature is not None and rc.worst_case is not None:
        _csv(out, "nature.csv", rc.nature)
        _csv(out, "worst_case.csv", rc.worst_case)
    # the figure drawn now, or handed in already drawn (bytes; b"" for none)
    png = figures if isinstance(figures, bytes) else composition_png(rc) if figures else b""
    if png:
        atomic_write_bytes(out / "figure.png", png)
    # the road file too, when the road came from one: the run can be read back without it
    # being built in (lanegame report)
    source = str(rc.road.source)
    write_manifest(out, "compose", {"composition": asdict(rc.config), "road": rc.road.name,
                                    "road_file": source if Path(source).is_file() else None,
                                    "basis_dir": rc.basis_dir, "use": list(rc.names),
                                    "values_from": rc.values_from}, rc.config.seed,
                   rc.started, {"seconds": rc.seconds, **rc.summary()})
    return out


def composition_png(rc: RoadComposition) -> bytes:
    """The composition's figure (as thesis Figures 4.12-4.22; :func:`lanegame.evaluation.
    figures.composition_figure`) as PNG bytes; empty for a composition read back from a run
    directory (its learning arrays are not kept)."""
    from .figures import composition_figure

    if rc.result is None:
        return b""
    cfg = rc.config
    return composition_figure(
        rc.road, rc.result, rc.usage, rc.collisions,
        rc.label or f"{rc.road.name}: basis {', '.join(rc.names)} ({cfg.values} values, "
        f"{cfg.nature} nature, {cfg.solver})", rc.gate_arrays["gated_occupancy"])


def load_composition(d: Path, road=None) -> RoadComposition:
    """A ``lanegame compose`` run directory read back: the tables, the composites, the gate
    arrays and the manifest's costs (``result`` is None: the learning step's arrays are in
    the tables; ``usage`` and ``collisions`` are empty, (0, L) and (0,)). ``road``: the
    :class:`~lanegame.road.Road` composed on; by default the manifest's road file when it
    still exists, else its built-in road of that name."""
    d = Path(d)
    man = _manifest(d)
    c = man.get("config", {})
    cfg = _composition_config(c.get("composition"))
    if road is None:
        where = c.get("road_file")
        road = load_road(where if where and Path(where).is_file() else c.get("road", d.name))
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
        write_policy(composites[n], path)


def _load_matching(path: Path, digest: str, want: dict, rows: int) -> Policy | None:
    try:
        pol = Policy.load(path)
    except (OSError, ValueError, KeyError):
        return None
    ok = (pol.meta.get("basis_hash") == digest and pol.meta.get("config") == want
          and pol.table.shape[2] == rows)
    return pol if ok else None


def reusable_composition(out: Path, road, basis: Basis, cfg: EvaluateConfig
                         ) -> RoadComposition | None:
    """The composition of ``road`` already in ``out`` (``out/composites/<road>*.npz`` and
    ``out/compositions/<road>/``) when its composites were composed from the same primitives
    (``basis.digest``) with the same settings, with those composites; else None (compose
    again)."""
    out = Path(out)
    digest = basis.digest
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
        rc = load_composition(comp_dir, road)
    except (UserError, OSError, ValueError, KeyError):
        return None
    return replace(rc, composites={**rc.composites, **found})


# ---------------------------------------------------------------------------------------------
# lanegame evaluate

#: each finished road of an unfinished ``evaluate`` run, one pickle each (written and read only
#: here, inside the run's own staging directory), so that Ctrl-C keeps them and ``--resume``
#: drives only the roads that are left; removed when the run is written
ROAD_CHECKPOINTS = ".finished-roads"


def _road_key(road, basis_hash: str, cfg: EvaluateConfig) -> dict:
    # what a road's evaluation depends on (not the worker count)
    return {"road": road, "basis_hash": basis_hash,
            "config": {k: v for k, v in asdict(cfg).items() if k != "workers"}}


def road_checkpointer(out: Path, roads: list, basis_hash: str, cfg: EvaluateConfig):
    """The ``finished`` callback of :func:`lanegame.pipeline.evaluate.evaluate_roads` that
    saves each evaluated road (its one-road :class:`EvaluationResult`) into
    ``out/.finished-roads/`` for :func:`load_finished_roads`, as it arrives."""
    by_name = {r.name: r for r in roads}

    def save(part: EvaluationResult) -> None:
        road = by_name[part.roads[0]]
        atomic_write_bytes(Path(out) / ROAD_CHECKPOINTS / f"{road.name}.pkl",
                           pickle.dumps({**_road_key(road, basis_hash, cfg), "result": part}))

    return save


def load_finished_roads(out: Path, roads: list, basis_hash: str, cfg: EvaluateConfig
                        ) -> dict[str, EvaluationResult]:
    """The roads of ``roads`` that an interrupted run into ``out`` evaluated on the basis of
    ``basis_hash`` with the settings of ``cfg`` (:func:`road_checkpointer`), by name; absent,
    unreadable or differently made checkpoints are left out (those roads are driven again)."""
    found = {}
    for road in roads:
        saved = read_checkpoint(Path(out) / ROAD_CHECKPOINTS / f"{road.name}.pkl",
                                EvaluationResult)
        key = _road_key(road, basis_hash, cfg)
        if saved is not None and all(saved.get(k) == v for k, v in key.items()):
            found[road.name] = saved["result"]
    return found


def write_table(out: Path, name: str, table: pd.DataFrame, parquet: bool = False) -> None:
    """``out/<name>.csv`` (and ``.parquet``), atomically."""
    atomic_write_text(out / f"{name}.csv", table.to_csv(index=False))
    if parquet:
        buf = io.BytesIO()
        table.to_parquet(buf, index=False)
        atomic_write_bytes(out / f"{name}.parquet", buf.getvalue())


def write_stat_tables(out: Path, replicates: pd.DataFrame, verdicts: Verdicts
                      ) -> dict[str, pd.DataFrame]:
    """replicates.csv/.parquet and the verdicts computed from them
    (:class:`lanegame.pipeline.verdicts.Verdicts`): comparisons.csv (the verdicts: exact on
    the grid, paired elsewhere), aggregates.csv (across roads, stratified bootstrap), and
    when they have rows agreement.csv (the calibrated grid against a simulator, TOST against
    the grid's exact expectation), expert.csv (every policy against the demonstrator) and
    model_check.csv (the grid's exact values against its drives). Returns the tables."""
    write_table(out, "replicates", replicates, parquet=True)
    tabs = verdicts.tables()
    for name, table in tabs.items():
        if name in ("comparisons", "aggregates") or len(table):
            write_table(out, name, table)
    return tabs


def write_evaluation(result: EvaluationResult, out: Path, manifest: bool = True,
                     figures: dict[str, bytes] | None = None,
                     thesis_figures: dict[str, bytes] | None = None,
                     written: tuple[str, ...] = ()) -> dict[str, pd.DataFrame]:
    """Every output of ``lanegame evaluate`` (:mod:`lanegame.pipeline.evaluate`) into the
    directory ``out``: each road's composition into ``compositions/<road>/``
    (:func:`write_composition`) and its composites into ``composites/``, metrics.csv/.parquet,
    replicates.csv/.parquet, comparisons.csv, aggregates.csv (:func:`write_stat_tables`),
    gaps.csv, assignment_search.csv, table_c1.csv, table_c2.csv, tables.md, the two figures
    and (``manifest``) manifest.json with the targets. ``figures``: each road's composition
    figure already drawn (PNG bytes by road), else drawn here; ``thesis_figures`` the two
    thesis figures already drawn (:func:`lanegame.evaluation.figures.thesis_rate_pngs`);
    ``written`` the roads whose ``compositions/<road>/`` is already written
    (:class:`ReproductionWriter`). Returns the statistics tables."""
    from .figures import thesis_rate_pngs

    cfg, metrics = result.config, result.metrics
    out = prepare_output_dir(out)
    for road, rc in result.compositions.items():
        if road not in result.reused and road not in written:
            write_composition(rc, out / "compositions" / road,
                              True if figures is None else figures.get(road, True))
    for road, comps in result.composites.items():
        if road not in result.reused:  # a reused composition's files are in place
            write_composites(out, road, comps, cfg)
    atomic_write_text(out / "metrics.csv", metrics.to_csv(index=False))
    verdicts = (result.verdicts if result.verdicts is not None  # a result made by hand
                else evaluation_verdicts(result.replicates, metrics, result.gaps, cfg))
    tabs = write_stat_tables(out, result.replicates, verdicts)
    atomic_write_text(out / "gaps.csv", result.gaps.to_csv(index=False))
    write_front(out, result.front, result.gaps)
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
    for name, png in (thesis_figures or thesis_rate_pngs(metrics)).items():
        atomic_write_bytes(out / f"{name}.png", png)
    shutil.rmtree(out / ROAD_CHECKPOINTS, ignore_errors=True)  # the run's tables are written
    if manifest:
        tg = targets(metrics, gaps=result.gaps, comparisons=tabs["comparisons"])
        write_manifest(out, "evaluate", cfg, cfg.seed, result.started,
                       {"roads": list(result.roads), "basis_dir": result.basis_dir,
                        "basis_hash": result.basis_hash,
                        "targets": {k: v for k, v in tg.items() if k != "table"}})
    return tabs


def write_front(out: Path, front: pd.DataFrame, gaps: pd.DataFrame) -> None:
    """front.csv (each grid road's exact front: :data:`lanegame.pipeline.front.FRONT_COLUMNS`)
    and one figure per road, ``fronts/<road>.png``, with every policy placed on it
    (:func:`lanegame.evaluation.yardstick.front_figure`); nothing without a front."""
    from .yardstick import front_figure

    if front is None or not len(front):
        return
    atomic_write_text(out / "front.csv", front.to_csv(index=False))
    for road in dict.fromkeys(front["road"]):
        if len(gaps) and road in set(gaps["road"]):
            atomic_write_bytes(out / "fronts" / f"{road}.png", front_figure(front, gaps,
                                                                            [str(road)]))


def _evaluate_config(data: dict | None) -> EvaluateConfig:
    return _config(EvaluateConfig, data,
                   composition=_composition_config, traffic=parse_traffic)


def _exact_from_gaps(gaps: pd.DataFrame | None) -> dict[str, dict[str, float]]:
    """road -> policy (and ``random``) -> exact long-run reward per step, from gaps.csv."""
    exact: dict[str, dict[str, float]] = {}
    if gaps is None:
        return exact
    for road, g in gaps.groupby("road", sort=False):
        ex = dict(zip(g.policy, g.exact_reward_per_step.astype(float), strict=True))
        ex["random"] = float(g.random_reward_per_step.iloc[0])
        ex[CEILING] = float(g.optimal_reward_per_step.iloc[0])
        exact[str(road)] = ex
    return exact


def _load_verdicts(d: Path) -> Verdicts | None:
    """The verdicts' tables written by :func:`write_stat_tables` read back (a table written
    only when it has rows is empty when its file is absent); None for a run written without
    comparisons.csv."""
    if not (d / "comparisons.csv").is_file():
        return None
    empty = {"comparisons": COMPARISON_COLUMNS, "agreement": AGREEMENT_COLUMNS,
             "aggregates": AGGREGATE_COLUMNS, "expert": EXPERT_COLUMNS,
             "model_check": MODEL_CHECK_COLUMNS}
    return Verdicts(**{name: (pd.read_csv(d / f"{name}.csv", keep_default_na=False,
                                          na_values=[""])
                              if (d / f"{name}.csv").is_file() else pd.DataFrame(columns=cols))
                       for name, cols in empty.items()})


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
    front = _read_csv(d / "front.csv")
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
        composites=composites, compositions=compositions, seed=int(man.get("seed", cfg.seed)),
        front=front if front is not None else pd.DataFrame(), verdicts=_load_verdicts(d))


def render_composites(result: EvaluationResult, render_dir: Path, steps: int = 60,
                      calibration: Calibration | None = None) -> None:
    """Save a few PNG frames of each road's composite driving ``steps`` steps in highway-env,
    into ``render_dir/<road>/`` (each road with the traffic of ``calibration``, when the
    evaluation had one)."""
    from ..adapters.highway import drive_frames
    from ..pipeline.evaluate import driven_road
    from .files import write_frames

    cfg = result.config
    for road_name in result.roads:
        road = load_road(road_name) if road_name not in result.compositions else \
            result.compositions[road_name].road
        policy = result.composites[road_name]["composite"]
        target = prepare_output_dir(render_dir / road.name, "render")
        paths = write_frames(target, drive_frames(driven_road(road, calibration), policy,
                                                  min(steps, cfg.steps), cfg.seed))
        print(f"rendered {len(paths)} frames of {road.name} into {render_dir.name}/{road.name}")


# ---------------------------------------------------------------------------------------------
# lanegame reproduce


def run_basis_step(out: Path, cfg: ReproduceConfig, workers: int) -> Basis:
    """Phase 1 on the thesis suite's basis roads (R1..R8) into ``out/basis``, a run directory
    as ``lanegame basis R1..R8 --out DIR/basis`` writes it (step 1 of
    :mod:`lanegame.pipeline.reproduce`). Returns the learned basis in memory
    (:func:`lanegame.evaluation.basis_runs.basis_of`; its source that directory), for
    Phase 2."""
    from ..grid.size import check_size
    from ..pipeline.basis import basis_roads, run_basis
    from ..runio import run_directory
    from ..scenarios import load_suite
    from .basis_runs import basis_of, write_basis

    started = time.time()
    roads = basis_roads(list(load_suite("thesis").basis))
    for road in roads:  # the size guard, before any model is built
        check_size(road)
    bcfg = replace(cfg.basis, workers=workers)
    with run_directory(out / "basis", "basis") as rd:
        result = run_basis(roads, bcfg)
        write_basis(result, rd.staging, started)
    return basis_of(result, rd.path)


class ReproductionWriter:
    """Writes each composition of a ``lanegame reproduce`` run as it arrives
    (:func:`lanegame.pipeline.reproduce.reproduce`'s ``on_composition``, called in the
    parent while the workers go on): an experiment into ``out/experiments/<id>/``, a
    full-basis composition of an evaluation road into ``out/evaluation/compositions/<road>/``
    (:func:`write_composition`), each figure drawn once. :func:`write_reproduction` then
    writes the rest. Writing was a serial pass after the compute; this overlaps it."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        #: PNG bytes by experiment id and by evaluation road
        self.experiment_pngs: dict[str, bytes] = {}
        self.road_pngs: dict[str, bytes] = {}

    def __call__(self, exp_id: str | None, road: str | None, rc: RoadComposition) -> None:
        png = composition_png(rc)
        if exp_id is not None:
            write_composition(rc, self.out / "experiments" / exp_id, png)
            self.experiment_pngs[exp_id] = png
        if road is not None:
            write_composition(rc, self.out / "evaluation" / "compositions" / road, png)
            self.road_pngs[road] = png


def write_reproduction(result: ReproductionResult, out: Path, workers: int = 1,
                       written: ReproductionWriter | None = None) -> Report:
    """Everything ``lanegame reproduce`` writes beside its basis into ``out``: each
    experiment into ``experiments/<id>/`` (:func:`write_composition`), the evaluation into
    ``evaluation/`` (:func:`write_evaluation`, no manifest of its own), the report
    (``report.md``, ``report/*.png``, ``report.html``: :func:`lanegame.evaluation.reproduction.
    reproduction_report` of the result in memory, through :func:`lanegame.evaluation.report.
    write_report`) and ``manifest.json``. Returns the report (``lanegame reproduce`` prints
    its verdict and statements); ``result.times`` gains ``report`` and ``total``.
    ``workers``: the processes that draw the compositions' figures. ``written``: the writer
    that wrote compositions as they arrived (:class:`ReproductionWriter`); those are not
    written again."""
    from .figures import thesis_rate_pngs
    from .report import write_report
    from .reproduction import reproduction_data, reproduction_report

    out = Path(out)
    ev = result.evaluation
    pngs = dict(written.experiment_pngs) if written else {}
    road_pngs = dict(written.road_pngs) if written else {}
    exps = [e.id for e in result.experiments if e.id not in pngs]
    roads = [r for r in ev.compositions if r not in road_pngs]
    # each distinct composition's figure drawn once (an experiment on the full basis is also
    # its road's evaluation composition), in worker processes: drawing is most of the writing
    distinct = list({id(rc): rc for rc in [*(result.compositions[i] for i in exps),
                                           *(ev.compositions[r] for r in roads)]}.values())
    drawn = dict(zip([id(rc) for rc in distinct],
                     # no figure left to draw: no pool, and no empty progress bar
                     pool_map(composition_png, distinct, workers) if distinct else [],
                     strict=True))
    for i in exps:
        pngs[i] = drawn[id(result.compositions[i])]
        write_composition(result.compositions[i], out / "experiments" / i, pngs[i])
    road_pngs.update({r: drawn[id(ev.compositions[r])] for r in roads})
    # thesis Figures 4.24/4.25 drawn once, for evaluation/ and the report
    thesis = thesis_rate_pngs(ev.metrics)
    tabs = write_evaluation(ev, out / "evaluation", manifest=False, figures=road_pngs,
                            thesis_figures=thesis,
                            written=tuple(written.road_pngs) if written else ())
    times = result.times
    t3 = time.time()
    report = reproduction_report(reproduction_data(result, tabs["comparisons"], pngs, out,
                                                   thesis, tabs))
    write_report(report, out, "from its results as computed", by="lanegame reproduce")
    times["report"] = time.time() - t3
    times["total"] = time.time() - result.started
    cfg = result.config
    write_manifest(out, "reproduce", cfg, cfg.evaluate.seed, result.started,
                   {"times": times, "basis_hash": result.basis_hash,
                    "basis_dir": str(result.basis_dir)})
    return report


def load_reproduction(d: Path) -> ReproductionResult:
    """A ``lanegame reproduce`` run directory read back (the experiments' compositions and
    the evaluation)."""
    from ..pipeline.basis import BasisConfig

    d = Path(d)
    man = _manifest(d)
    cfg = _config(ReproduceConfig, man.get("config"), evaluate=_evaluate_config,
                  basis=lambda v: _config(BasisConfig, v, demo_traffic=parse_traffic))
    exps = tuple(e for e in EXPERIMENTS if e.id in cfg.experiments
                 and (d / "experiments" / e.id).is_dir())
    basis_dir = Path(man.get("basis_dir", d / "basis"))
    names = load_basis(basis_dir).names if (basis_dir / POLICIES).is_dir() else ()
    return ReproductionResult(
        config=cfg, basis_dir=str(basis_dir), names=tuple(names),
        basis_hash=str(man.get("basis_hash", "")), experiments=exps,
        compositions={e.id: load_composition(d / "experiments" / e.id) for e in exps},
        evaluation=load_evaluation(d / "evaluation", cfg.evaluate),
        times=dict(man.get("times", {})))
