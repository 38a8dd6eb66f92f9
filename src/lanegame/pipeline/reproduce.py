"""The thesis's Chapter 4, end to end (:func:`reproduce`; ``lanegame reproduce [--out DIR]
[--quick]``, :mod:`lanegame.cli.reproduce`, runs it).

1. Phase 1, the basis: :func:`lanegame.pipeline.basis.write_basis` on R1..R8 (thesis 4.3),
   into ``DIR/basis`` as ``lanegame basis`` writes it (or ``--basis DIR`` reuses one);
2. Phase 2, the section 4.4 experiments (:data:`lanegame.pipeline.compose.EXPERIMENTS`),
   each into ``DIR/experiments/<id>/`` as ``lanegame compose --experiment <id>`` writes it;
3. the section 4.5 evaluation on road1..road11 (``lanegame evaluate``) into
   ``DIR/evaluation/`` (the experiments' full-basis composites are reused);
4. the report, built only from those outputs: ``DIR/report.md`` (figures beside it in
   ``DIR/report/``) and one self-contained ``DIR/report.html`` (figures embedded as base64
   PNG). It opens with the thesis-vs-lanegame tables and computed statements of where we
   agree and where we differ.

``--quick`` uses tiny budgets (a smoke test, not a reproduction).
"""

from __future__ import annotations

import base64
import html
import json
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..evaluation.tables import html_table, md_table
from ..grid.operators import limit_blas_threads
from ..grid.size import check_size
from ..learning.composition import CompositionConfig
from ..runio import (
    atomic_write_bytes,
    atomic_write_text,
    prepare_output_dir,
    run_directory,
)
from ..scenarios import load_road, load_suite
from .basis import BasisConfig, basis_roads, write_basis
from .compose import EXPERIMENTS, load_basis, run_composition
from .evaluate import (
    COMPOSITE_FILES,
    EvaluateConfig,
    composite_names,
    evaluate_road,
    gap_table,
    is_primitive,
    targets,
    thesis_tables,
    write_outputs,
)

__all__ = ["ReproduceConfig", "build_report", "reproduce"]


def _thesis_roads() -> tuple[str, ...]:
    # read when a config is made, not when the module is imported
    return tuple(load_suite("thesis").roads)


@dataclass(frozen=True)
class ReproduceConfig:
    """Budgets of one reproduction (defaults: the thesis's; ``--quick``: a smoke test).

    basis         the Phase 1 settings (``lanegame basis``; its ``workers`` is replaced by
                  :func:`reproduce`'s)
    experiments   ids of the 4.4 experiments to run
    roads         evaluation roads (default: the ``thesis`` suite's, road1..road11)
    evaluate      drive settings and composition settings (lanegame evaluate)
    """

    basis: BasisConfig = field(default_factory=BasisConfig)
    experiments: tuple[str, ...] = tuple(e.id for e in EXPERIMENTS)
    roads: tuple[str, ...] = field(default_factory=_thesis_roads)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    quick: bool = False


def quick_config() -> ReproduceConfig:
    comp = CompositionConfig(iterations=20, refresh_every=5)
    return ReproduceConfig(
        basis=BasisConfig(iterations=3, demos=10, demo_steps=50, figures=False),
        experiments=("road1-R7R8", "road1"), roads=("road1",),
        evaluate=EvaluateConfig(steps=200, replicates=3, composition=comp), quick=True)


def _say(msg: str) -> None:
    import sys

    print(f"[reproduce] {msg}", file=sys.stderr, flush=True)


def run_basis_step(out: Path, cfg: ReproduceConfig, workers: int) -> Path:
    """Phase 1 on the thesis suite's basis roads (R1..R8) into ``out/basis``, a run directory
    as ``lanegame basis R1..R8 --out DIR/basis`` writes it. Returns that directory."""
    started = time.time()
    roads = basis_roads(list(load_suite("thesis").basis))
    for road in roads:  # the size guard, before any model is built
        check_size(road)
    bcfg = replace(cfg.basis, workers=workers)
    with run_directory(out / "basis", "basis") as rd:
        write_basis(roads, bcfg, rd.staging, started)
    return rd.path


def reproduce(out: Path, cfg: ReproduceConfig, basis_dir: Path | None = None,
              workers: int = 2) -> dict:
    """Run the four steps (module docstring); returns the timings and output paths. BLAS
    runs single-threaded meanwhile, in this process and the workers it forks (the pools use
    the cores; :func:`lanegame.grid.operators.limit_blas_threads`)."""
    with limit_blas_threads():
        return _reproduce(out, cfg, basis_dir, workers)


def _reproduce(out: Path, cfg: ReproduceConfig, basis_dir: Path | None, workers: int) -> dict:
    times = {}
    t0 = time.time()
    _preload()
    if basis_dir is None:
        _say("step 1/4: basis (Phase 1, MWAL on R1..R8)")
        basis_dir = run_basis_step(out, cfg, workers)
    else:
        _say(f"step 1/4: reusing the basis in {basis_dir}")
    names, _, digest = load_basis(basis_dir)
    times["basis"] = time.time() - t0
    comp_cfg = cfg.evaluate.composition
    exps = [e for e in EXPERIMENTS if e.id in cfg.experiments]
    t1 = time.time()
    eval_dir = prepare_output_dir(out / "evaluation")
    (eval_dir / "composites").mkdir(exist_ok=True)
    # one job per composition: the experiments, then the evaluation roads no experiment covers
    jobs: list[tuple] = []
    covered = set()
    for e in exps:
        full = e.use is None and e.road in cfg.roads
        covered |= {e.road} if full else set()
        jobs.append((e.road, list(e.use) if e.use else None, str(out / "experiments" / e.id),
                     f"{e.id} (thesis Figure {e.figure}): {e.description}", full))
    for r in cfg.roads:
        if r not in covered:
            jobs.append((r, None, str(eval_dir / "compositions" / r), None, True))
    _say(f"step 2/4: {len(jobs)} compositions ({len(exps)} section 4.4 experiments), "
         f"{workers} process(es); step 3/4, the evaluation on {len(cfg.roads)} roads, starts "
         f"on each road as soon as its composition is done")
    roads = {name: load_road(name) for name in dict.fromkeys(
        [j[0] for j in jobs] + list(cfg.roads))}
    _warm_traffic_cache(roads.values())
    # longest first: a composition costs about rows x primitives (x 2 with the nature table)
    cost = [roads[j[0]].rows * (len(j[1]) if j[1] else len(names)) * (2 if j[4] else 1)
            for j in jobs]
    parts: dict[str, tuple] = {}
    done = {"compositions": 0}

    def composed(result) -> list:
        """A composition finished: copy a full one for the evaluation and return the
        evaluation job of its road (the composites it reuses are in place now)."""
        road, target, full = result
        done["compositions"] += 1
        _say(f"  composed {done['compositions']}/{len(jobs)}: {Path(target).name}")
        if done["compositions"] == len(jobs):
            times["compositions"] = time.time() - t1
        if not full:
            return []
        for name in composite_names(cfg.evaluate):
            src, suffix = COMPOSITE_FILES[name]
            shutil.copyfile(Path(target) / src, eval_dir / "composites" / f"{road}{suffix}.npz")
        comp_dir = eval_dir / "compositions" / road
        if comp_dir.resolve() != Path(target).resolve():
            if comp_dir.exists():
                shutil.rmtree(comp_dir)
            shutil.copytree(target, comp_dir)
        return [(_evaluate_named_job, (road, str(basis_dir), cfg.evaluate, str(eval_dir)))]

    def evaluated(result) -> list:
        road, rows, exact, reps = result
        parts[road] = (rows, exact, reps)
        _say(f"  evaluated {len(parts)}/{len(cfg.roads)}: {road}")
        return []

    order = sorted(range(len(jobs)), key=lambda i: -cost[i])
    _run_jobs([(_compose_job, (jobs[i], str(basis_dir), comp_cfg)) for i in order],
              {_compose_job: composed, _evaluate_named_job: evaluated}, workers)
    times.setdefault("compositions", time.time() - t1)
    metrics = pd.DataFrame([row for r in cfg.roads for row in parts[r][0]])
    reps = pd.DataFrame([row for r in cfg.roads for row in parts[r][2]])
    gaps = gap_table(metrics, {r: parts[r][1] for r in cfg.roads})
    write_outputs(metrics, eval_dir, gaps, reps, cfg.evaluate.margin)
    # the evaluation overlaps the compositions: its time is what it added after them
    times["evaluation"] = time.time() - t1 - times["compositions"]
    _say("step 4/4: report")
    t3 = time.time()
    md_path, html_path = build_report(out, basis_dir, exps, times)
    times["report"] = time.time() - t3
    times["total"] = time.time() - t0
    return {"times": times, "report_md": md_path, "report_html": html_path,
            "basis_hash": digest, "basis": names}


def _compose_job(arg):
    (road_name, use, target, label, full), basis_dir, comp_cfg = arg
    road = load_road(road_name)
    out = prepare_output_dir(target)
    run_composition(road, basis_dir, use, comp_cfg, out, label=label, nature_table=full,
                    progress=False)
    return road_name, target, full


def _evaluate_job(arg):
    road_name, basis_dir, ecfg, eval_dir = arg
    rows, _, exact, reps = evaluate_road(load_road(road_name), basis_dir, ecfg, Path(eval_dir),
                                         progress=False)
    return rows, exact, reps


def _evaluate_named_job(arg):
    """:func:`_evaluate_job` with the road's name in front (results arrive in any order)."""
    return (arg[0], *_evaluate_job(arg))


def _preload() -> None:
    """Import what every job imports (the figures' matplotlib, scipy's solvers) once, in this
    process, so that the forked workers inherit the modules instead of each importing its
    own (a second or more per worker; the workers of three pools)."""
    import importlib

    for name in ("matplotlib.backends.backend_agg", "matplotlib.figure", "scipy.optimize",
                 "scipy.sparse.linalg"):
        importlib.import_module(name)


def _run_jobs(jobs: list, then: dict, workers: int) -> None:
    """Run ``jobs`` (``(fn, arg)`` pairs) in ``workers`` forked processes, handing each result
    to ``then[fn](result)`` in this process as it arrives; that returns further jobs, which
    join the queue (the evaluation of a road once its composition is done, so no worker idles
    between the two steps). In this process, in order, when ``workers <= 1``."""
    if workers <= 1:
        queue = list(jobs)
        while queue:
            fn, arg = queue.pop(0)
            queue += then[fn](fn(arg))
        return
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork")) as pool:
        pending = {pool.submit(fn, arg): fn for fn, arg in jobs}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                fn = pending.pop(fut)
                for fn2, arg2 in then[fn](fut.result()):
                    pending[pool.submit(fn2, arg2)] = fn2


def _warm_traffic_cache(roads) -> None:
    """Build the traffic matrices the jobs will ask for (each road's own traffic and nature's
    12 processes) once in this process, so that the forked workers inherit them from the
    model's cache instead of each building its own (about 0.1 s each)."""
    from ..grid.model import RoadModel
    from ..learning.composition import nature_processes

    seen = set()
    for road in roads:
        key = (road.lanes, road.region_length, float(road.spawn_probability),
               tuple(np.asarray(road.lane_weights, dtype=float).tolist()))
        if key in seen:
            continue
        RoadModel.from_road(road)
        if key[:2] not in seen:
            for pr in nature_processes(road.lanes):
                RoadModel.from_road(road, spawn_probability=pr.spawn_probability,
                                    lane_weights=np.array(pr.lane_weights))
        seen |= {key, key[:2]}


def _pool_map(fn, args: list, workers: int, cost: list | None = None) -> list:
    """``[fn(a) for a in args]`` in order, in ``workers`` forked processes (a progress bar
    on stderr counts finished jobs). With ``cost`` (one number per job) the jobs are
    submitted most costly first, so that a long job does not start last and leave the other
    workers idle."""
    from tqdm import tqdm

    if workers <= 1 or len(args) <= 1:
        return [fn(a) for a in tqdm(args, unit="job", leave=False)]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    order = sorted(range(len(args)), key=lambda i: -cost[i]) if cost else range(len(args))
    with ProcessPoolExecutor(max_workers=min(workers, len(args)),
                             mp_context=mp.get_context("fork")) as pool:
        futures = {pool.submit(fn, args[i]): i for i in order}
        out = [None] * len(args)
        for fut in tqdm(as_completed(futures), total=len(args), unit="job", leave=False):
            out[futures[fut]] = fut.result()
        return out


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


# ---------------------------------------------------------------------------------------------
# The command


