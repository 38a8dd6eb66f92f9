"""The evaluation of thesis section 4.5 / Appendix C (docs/model.md section 5); run as
``lanegame evaluate --basis DIR --out DIR`` (:mod:`lanegame.cli.evaluate`).

For each road (``--roads``: built-in names, suite names or road/suite files; default the
``thesis`` suite, road1..road11) the basis is composed on the road (``lanegame compose``,
:func:`lanegame.pipeline.compose.run_composition`), or a composition handed in is used (the
evaluation layer reads the one already in ``DIR`` when it was composed from the same basis
files (SHA-256) with the same settings: :func:`lanegame.evaluation.runs.reusable_composition`).
The composites (``composite-assigned``: the exact region-assignment search, first because it is
never below a primitive on the grid; ``composite-gpi`` and ``composite-gated``: state-level
composites of the primitives, docs/model.md section 4.9; ``composite``: the thesis's
per-state mixture; ``composite-purified``; with ``--assign-rows`` also
``composite-assigned-rows``), the oracle
``optimal`` (the optimal policy of the road's own reward on the exact model, with the
composition's collision weight, docs/model.md section 4.9: the ceiling, not a learner) and
every primitive then drive the road for ``--steps`` steps,
``--replicates`` times, on ``--backend`` (:mod:`lanegame.adapters.registry`;
``--calibrated FILE`` runs the grid with the traffic of a ``lanegame calibrate`` result).

:func:`evaluate_roads` returns a :class:`lanegame.pipeline.results.EvaluationResult` and writes
nothing; :func:`lanegame.evaluation.runs.write_evaluation` writes ``DIR/metrics.csv`` and
``metrics.parquet`` with the columns of :data:`COLUMNS`:
per replicate the off-paved rate (steps ending on a cell with terrain <= 0, per step; the
thesis's "accuracy"), the collision rate and the reward per step (the features summed with
equal weights), their means over replicates with normal 95% half-widths, and beside them the
exact long-run rates and reward of the grid's road model (grid backend; NaN for a simulator).
``gaps.csv``: each policy's share of the gap between the random policy (thesis 4.3.2) and the
equal-weights optimum, ``(reward - random) / (optimal - random)`` from the exact long-run
equal-weights rewards, beside its exact rates, the demonstrator's (``expert``, the thesis's
heuristic, driven on every road as the yardstick and never shown to the composition) and
its verdict against it (docs/model.md section 5.6); ``front.csv``: each grid road's exact
front of (off-paved, collisions) (:mod:`lanegame.pipeline.front`, section 5.7);
``assignment_search.csv``: the cost of each road's assignment search (exact evaluations,
sweeps, seconds); the thesis's Tables C.1 and C.2 beside ours and Figures 4.24 and 4.25.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

import numpy as np
import pandas as pd

from ..adapters.registry import get_backend
from ..errors import SettingError
from ..grid.model import RoadModel
from ..grid.size import check_size
from ..grid.space import Policy, step_reward
from ..learning.composition import long_run_many
from ..road import off_paved
from ..scenarios import Road
from ..seeds import replicate_seeds
from ..stats import t_half
from .calibrate import calibrated_road
from .compose import check_fit, check_plan, run_composition
from .results import EvaluateConfig, EvaluationResult, RoadComposition
from .roles import EXPERT, ORACLE
from .traffic import (
    road_traffic,
    traffic_label,
)
from .values import Basis, Calibration
from .verdicts import evaluation_verdicts

__all__ = ["CEILING", "COLUMNS", "COMPOSITES", "GAP_COLUMNS",
           "REPLICATE_COLUMNS", "EvaluateConfig", "check_roads", "combine", "composite_names",
           "composite_policies", "driven_road", "evaluate_road", "evaluate_roads", "gap_table",
           "metrics_from_records", "metrics_from_replicates", "policy_count",
           "replicate_rows", "search_rows"]

COLUMNS = (
    "road", "policy", "backend", "traffic", "steps", "replicates", "off_paved_rate",
    "off_paved_ci95",
    "collision_rate", "collision_ci95", "reward_per_step", "reward_ci95",
    "exact_off_paved_rate", "exact_collision_rate", "exact_reward_per_step",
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

#: The key of ``exact[road]`` holding the best equal-weights reward per step on the road
#: (the equal-weights optimum): the top of ``gap_closed``'s span, whatever the oracle's
#: collision weight.
CEILING = "ceiling"

GAP_COLUMNS = ("road", "policy", "exact_reward_per_step", "random_reward_per_step",
               "optimal_reward_per_step", "gap_closed",
               # beside each score its exact rates, the demonstrator's, the verdict against it
               # (docs/model.md section 5.6) and the distance from the road's front (5.7)
               "off_paved_rate", "collision_rate", "expert_off_paved", "expert_collisions",
               "as_good_as_expert", "expert_game_value", "front_excess")


def replicate_rates(records: list) -> dict[str, Any]:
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


def driven_road(road: Road, calibration: Calibration | None) -> Road:
    """``road`` with the traffic of ``calibration`` (:func:`lanegame.pipeline.calibrate.
    calibrated_road`), or ``road`` itself without one."""
    return road if calibration is None else calibrated_road(road, calibration)


def composite_names(cfg: EvaluateConfig) -> list[str]:
    """The composites composed for ``cfg``: :data:`COMPOSITES`, and the per-row assignment
    when the composition asks for it (``--assign-rows``)."""
    names = list(COMPOSITES)
    if cfg.composition.assign_rows:
        names.insert(1, "composite-assigned-rows")
    return names


def policy_count(cfg: EvaluateConfig, basis_size: int) -> int:
    """The policies evaluated per road: the basis, the composites (:func:`composite_names`),
    the optimum (:data:`ORACLE`) and the demonstrator (:data:`EXPERT`)."""
    return basis_size + len(composite_names(cfg)) + 2


def composite_policies(road: Road, basis: Basis, cfg: EvaluateConfig,
                       given: RoadComposition | None = None, progress: bool = True
                       ) -> tuple[dict[str, Policy], RoadComposition]:
    """The road's composites (:func:`composite_names`) from ``given`` (a composition handed
    in, e.g. read back from a run directory), else composed now from ``basis``
    (:func:`lanegame.pipeline.compose.run_composition`, writing nothing). Returns
    ({name: policy}, the composition)."""
    if given is None:
        given = run_composition(road, basis, cfg.composition, progress=progress,
                                nature_table=cfg.nature_table)
    return {n: given.composites[n] for n in composite_names(cfg)}, given


def evaluate_road(road: Road, basis: Basis, cfg: EvaluateConfig,
                  calibration: Calibration | None = None,
                  given: RoadComposition | None = None, progress: bool = True
                  ) -> EvaluationResult:
    """The composites (of ``given``, or composed now: :func:`composite_policies`), the oracle
    (``optimal``: the optimal policy of the road's own reward on the exact model with the
    composition's collision weight and budget,
    :func:`lanegame.learning.planning.safe_optimal_policy`)
    and every primitive driven on
    ``road``: an :class:`~lanegame.pipeline.results.EvaluationResult` of one road (metrics
    rows of :data:`COLUMNS`, the drives' rows of :data:`REPLICATE_COLUMNS` they are computed
    from, ``exact[road]`` the exact long-run reward per step of each policy, of
    ``"random"``, the thesis 4.3.2 baseline, and of :data:`CEILING`, the equal-weights
    optimum; empty for a simulator backend). Writes nothing.
    Every policy is driven with the same replicate seeds
    (:func:`lanegame.seeds.replicate_seeds` of the seed, the road and the traffic: common
    random numbers). The grid with a ``calibration`` drives the road with its traffic
    (:func:`driven_road`) and also gets the exact
    expectation of a drive of ``cfg.steps`` steps (``horizon_*``,
    :meth:`lanegame.grid.RoadModel.finite_horizon`), what the simulator's drives are tested
    against (docs/model.md section 9)."""
    from ..grid.simulator import expert_policy
    from ..learning.apprenticeship import random_policy
    from ..learning.planning import optimal_policy, safe_optimal_policy

    started = time.time()
    # the composition first: it is made from the basis alone, before the demonstrator of this
    # road exists (docs/model.md section 5.6; a test makes the expert's constructor raise here)
    comps, composition = composite_policies(road, basis, cfg, given, progress)
    driven = driven_road(road, calibration)
    backend = get_backend(cfg.backend)
    traffic = road_traffic(cfg, road, calibration)
    m = RoadModel.from_road(driven)
    optimal = safe_optimal_policy(m, cfg.composition.collision_weight,
                                  cfg.composition.collision_budget, name=f"optimal:{road.name}")
    expert = expert_policy(driven.terrain, driven.region_length, name=EXPERT)
    policies = [*comps.items(), (ORACLE, optimal), (EXPERT, expert),
                *zip(basis.names, basis.policies, strict=True)]
    exact = {k: [math.nan] * len(policies) for k in ("off_paved", "collisions", "reward")}
    rewards: dict[str, float] = {}
    if backend.exact:
        # gap_closed's ceiling is the equal-weights optimum: the oracle itself at weight 1
        ceiling = ([] if optimal.meta["collision_weight"] == 1.0
                   else [optimal_policy(m, collision_weight=1.0).table])
        lr = long_run_many(m, np.stack([m.table(p) for _, p in policies]
                                       + [m.table(random_policy(m)), *ceiling]))
        n = len(policies)
        exact = {k: lr[k][:n].tolist() for k in ("off_paved", "collisions", "reward")}
        rewards = dict(zip([n for n, _ in policies] + ["random"], lr["reward"][:n + 1].tolist(),
                           strict=True))
        rewards[CEILING] = float(lr["reward"][-1]) if ceiling else rewards[ORACLE]
    label = traffic_label(cfg, road, calibration)
    seeds = replicate_seeds(cfg.seed, road.name, label, cfg.replicates)
    rows, reps = [], []
    from tqdm import tqdm

    # a bar that moves per policy driven (a long drive is many policies' drives)
    for k, (name, pol) in enumerate(tqdm(policies, desc=f"drive {road.name}", unit="policy",
                                         leave=False, disable=not progress)):
        recs = backend.drive(driven, pol, cfg.steps, seeds, cfg.workers,
                             backend.options(traffic))
        labels = {"road": road.name, "policy": name, "backend": cfg.backend, "traffic": label}
        drives = replicate_rows(recs, seeds, **labels)
        reps.extend(drives)
        # the summary columns are computed from the replicates' rows
        row: dict[str, object] = dict(labels)
        row.update(_summary(drives[0]["steps"], {c: [d[c] for d in drives] for c in RATES}))
        row.update(exact_off_paved_rate=exact["off_paved"][k],
                   exact_collision_rate=exact["collisions"][k],
                   exact_reward_per_step=exact["reward"][k])
        row.update(horizon_rates(m, pol, cfg.steps) if backend.exact and calibration is not None
                   else dict.fromkeys(HORIZON, math.nan))
        rows.append({c: row[c] for c in COLUMNS})
    metrics = pd.DataFrame(rows, columns=list(COLUMNS))
    front = road_front(m, road.name) if backend.exact and cfg.front else empty_front()
    return EvaluationResult(
        config=cfg, roads=(road.name,), basis_dir=basis.source, basis_hash=basis.digest,
        metrics=metrics, replicates=pd.DataFrame(reps, columns=list(REPLICATE_COLUMNS)),
        gaps=gap_table(metrics, {road.name: rewards}, front, cfg),
        search=search_rows(road.name, composition), exact={road.name: rewards},
        composites={road.name: comps}, compositions={road.name: composition},
        reused=(road.name,) if given is not None else (), seed=cfg.seed, started=started,
        front=front)


def empty_front() -> pd.DataFrame:
    """front.csv with no rows (:data:`lanegame.pipeline.front.FRONT_COLUMNS`)."""
    from .front import FRONT_COLUMNS

    return pd.DataFrame(columns=list(FRONT_COLUMNS))


def road_front(model: RoadModel, name: str) -> pd.DataFrame:
    """The rows of front.csv for one road: the corners of its exact front of (off-paved,
    collisions) (:func:`lanegame.pipeline.front.exact_front`; docs/model.md section 5.7)."""
    from .front import exact_front

    t = exact_front(model).table()
    t["road"] = name
    return t


def search_rows(road: str, composition: RoadComposition) -> pd.DataFrame:
    """The cost of the road's assignment searches (assignment_search.csv): road, composite,
    evaluations (exact long-run evaluations), sweeps, seconds, reward_per_step (exact),
    start, start_reward_per_step."""
    return pd.DataFrame([{"road": road, "composite": name,
                          **{k: info[k] for k in ("evaluations", "sweeps", "seconds",
                                                  "reward_per_step", "start",
                                                  "start_reward_per_step")}}
                         for name, info in composition.search.items()])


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


def gap_table(metrics: pd.DataFrame, exact: dict[str, dict[str, float]],
              front: pd.DataFrame | None = None, cfg: EvaluateConfig | None = None
              ) -> pd.DataFrame:
    """Each policy's share of the gap between the random policy (thesis 4.3.2) and the
    equal-weights optimum on each road, from the exact long-run rewards per step
    ``exact[road][policy]`` (:func:`evaluate_road`'s third result; the optimum is
    ``exact[road][CEILING]``, else the oracle's): ``gap_closed = (reward - random) /
    (optimal - random)`` in the equal-weights reward (1: as good as the equal-weights
    optimum, 0: no better than random; the collision-aware oracle itself may stay a little
    below 1, docs/model.md section 4.9; ``optimal_reward_per_step`` the equal-weights
    optimum's). Beside it, from the metrics' exact rates (docs/model.md section 5.6): the
    policy's ``off_paved_rate`` and ``collision_rate``, the demonstrator's
    (``expert_off_paved``, ``expert_collisions``: the :data:`EXPERT` row),
    ``as_good_as_expert`` (off-paved <= the expert's + ``cfg.off_paved_tolerance`` and
    collisions <= the expert's + ``cfg.collision_tolerance``) and ``expert_game_value``, the
    apprenticeship game's value against the expert on the two criteria:
    ``min(expert_off_paved - off_paved_rate, expert_collisions - collision_rate)``, the worse
    of the two differences (positive: better than the demonstrator in both; negative: worse
    by that much in the worse one). With ``front`` (front.csv rows) also ``front_excess``,
    the extra off-paved rate over the front at the policy's own collision rate (section 5.7).
    Columns :data:`GAP_COLUMNS`, in the order of ``metrics``; roads without exact rewards are
    left out."""
    from .front import excess_from_corners

    cfg = cfg or EvaluateConfig()
    rows = []
    for road, g in metrics.groupby("road", sort=False):
        ex = exact.get(str(road), {})
        if ORACLE not in ex or "random" not in ex:
            continue
        opt, rnd = ex.get(CEILING, ex[ORACLE]), ex["random"]
        span = opt - rnd
        idx = {str(p): i for i, p in enumerate(g.policy)}
        arr = g[["exact_off_paved_rate", "exact_collision_rate"]].to_numpy(dtype=float)
        e_off, e_coll = arr[idx[EXPERT]] if EXPERT in idx else (math.nan, math.nan)
        corners = (front[front.road == road] if front is not None and len(front)
                   else None)
        for policy in g.policy:
            r = ex.get(policy, math.nan)
            off, coll = (float(v) for v in arr[idx[str(policy)]])
            known = math.isfinite(e_off) and math.isfinite(off)
            rows.append({"road": road, "policy": policy, "exact_reward_per_step": r,
                         "random_reward_per_step": rnd, "optimal_reward_per_step": opt,
                         "gap_closed": (r - rnd) / span if span > 0 else math.nan,
                         "off_paved_rate": off, "collision_rate": coll,
                         "expert_off_paved": e_off, "expert_collisions": e_coll,
                         "as_good_as_expert": (
                             bool(off <= e_off + cfg.off_paved_tolerance
                                  and coll <= e_coll + cfg.collision_tolerance)
                             if known else None),
                         "expert_game_value": (min(e_off - off, e_coll - coll) if known
                                               else math.nan),
                         "front_excess": (excess_from_corners(corners, off, coll)
                                          if corners is not None and len(corners)
                                          else math.nan)})
    return pd.DataFrame(rows, columns=list(GAP_COLUMNS))


def evaluate_roads(roads: list[Road], basis: Basis, cfg: EvaluateConfig,
                   calibration: Calibration | None = None,
                   given: Mapping[str, RoadComposition] | None = None,
                   progress: bool = True,
                   done: Mapping[str, EvaluationResult] | None = None,
                   finished: Callable[[EvaluationResult], None] | None = None
                   ) -> EvaluationResult:
    """Every road in turn (:func:`evaluate_road`; ``given[road.name]`` a composition handed
    in for that road), combined (:func:`combine`), from the primitives of ``basis`` and, on
    the grid, with the traffic of ``calibration`` (``cfg.calibrated`` is set to its source,
    for the record). Reads and writes nothing
    (:func:`lanegame.evaluation.runs.write_evaluation` writes the result).

    done: roads already evaluated with these settings, by name (an interrupted run's
    checkpoints, :func:`lanegame.evaluation.runs.load_finished_roads`): not driven again.
    finished: called with each road's result as soon as it is evaluated (the caller's
    checkpoint, :func:`lanegame.evaluation.runs.road_checkpointer`)."""
    from tqdm import tqdm

    started = time.time()
    cfg = with_calibration(cfg, calibration)
    done = done or {}
    parts = []
    bar = tqdm(total=len(roads), initial=sum(r.name in done for r in roads),
               desc="evaluate roads", unit="road", disable=not progress)
    for road in roads:
        if road.name in done:
            parts.append(done[road.name])
            continue
        bar.set_postfix_str(road.name)
        part = evaluate_road(road, basis, cfg, calibration, (given or {}).get(road.name),
                             progress)
        if finished is not None:
            finished(part)
        parts.append(part)
        bar.update()
    bar.close()
    return combine(parts, cfg, started)


def combine(parts: list[EvaluationResult], cfg: EvaluateConfig,
            started: float | None = None) -> EvaluationResult:
    """One result of the roads of ``parts`` in their order: the tables concatenated, the gap
    table computed again over them all (:func:`gap_table`)."""
    if not parts:
        raise ValueError("no evaluation to combine")
    metrics = pd.DataFrame([r for p in parts for r in p.metrics.to_dict("records")],
                           columns=list(COLUMNS))
    reps = pd.DataFrame([r for p in parts for r in p.replicates.to_dict("records")],
                        columns=list(REPLICATE_COLUMNS))
    exact = {k: v for p in parts for k, v in p.exact.items()}
    searches = [p.search for p in parts if len(p.search)]
    fronts = [p.front for p in parts if len(p.front)]
    front = pd.concat(fronts, ignore_index=True) if fronts else empty_front()
    gaps = gap_table(metrics, exact, front, cfg)
    return EvaluationResult(
        config=cfg, roads=tuple(r for p in parts for r in p.roads),
        basis_dir=parts[0].basis_dir, basis_hash=parts[0].basis_hash, metrics=metrics,
        replicates=reps, gaps=gaps,
        search=pd.concat(searches, ignore_index=True) if searches else pd.DataFrame(),
        exact=exact, composites={k: v for p in parts for k, v in p.composites.items()},
        compositions={k: v for p in parts for k, v in p.compositions.items()},
        reused=tuple(r for p in parts for r in p.reused), seed=cfg.seed,
        started=parts[0].started if started is None else started, front=front,
        verdicts=evaluation_verdicts(reps, metrics, gaps, cfg))


def with_calibration(cfg: EvaluateConfig, calibration: Calibration | None) -> EvaluateConfig:
    """``cfg`` with ``calibrated`` naming the source of ``calibration`` (the record of where
    the grid's traffic came from); a config that names a calibration none was handed for is
    refused (the pipeline reads no file: :func:`lanegame.evaluation.basis_runs.
    load_calibration` makes the value)."""
    if calibration is None:
        if cfg.calibrated:
            raise SettingError("calibrated", f"{cfg.calibrated}: a calibration named but not "
                                             f"handed in (pass its Calibration value)")
        return cfg
    return replace(cfg, calibrated=calibration.source or "in memory")


def check_roads(roads: list[Road], basis: Basis, cfg: EvaluateConfig,
                calibration: Calibration | None = None,
                max_memory: int | None = None) -> None:
    """Refuse, before anything is written, a road that the calibration, the basis (its car
    space), the size guard (``max_memory`` bytes; None: half the machine's memory) or the
    traffic mode does not fit: one-line :class:`UserError`."""
    for road in roads:
        driven_road(road, calibration)
        check_fit(road, basis)
        check_plan(road, basis, subset=False)  # the basis holds every primitive the road needs
        check_size(road, limit=max_memory)
        road_traffic(cfg, road, calibration)  # and the traffic mode every road's simulator
