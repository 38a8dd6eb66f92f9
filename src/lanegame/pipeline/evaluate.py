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
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..adapters.registry import get_backend
from ..adapters.traffic import DEFAULT_TRAFFIC, Traffic, parse_traffic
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
from ..seeds import replicate_seeds
from ..stats import check_replicates, t_half
from .calibrate import calibrated_road, load_calibration
from .compose import _check_fit, load_basis, run_composition
from .traffic import (
    road_traffic,
    traffic_label,
)

__all__ = ["COLUMNS", "COMPOSITES", "GAP_COLUMNS", "ORACLE", "REPLICATE_COLUMNS",
           "EvaluateConfig", "batch_evaluate", "composite_names", "composite_policies",
           "evaluate_roads", "gap_table", "is_primitive", "load_calibration",
           "metrics_from_records", "metrics_from_replicates", "replicate_rows", "targets",
           "thesis_tables"]

COLUMNS = (
    "road", "policy", "backend", "traffic", "steps", "replicates", "off_paved_rate",
    "off_paved_ci95",
    "collision_rate", "collision_ci95", "reward_per_step", "reward_ci95",
    "exact_off_paved_rate", "exact_collision_rate",
    "horizon_off_paved_rate", "horizon_collision_rate", "horizon_reward_per_step",
)

#: ``replicates.csv``: one row per drive (docs/model.md section 9). ``seed`` is the
#: replicate's seed of :func:`lanegame.seeds.replicate_seed` (the grid drives its replicates
#: as one batch of episodes from replicate 0's seed).
REPLICATE_COLUMNS = ("road", "policy", "backend", "traffic", "replicate", "seed", "steps",
                     "off_paved_rate", "collision_rate", "reward_per_step")

#: The three rates of a drive, per step.
RATES = ("off_paved_rate", "collision_rate", "reward_per_step")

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
    replicates   drives per policy and road, at least 2 (replicate j of every policy meets
                 the same traffic: lanegame.seeds, docs/model.md section 9)
    backend      grid | highway | sumo (lanegame.adapters.registry)
    workers      processes for the simulator backends
    seed         master seed of the drives
    calibrated   path of a calibration.json (grid traffic), or None
    composition  the composition settings (lanegame compose)
    nature_table whether each composition also writes its worst case over nature (12
                 exact evaluations per policy)
    traffic      the simulators' traffic mode, MODE[:key=value,...] (lanegame.adapters.traffic)
    margin       equivalence margin of the paired verdicts (comparisons.csv)  [reward/step]
    """

    steps: int = 4500
    replicates: int = 20
    backend: str = "grid"
    workers: int = 1
    seed: int = 0
    calibrated: str | None = None
    composition: CompositionConfig = field(default_factory=CompositionConfig)
    nature_table: bool = True
    traffic: Traffic = DEFAULT_TRAFFIC
    margin: float = 0.01

    def __post_init__(self):
        check_replicates(self.replicates)
        if not self.margin >= 0:
            raise ValueError(f"margin must be >= 0 (got {self.margin})")


def replicate_rates(records: list) -> dict[str, np.ndarray]:
    """Per-replicate rates of a list of :class:`lanegame.grid.Records` (fields (steps, E);
    every episode column is one replicate): :data:`RATES`, each shape (replicates,), and
    ``steps``."""
    terrain = np.concatenate([r.terrain for r in records], axis=1).astype(float)
    collision = np.concatenate([r.collision for r in records], axis=1).astype(bool)
    return {"steps": int(terrain.shape[0]),
            "off_paved_rate": off_paved(terrain).mean(axis=0),
            "collision_rate": collision.mean(axis=0),
            "reward_per_step": step_reward(terrain, collision).mean(axis=0)}


def _summary(steps: int, rates: dict) -> dict:
    """Means and Student-t 95% half-widths (:func:`lanegame.stats.t_half`) of per-replicate
    rates."""
    off, coll, rew = (np.asarray(rates[k], dtype=float) for k in RATES)
    return {"steps": int(steps), "replicates": int(off.size),
            "off_paved_rate": float(off.mean()), "off_paved_ci95": t_half(off),
            "collision_rate": float(coll.mean()), "collision_ci95": t_half(coll),
            "reward_per_step": float(rew.mean()), "reward_ci95": t_half(rew)}


def metrics_from_records(records: list) -> dict:
    """Monte Carlo columns from a list of :class:`lanegame.grid.Records` (fields (steps, E));
    every episode column is one replicate: the rates' means and their Student-t 95%
    half-widths ``t_{0.975, n-1} sd / sqrt(n)`` (NaN for one replicate)."""
    r = replicate_rates(records)
    return _summary(r["steps"], r)


def replicate_rows(records: list, seeds, **labels) -> list[dict]:
    """Rows of :data:`REPLICATE_COLUMNS` for the drives in ``records``; ``labels`` gives
    ``road``, ``policy``, ``backend`` and ``traffic``; ``seeds`` one per replicate."""
    r = replicate_rates(records)
    n = r["off_paved_rate"].size
    seeds = [int(s) for s in seeds]
    if len(seeds) != n:
        raise ValueError(f"{len(seeds)} seeds for {n} replicates")
    return [{**{k: labels[k] for k in ("road", "policy", "backend", "traffic")},
             "replicate": j, "seed": seeds[j], "steps": r["steps"],
             **{k: float(r[k][j]) for k in RATES}} for j in range(n)]


def metrics_from_replicates(reps: pd.DataFrame) -> pd.DataFrame:
    """The Monte Carlo columns of :data:`COLUMNS` (road, policy, backend, traffic, steps,
    replicates, the rates and their Student-t 95% half-widths) computed from the rows of
    ``replicates.csv`` (:data:`REPLICATE_COLUMNS`), one row per (road, policy, backend,
    traffic) in the order of first appearance."""
    keys = ["road", "policy", "backend", "traffic"]
    rows = []
    for k, g in reps.groupby(keys, sort=False):
        rows.append({**dict(zip(keys, k, strict=True)),
                     **_summary(int(g["steps"].iloc[0]), {c: g[c].to_numpy() for c in RATES})})
    return pd.DataFrame(rows)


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
    target = prepare_output_dir(out / "compositions" / road.name)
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
                  progress: bool = True
                  ) -> tuple[list[dict], bool, dict[str, float], list[dict]]:
    """Rows of :data:`COLUMNS` for the composites, the oracle (``optimal``: the optimal policy
    of the road's own equal-weights reward on the exact model,
    :func:`lanegame.learning.planning.optimal_policy`) and every primitive on ``road``.
    Returns (rows, reused, exact, replicates) with ``exact`` the exact long-run reward per
    step of each policy and of ``"random"`` (the thesis 4.3.2 baseline; empty for a simulator
    backend) and ``replicates`` the rows of :data:`REPLICATE_COLUMNS` the metrics rows are
    computed from. Every policy is driven with the same replicate seeds
    (:func:`lanegame.seeds.replicate_seeds` of the seed, the road and the traffic: common
    random numbers). The grid with a calibration (``cfg.calibrated``) also gets the exact
    expectation of a drive of ``cfg.steps`` steps (``horizon_*``,
    :meth:`lanegame.grid.RoadModel.finite_horizon`), what the simulator's drives are tested
    against (docs/model.md section 9)."""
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
    label = traffic_label(cfg, road)
    seeds = replicate_seeds(cfg.seed, road.name, label, cfg.replicates)
    rows, reps = [], []
    for k, (name, pol) in enumerate(policies):
        recs = backend.drive(driven, pol, cfg.steps, seeds, cfg.workers,
                             backend.options(traffic))
        labels = {"road": road.name, "policy": name, "backend": cfg.backend, "traffic": label}
        drives = replicate_rows(recs, seeds, **labels)
        reps.extend(drives)
        row = dict(labels)  # the summary columns are computed from the replicates' rows
        row.update(_summary(drives[0]["steps"], {c: [d[c] for d in drives] for c in RATES}))
        row.update(exact_off_paved_rate=exact["off_paved"][k],
                   exact_collision_rate=exact["collisions"][k])
        row.update(horizon_rates(m, pol, cfg.steps) if backend.exact and cfg.calibrated
                   else dict.fromkeys(HORIZON, math.nan))
        rows.append({c: row[c] for c in COLUMNS})
    return rows, reused, rewards, reps


#: The exact finite-horizon columns of :data:`COLUMNS`.
HORIZON = ("horizon_off_paved_rate", "horizon_collision_rate", "horizon_reward_per_step")


def horizon_rates(model: RoadModel, policy, steps: int) -> dict[str, float]:
    """The exact expected rates of one drive of ``steps`` steps from the start
    (:meth:`lanegame.grid.RoadModel.finite_horizon`): what the mean of the drives of that
    length estimates, with no Monte Carlo noise. Reward per step: the features summed with
    equal weights (docs/model.md section 5.1)."""
    fh = model.finite_horizon(policy, int(steps))
    return {"horizon_off_paved_rate": float(fh["off_paved"]),
            "horizon_collision_rate": float(fh["collisions"]),
            "horizon_reward_per_step": float(np.sum(fh["rates"]))}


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
                   progress: bool = True) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Every road in turn; returns (metrics, :func:`gap_table`, replicates) and writes nothing
    but the compositions (see :func:`write_outputs`)."""
    from tqdm import tqdm

    rows, reps = [], []
    exact = {}
    bar = tqdm(roads, desc="evaluate roads", unit="road", disable=not progress)
    for road in bar:
        bar.set_postfix_str(road.name)
        r, _, exact[road.name], rp = evaluate_road(road, basis_dir, cfg, out, progress)
        rows.extend(r)
        reps.extend(rp)
    metrics = pd.DataFrame(rows, columns=list(COLUMNS))
    return metrics, gap_table(metrics, exact), pd.DataFrame(reps, columns=list(REPLICATE_COLUMNS))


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
            gaps: pd.DataFrame | None = None, comparisons: pd.DataFrame | None = None) -> dict:
    """The targets computed from ``metrics`` (grid rows): per road whether the composite's
    reward per step is at least the best primitive's, whether its off-paved rate is the
    lowest, and the thesis's off-paved count from Table C.1. ``composite`` names the row
    compared (``composite``, ``composite-purified``, ``composite-assigned``, ...); the
    primitives are the rows that are neither composites nor the oracle.

    With ``comparisons`` (``comparisons.csv``, :func:`lanegame.evaluation.compare.comparisons`)
    ``reward_ok`` is the paired verdict against the best primitive: not ``worse`` (``better``,
    ``tied`` or ``equivalent``); a road without an interval (``undecided``) is neither won nor
    lost (``reward_ok`` None, not counted in ``decided``); ``never_worse`` says that no
    primitive is worse-than after Holm's correction. Without, the unpaired test (composite
    mean + its 95% half-width >= the best primitive's mean). With ``gaps``
    (:func:`gap_table`) each road also has the composite's share of the random-to-optimal gap
    and whether its exact long-run reward is at least every primitive's
    (``exact_reward_ok``)."""
    ref = reference_tables()["off_paved_rate"]
    per_road = []
    for road, g in metrics.groupby("road", sort=False):
        c = g[g.policy == composite].iloc[0]
        prim = g[g.policy.map(is_primitive)]
        best = prim.loc[prim.reward_per_step.idxmax()]
        ok = c.reward_per_step + c.reward_ci95 >= best.reward_per_step
        row = {"road": road,
               "reward_ok": None if math.isnan(c.reward_ci95) else bool(ok),
               "verdict": "", "never_worse": None,
               "composite_reward": c.reward_per_step, "best_primitive": best.policy,
               "best_primitive_reward": best.reward_per_step,
               "margin": float(c.reward_per_step - best.reward_per_step),
               "off_paved_best": bool(c.off_paved_rate < prim.off_paved_rate.min()),
               "exact_reward_ok": None}
        if comparisons is not None and len(comparisons):
            cr = comparisons[(comparisons.road == road) & (comparisons.policy == composite)
                             & (comparisons.backend == c.backend)]
            b = cr[cr["best"].astype(bool)]
            if len(b):
                v = str(b.verdict.iloc[0])
                row.update(verdict=v, best_primitive=b.baseline.iloc[0],
                           reward_ok=None if v == "undecided" else v != "worse",
                           never_worse=None if v == "undecided"
                           else not bool(cr.worse_holm.astype(bool).any()))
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
    decided = df.reward_ok.notna()
    verdicts = df.verdict[df.verdict != ""]
    return {"table": df, "reward_ok": int((df.reward_ok[decided] == True).sum()),  # noqa: E712
            "roads": len(df), "decided": int(decided.sum()),
            "verdicts": {v: int((verdicts == v).sum()) for v in
                         ("better", "equivalent", "tied", "worse", "undecided")},
            "never_worse": int((df.never_worse == True).sum()),  # noqa: E712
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
    from ..evaluation.compare import stat_tables

    write_table(out, "replicates", replicates, parquet=True)
    tabs = stat_tables(replicates, metrics, gaps, margin, margins)
    for name, table in tabs.items():
        if name != "agreement" or len(table):
            write_table(out, name, table)
    return tabs


def write_outputs(metrics: pd.DataFrame, out: Path, gaps: pd.DataFrame | None = None,
                  replicates: pd.DataFrame | None = None, margin: float = 0.01) -> dict:
    """metrics.csv/.parquet, table_c1.csv, table_c2.csv, tables.md, the two figures, with
    ``gaps`` gaps.csv (:func:`gap_table`), with ``replicates`` (rows of
    :data:`REPLICATE_COLUMNS`) replicates.csv/.parquet, comparisons.csv and aggregates.csv
    (:func:`write_stat_tables`, ``margin`` the paired verdicts' equivalence margin), and
    assignment_search.csv (:func:`search_table`) when the compositions are in
    ``out/compositions``."""
    atomic_write_text(out / "metrics.csv", metrics.to_csv(index=False))
    if replicates is not None:
        write_stat_tables(out, replicates, metrics, gaps, margin)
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


def batch_evaluate(road, backend: str, basis_dir, work, seed: int,
                   calibrated=None, steps: int = 4500, replicates: int = 20,
                   traffic: str | Traffic = "thesis", **settings) -> tuple[list[dict], list[dict]]:
    """For ``lanegame batch``: compose on ``road`` (name, path or Road) with the basis in
    ``basis_dir`` (reusing ``work/composites``) and return the rows of :data:`COLUMNS` and of
    :data:`REPLICATE_COLUMNS` for ``backend``, the drives seeded from master ``seed``
    (:mod:`lanegame.seeds`). ``settings`` may hold composition settings (``iterations``,
    ``values``, ``nature``, ``solver``, ``refresh_every``)."""
    if isinstance(road, str):
        road = resolve_roads([road])[0]
    comp_fields = set(CompositionConfig.__dataclass_fields__)
    unknown = set(settings) - comp_fields
    if unknown:
        raise UserError(f"evaluate settings: unknown {', '.join(sorted(unknown))}")
    comp = replace(CompositionConfig(), **settings)
    cfg = EvaluateConfig(int(steps), int(replicates), backend, 1, int(seed),
                         None if calibrated is None else str(calibrated), comp,
                         traffic=parse_traffic(traffic))
    out = prepare_output_dir(work, "work")
    rows, _, _, reps = evaluate_road(road, basis_dir, cfg, out, progress=False)
    return rows, reps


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
        target = prepare_output_dir(render_dir / road.name, "render")
        paths = render_drive(_calibrated_road(road, cfg.calibrated), policy,
                             min(steps, cfg.steps), cfg.seed, target)
        print(f"rendered {len(paths)} frames of {road.name} into {render_dir.name}/{road.name}")


