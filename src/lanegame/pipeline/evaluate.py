"""The evaluation of thesis section 4.5 / Appendix C (docs/model.md section 5); run as
``lanegame evaluate --basis DIR --out DIR`` (:mod:`lanegame.cli.evaluate`).

For each road (``--roads``: built-in names, suite names or road/suite files; default the
``thesis`` suite, road1..road11) the basis is composed on the road (``lanegame compose``, into
``DIR/compositions/<road>/``), or the composite already in ``DIR/composites/<road>.npz`` is
reused when it was composed from the same basis files (SHA-256) with the same settings. The
composites (``composite-assigned``: the exact region-assignment search, first because it is
never below a primitive on the grid; ``composite-gpi`` and ``composite-gated``: state-level
composites of the primitives, docs/model.md section 4.9; ``composite``: the thesis's
per-state mixture; ``composite-purified``; with ``--assign-rows`` also
``composite-assigned-rows``), the oracle
``optimal`` (the optimal policy of the road's own equal-weights reward on the exact model:
the ceiling, not a learner) and every primitive then drive the road for ``--steps`` steps,
``--replicates`` times, on ``--backend`` (:mod:`lanegame.adapters.registry`;
``--calibrated FILE`` runs the grid with the traffic of a ``lanegame calibrate`` result).

Writes ``DIR/metrics.csv`` and ``metrics.parquet`` with the columns of :data:`COLUMNS`:
per replicate the off-paved rate (steps ending on a cell with terrain <= 0, per step; the
thesis's "accuracy"), the collision rate and the reward per step (the features summed with
equal weights), their means over replicates with normal 95% half-widths, and beside them the
exact long-run rates of the grid's road model (grid backend; NaN for a simulator).
``gaps.csv``: each policy's share of the gap between the random policy (thesis 4.3.2) and the
optimum, ``(reward - random) / (optimal - random)`` from the exact long-run rewards;
``assignment_search.csv``: the cost of each road's assignment search (exact evaluations,
sweeps, seconds).
``table_c1.csv`` / ``table_c2.csv`` / ``tables.md`` put ours beside the thesis's Tables C.1
and C.2 (reference data in ``lanegame.evaluation.reference``), and ``figure_4_24.png`` /
``figure_4_25.png`` plot them as the thesis's Figures 4.24 and 4.25.

The module is a little above 500 lines because it keeps the evaluation and the writer of its
outputs together: the tables and the two figures read the metrics' columns and the oracle's
name defined here.
"""

from __future__ import annotations

import io
import json
import math
import zlib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..adapters.registry import get_backend
from ..errors import UserError
from ..evaluation.tables import md_table, reference_tables
from ..grid.model import RoadModel
from ..grid.size import check_size
from ..grid.space import Policy, step_reward
from ..learning.composition import CompositionConfig, long_run_many
from ..road import off_paved
from ..runio import (
    atomic_write_bytes,
    atomic_write_text,
    prepare_output_dir,
)
from ..scenarios import Road, resolve_roads
from .calibrate import calibrated_road, load_calibration
from .compose import _check_fit, load_basis, run_composition
from .traffic import (
    road_traffic,
    traffic_label,
)

__all__ = ["COLUMNS", "COMPOSITES", "GAP_COLUMNS", "ORACLE", "EvaluateConfig", "batch_evaluate",
           "composite_names", "composite_policies", "evaluate_roads", "gap_table",
           "is_primitive",
           "load_calibration", "metrics_from_records", "targets", "thesis_tables"]

COLUMNS = (
    "road", "policy", "backend", "traffic", "steps", "replicates", "off_paved_rate",
    "off_paved_ci95",
    "collision_rate", "collision_ci95", "reward_per_step", "reward_ci95",
    "exact_off_paved_rate", "exact_collision_rate",
)

#: The composites ``evaluate`` drives, in the order of the tables (the first is the one the
#: statements lead with: the exact assignment, which is never below a primitive on the grid).
COMPOSITES = ("composite-assigned", "composite-gpi", "composite-gated", "composite",
              "composite-purified")

#: The oracle row: the optimal policy of the road's own reward (not a learner).
ORACLE = "optimal"

#: Composite files of a composition directory and of ``DIR/composites/<road>...``.
COMPOSITE_FILES = {"composite": ("composite.npz", ""),
                    "composite-purified": ("composite_purified.npz", "_purified"),
                    "composite-assigned": ("composite_assigned.npz", "_assigned"),
                    "composite-assigned-rows": ("composite_assigned_rows.npz",
                                                "_assigned_rows"),
                    "composite-gpi": ("composite_gpi.npz", "_gpi"),
                    "composite-gated": ("composite_gated.npz", "_gated")}

GAP_COLUMNS = ("road", "policy", "exact_reward_per_step", "random_reward_per_step",
               "optimal_reward_per_step", "gap_closed")


@dataclass(frozen=True)
class EvaluateConfig:
    """Settings of ``lanegame evaluate``.

    steps        steps per drive (thesis 4,500)   [steps]
    replicates   drives per policy and road (independent seeds)
    backend      grid | highway | sumo (lanegame.adapters.registry)
    workers      processes for the simulator backends
    seed         master seed of the drives
    calibrated   path of a calibration.json (grid traffic), or None
    composition  the composition settings (lanegame compose)
    nature_table whether each composition also writes its worst case over nature (12
                 exact evaluations per policy)
    traffic      the simulators' traffic mode, MODE[:key=value,...] (lanegame.adapters.traffic)
    """

    steps: int = 4500
    replicates: int = 20
    backend: str = "grid"
    workers: int = 1
    seed: int = 0
    calibrated: str | None = None
    composition: CompositionConfig = field(default_factory=CompositionConfig)
    nature_table: bool = True
    traffic: str = "thesis"


def _ci95(x: np.ndarray) -> float:
    n = x.shape[0]
    return float(1.96 * x.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")


def metrics_from_records(records: list) -> dict:
    """Monte Carlo columns from a list of :class:`lanegame.grid.Records` (fields (steps, E));
    every episode column is one replicate."""
    terrain = np.concatenate([r.terrain for r in records], axis=1).astype(float)
    collision = np.concatenate([r.collision for r in records], axis=1).astype(bool)
    off = off_paved(terrain).mean(axis=0)
    coll = collision.mean(axis=0)
    reward = step_reward(terrain, collision).mean(axis=0)
    return {"steps": int(terrain.shape[0]), "replicates": int(terrain.shape[1]),
            "off_paved_rate": float(off.mean()), "off_paved_ci95": _ci95(off),
            "collision_rate": float(coll.mean()), "collision_ci95": _ci95(coll),
            "reward_per_step": float(reward.mean()), "reward_ci95": _ci95(reward)}


def _seeds(seed: int, road: str, policy: str, n: int) -> list[int]:
    """Replicate seeds of one (road, policy), stable across runs and orderings."""
    key = zlib.crc32(f"{road}\0{policy}".encode())
    return np.random.default_rng([seed, key]).integers(0, 2**31 - 1, size=n).tolist()


def _load_matching(path: Path, digest: str, want: dict, rows: int) -> Policy | None:
    try:
        pol = Policy.load(path)
    except (OSError, ValueError, KeyError):
        return None
    ok = (pol.meta.get("basis_hash") == digest and pol.meta.get("config") == want
          and pol.table.shape[2] == rows)
    return pol if ok else None


def _calibrated_road(road: Road, calibrated) -> Road:
    """``road`` with the traffic of ``calibrated`` (a calibration.json), or ``road`` itself."""
    return calibrated_road(road, calibrated) if calibrated else road


def composite_names(cfg: EvaluateConfig) -> list[str]:
    """The composites composed for ``cfg``: :data:`COMPOSITES`, and the per-row assignment
    when the composition asks for it (``--assign-rows``)."""
    names = list(COMPOSITES)
    if cfg.composition.assign_rows:
        names.insert(1, "composite-assigned-rows")
    return names


def composite_policies(road: Road, basis_dir, cfg: EvaluateConfig, out: Path,
                       progress: bool) -> tuple[dict[str, Policy], bool]:
    """The road's composites (:func:`composite_names`): reused from
    ``out/composites/<road>.npz``, ``<road>_purified.npz``, ``<road>_assigned.npz`` (and
    ``<road>_assigned_rows.npz``) when composed from the same basis with the same settings,
    else composed now. Returns ({name: policy}, reused)."""
    _, _, digest = load_basis(basis_dir)
    want = json.loads(json.dumps(asdict(cfg.composition)))
    names = composite_names(cfg)
    paths = {n: out / "composites" / f"{road.name}{COMPOSITE_FILES[n][1]}.npz" for n in names}
    if all(p.exists() for p in paths.values()):
        found = {n: _load_matching(p, digest, want, road.rows) for n, p in paths.items()}
        if all(v is not None for v in found.values()):
            return found, True
    target = prepare_output_dir(out / "compositions" / road.name, "--out")
    s = run_composition(road, basis_dir, None, cfg.composition, target, progress=progress,
                        nature_table=cfg.nature_table)
    # rebuilt as Policy.load rebuilds a saved file (one more normalisation of the rows), so a
    # composite composed now and one reused from `out/composites` are the same to the bit
    found = {n: Policy(p.table, p.name, p.meta) for n, p in
             ((n, s["policies"][n]) for n in names)}
    for n in names:  # the reuse cache (see above)
        found[n].save(paths[n])
    return found, False


def evaluate_road(road: Road, basis_dir, cfg: EvaluateConfig, out: Path,
                  progress: bool = True) -> tuple[list[dict], bool, dict[str, float]]:
    """Rows of :data:`COLUMNS` for the composites, the oracle (``optimal``: the optimal policy
    of the road's own equal-weights reward on the exact model,
    :func:`lanegame.learning.planning.optimal_policy`) and every primitive on ``road``.
    Returns (rows, reused, exact) with ``exact`` the exact long-run reward per step of each
    policy and of ``"random"`` (the thesis 4.3.2 baseline; empty for a simulator backend)."""
    from ..learning.apprenticeship import random_policy
    from ..learning.planning import optimal_policy

    names, basis, _ = load_basis(basis_dir)
    comps, reused = composite_policies(road, basis_dir, cfg, out, progress)
    driven = _calibrated_road(road, cfg.calibrated)
    backend = get_backend(cfg.backend)
    traffic = road_traffic(cfg, road)
    m = RoadModel.from_road(driven)
    optimal = optimal_policy(m, name=f"optimal:{road.name}")
    policies = [*comps.items(), (ORACLE, optimal), *zip(names, basis, strict=True)]
    exact = {k: [math.nan] * len(policies) for k in ("off_paved", "collisions")}
    rewards: dict[str, float] = {}
    if backend.exact:
        lr = long_run_many(m, np.stack([m.table(p) for _, p in policies]
                                       + [m.table(random_policy(m))]))
        exact = {k: lr[k][:-1].tolist() for k in ("off_paved", "collisions")}
        rewards = dict(zip([n for n, _ in policies] + ["random"], lr["reward"].tolist(),
                           strict=True))
    rows = []
    for k, (name, pol) in enumerate(policies):
        recs = backend.drive(driven, pol, cfg.steps, _seeds(cfg.seed, road.name, name,
                                                            cfg.replicates), cfg.workers,
                             traffic.options(cfg.backend))
        row = {"road": road.name, "policy": name, "backend": cfg.backend,
               "traffic": traffic_label(cfg, road)}
        row.update(metrics_from_records(recs))
        row.update(exact_off_paved_rate=exact["off_paved"][k],
                   exact_collision_rate=exact["collisions"][k])
        rows.append({c: row[c] for c in COLUMNS})
    return rows, reused, rewards


def gap_table(metrics: pd.DataFrame, exact: dict[str, dict[str, float]]) -> pd.DataFrame:
    """Each policy's share of the gap between the random policy (thesis 4.3.2) and the
    optimum on each road, from the exact long-run rewards per step ``exact[road][policy]``
    (:func:`evaluate_road`'s third result): ``gap_closed = (reward - random) / (optimal -
    random)`` (1: as good as the optimum, 0: no better than random). Columns
    :data:`GAP_COLUMNS`, in the order of ``metrics``; roads without exact rewards are left
    out."""
    rows = []
    for road, g in metrics.groupby("road", sort=False):
        ex = exact.get(road, {})
        if ORACLE not in ex or "random" not in ex:
            continue
        opt, rnd = ex[ORACLE], ex["random"]
        span = opt - rnd
        for policy in g.policy:
            r = ex.get(policy, math.nan)
            rows.append({"road": road, "policy": policy, "exact_reward_per_step": r,
                         "random_reward_per_step": rnd, "optimal_reward_per_step": opt,
                         "gap_closed": (r - rnd) / span if span > 0 else math.nan})
    return pd.DataFrame(rows, columns=list(GAP_COLUMNS))


def evaluate_roads(roads: list[Road], basis_dir, cfg: EvaluateConfig, out: Path,
                   progress: bool = True) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Every road in turn; returns (metrics, :func:`gap_table`) and writes nothing but the
    compositions (see :func:`write_outputs`)."""
    from tqdm import tqdm

    rows = []
    exact = {}
    bar = tqdm(roads, desc="evaluate roads", unit="road", disable=not progress)
    for road in bar:
        bar.set_postfix_str(road.name)
        r, _, exact[road.name] = evaluate_road(road, basis_dir, cfg, out, progress)
        rows.extend(r)
    metrics = pd.DataFrame(rows, columns=list(COLUMNS))
    return metrics, gap_table(metrics, exact)


# ---------------------------------------------------------------------------------------------
# Thesis tables and figures


def thesis_tables(metrics: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Ours beside the thesis's in the shape of Tables C.1/C.2: one row per policy, for each
    road a column ``<road>`` (ours) and ``<road> thesis``; keys ``c1`` and ``c2``."""
    ref = reference_tables()
    out = {}
    for key, metric in (("c1", "off_paved_rate"), ("c2", "collision_rate")):
        ours = metrics.pivot_table(index="policy", columns="road", values=metric, sort=False)
        roads = list(dict.fromkeys(metrics["road"]))
        policies = list(dict.fromkeys(metrics["policy"]))
        ours = ours.reindex(index=policies, columns=roads)
        t = pd.DataFrame(index=policies)
        for road in roads:
            t[road] = ours[road]
            th = ref[metric]
            t[f"{road} thesis"] = [th.at[p, road] if (p in th.index and road in th.columns)
                                   else math.nan for p in policies]
        t.index.name = "policy"
        out[key] = t
    return out


def is_primitive(policy: str) -> bool:
    """A metrics row of a basis primitive: not a composite and not the oracle."""
    return not str(policy).startswith("composite") and policy != ORACLE


def targets(metrics: pd.DataFrame, composite: str = "composite",
            gaps: pd.DataFrame | None = None) -> dict:
    """The targets computed from ``metrics`` (grid rows): per road whether the composite's
    reward per step is at least every primitive's within its CI (composite mean + its 95%
    half-width >= the best primitive's mean), whether its off-paved rate is the lowest, and
    the thesis's off-paved count from Table C.1. ``composite`` names the row compared
    (``composite``, ``composite-purified``, ``composite-assigned``, ...); the primitives are
    the rows that are neither composites nor the oracle. With ``gaps`` (:func:`gap_table`)
    each road also has the composite's share of the random-to-optimal gap and whether its
    exact long-run reward is at least every primitive's (``exact_reward_ok``)."""
    ref = reference_tables()["off_paved_rate"]
    per_road = []
    for road, g in metrics.groupby("road", sort=False):
        c = g[g.policy == composite].iloc[0]
        prim = g[g.policy.map(is_primitive)]
        best = prim.loc[prim.reward_per_step.idxmax()]
        row = {"road": road,
               "reward_ok": bool(c.reward_per_step + c.reward_ci95 >= best.reward_per_step),
               "composite_reward": c.reward_per_step, "best_primitive": best.policy,
               "best_primitive_reward": best.reward_per_step,
               "margin": float(c.reward_per_step - best.reward_per_step),
               "off_paved_best": bool(c.off_paved_rate < prim.off_paved_rate.min()),
               "exact_reward_ok": None}
        if gaps is not None and len(gaps):
            gr = gaps[gaps.road == road].set_index("policy")
            if composite in gr.index:
                row["gap_closed"] = float(gr.at[composite, "gap_closed"])
                ex = gr.exact_reward_per_step
                row["exact_reward_ok"] = bool(ex[composite] >= ex[[p for p in ex.index
                                                                   if is_primitive(p)]].max()
                                              - 1e-9)
            else:
                row["gap_closed"] = math.nan
        if road in ref.columns:
            row["thesis_off_paved_best"] = bool(ref.at["composite", road] <= ref[road].drop(
                "composite").min())
        per_road.append(row)
    df = pd.DataFrame(per_road)
    return {"table": df, "reward_ok": int(df.reward_ok.sum()), "roads": len(df),
            "off_paved_best": int(df.off_paved_best.sum()),
            "mean_margin": float(df.margin.mean()),
            "thesis_off_paved_best": int(df.get("thesis_off_paved_best",
                                                pd.Series(dtype=bool)).fillna(False).sum()),
            "thesis_roads": int(df.get("thesis_off_paved_best", pd.Series(
                dtype=object)).notna().sum())}


def performance_figure(metrics: pd.DataFrame, metric: str, title: str, ylabel: str) -> bytes:
    """Thesis Figures 4.24 (off-paved) / 4.25 (collisions): every policy per road, roads sorted
    by length, the composite in bold and the primitives' average dashed; the thesis's
    composite and primitive average (Appendix C) in grey for comparison."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..evaluation.figures import png_bytes
    from ..scenarios import load_road

    roads = list(dict.fromkeys(metrics["road"]))
    lengths = {}
    for r in roads:
        try:
            lengths[r] = load_road(r).rows
        except UserError:
            lengths[r] = 0
    roads.sort(key=lambda r: (lengths[r], r))
    t = metrics.pivot_table(index="policy", columns="road", values=metric)[roads]
    fig = Figure(figsize=(9, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x = np.arange(len(roads))
    for p in t.index:
        if not is_primitive(p):
            continue
        ax.plot(x, t.loc[p], marker=".", linewidth=0.8, alpha=0.7, label=p)
    prim = t.drop(index=[p for p in t.index if not is_primitive(p)])
    ax.plot(x, prim.mean(axis=0), "k--", linewidth=1.5, label="primitive average")
    for name, style, width, label in (
            ("composite", "k-o", 2.5, "composite (mixture)"),
            ("composite-purified", "r-^", 1.5, "composite, purified"),
            ("composite-assigned", "b-s", 1.5, "composite, assigned"),
            ("composite-assigned-rows", "c-d", 1.2, "composite, assigned per row"),
            ("composite-gpi", "m-v", 1.5, "composite, GPI per state"),
            ("composite-gated", "y-P", 1.5, "composite, gated per state"),
            (ORACLE, "g:*", 1.5, "optimal (oracle)")):
        if name in t.index:
            ax.plot(x, t.loc[name], style, linewidth=width, label=label)
    ref = reference_tables()[metric]
    have = [r for r in roads if r in ref.columns]
    if have:
        xi = [roads.index(r) for r in have]
        ax.plot(xi, ref.loc["composite", have], color="0.6", marker="s", linewidth=2,
                label="thesis composite")
        ax.plot(xi, ref.drop(index="composite")[have].mean(axis=0), color="0.6",
                linestyle=":", linewidth=1.5, label="thesis primitive average")
    ax.set_xticks(x, roads, rotation=30)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2)
    return png_bytes(fig)


def search_table(metrics: pd.DataFrame, out: Path) -> pd.DataFrame:
    """The cost of each road's assignment searches, from the compositions' manifests in
    ``out/compositions/<road>/``: road, composite, evaluations (exact long-run evaluations),
    sweeps, seconds, reward_per_step (exact), start, start_reward_per_step."""
    rows = []
    for road in dict.fromkeys(metrics.road):
        path = out / "compositions" / str(road) / "manifest.json"
        if not path.is_file():
            continue
        for name, info in json.loads(path.read_text()).get("assignment_search", {}).items():
            rows.append({"road": road, "composite": name,
                         **{k: info[k] for k in ("evaluations", "sweeps", "seconds",
                                                 "reward_per_step", "start",
                                                 "start_reward_per_step")}})
    return pd.DataFrame(rows)


def write_outputs(metrics: pd.DataFrame, out: Path, gaps: pd.DataFrame | None = None) -> dict:
    """metrics.csv/.parquet, table_c1.csv, table_c2.csv, tables.md, the two figures, with
    ``gaps`` gaps.csv (:func:`gap_table`), and assignment_search.csv
    (:func:`search_table`) when the compositions are in ``out/compositions``."""
    atomic_write_text(out / "metrics.csv", metrics.to_csv(index=False))
    if gaps is not None:
        atomic_write_text(out / "gaps.csv", gaps.to_csv(index=False))
    search = search_table(metrics, out)
    if len(search):
        atomic_write_text(out / "assignment_search.csv", search.to_csv(index=False))
    buf = io.BytesIO()
    metrics.to_parquet(buf, index=False)
    atomic_write_bytes(out / "metrics.parquet", buf.getvalue())
    tabs = thesis_tables(metrics)
    for key, t in tabs.items():
        atomic_write_text(out / f"table_{key}.csv", t.to_csv())
    md = ["# Thesis Tables C.1 and C.2 beside lanegame", "",
          ("Table C.1: off-paved steps per step (lower is better); `<road>` ours, "
           "`<road> thesis` the thesis's Appendix C."), "", md_table(tabs["c1"], index=True), "",
          "Table C.2: collisions per step (lower is better).", "",
          md_table(tabs["c2"], index=True), ""]
    atomic_write_text(out / "tables.md", "\n".join(md))
    atomic_write_bytes(out / "figure_4_24.png", performance_figure(
        metrics, "off_paved_rate", "Performance: off-paved rate (thesis Figure 4.24)",
        "off-paved steps per step"))
    atomic_write_bytes(out / "figure_4_25.png", performance_figure(
        metrics, "collision_rate", "Performance: collisions (thesis Figure 4.25)",
        "collisions per step"))
    return tabs


def batch_evaluate(road, backend: str, basis_dir, work, rng: np.random.Generator,
                   calibrated=None, steps: int = 4500, replicates: int = 20,
                   traffic: str = "thesis", **settings) -> list[dict]:
    """For ``lanegame batch``: compose on ``road`` (name, path or Road) with the basis in
    ``basis_dir`` (reusing ``work/composites``) and return the rows of :data:`COLUMNS` for
    ``backend``. ``settings`` may hold composition settings (``iterations``, ``values``,
    ``nature``, ``solver``, ``refresh_every``)."""
    if isinstance(road, str):
        road = resolve_roads([road])[0]
    comp_fields = set(CompositionConfig.__dataclass_fields__)
    unknown = set(settings) - comp_fields
    if unknown:
        raise UserError(f"evaluate settings: unknown {', '.join(sorted(unknown))}")
    comp = replace(CompositionConfig(), **settings)
    cfg = EvaluateConfig(int(steps), int(replicates), backend, 1,
                         int(rng.integers(0, 2**31 - 1)),
                         None if calibrated is None else str(calibrated), comp,
                         traffic=str(traffic))
    out = prepare_output_dir(work, "work")
    rows, _, _ = evaluate_road(road, basis_dir, cfg, out, progress=False)
    return rows


def check_roads(roads: list[Road], basis_dir, cfg: EvaluateConfig,
                max_memory: int | None = None) -> None:
    """Refuse, before anything is written, a road that the calibration, the basis (its car
    space), the size guard (``max_memory`` bytes; None: half the machine's memory) or the
    traffic mode does not fit: one-line :class:`UserError`."""
    _, basis, _ = load_basis(basis_dir)
    for road in roads:
        _calibrated_road(road, cfg.calibrated)
        _check_fit(road, basis, basis_dir)
        check_size(road, limit=max_memory)
        road_traffic(cfg, road)  # and the traffic mode every road's simulator


def render_composites(roads: list[Road], cfg: EvaluateConfig, out: Path, render_dir: Path,
                      steps: int = 60) -> None:
    """Save a few PNG frames of each road's composite (composed above, in
    ``out/composites``) driving ``steps`` steps in highway-env, into ``render_dir/<road>/``."""
    from ..adapters.highway import render_drive

    for road in roads:
        policy = Policy.load(out / "composites" / f"{road.name}.npz")
        target = prepare_output_dir(render_dir / road.name, "--render")
        paths = render_drive(_calibrated_road(road, cfg.calibrated), policy,
                             min(steps, cfg.steps), cfg.seed, target)
        print(f"rendered {len(paths)} frames of {road.name} into {render_dir.name}/{road.name}")


