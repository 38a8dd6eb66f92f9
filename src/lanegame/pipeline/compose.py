"""Phase 2 on one road (thesis Algorithm 3, section 4.4; docs/model.md section 4); run as
``lanegame compose ROAD --basis DIR --out DIR`` (:mod:`lanegame.cli.compose`).

ROAD is a built-in road name or a road file; ``--experiment ID`` runs one of the thesis's 4.4
experiments instead (road and basis subset built in; ``--list-experiments`` lists them).
The basis is a :class:`lanegame.pipeline.values.Basis` (the command reads ``--basis DIR``, a
``lanegame basis`` run, with :func:`lanegame.evaluation.basis_runs.load_basis`); ``--use R1,R2``
restricts it (:meth:`~lanegame.pipeline.values.Basis.subset`). Defaults: counterfactual values,
the thesis's random traffic, exact values, T = 1,000 iterations.

``lanegame compose`` writes into ``--out`` (computed here by :func:`run_composition`, writing
nothing; written by :func:`lanegame.evaluation.runs.write_composition`):

- ``weights.csv``: iteration, region, player (agent|nature), strategy, weight (long format;
  iteration 0 is the uniform start, T the final weights);
- ``game_values.csv``: iteration, region, game_value (the composite's normalised region value
  against nature's current mixture);
- ``games.csv``: per region the game value of the composition's play, the exact value of the
  final matrix game by linear programming (HiGHS), and multiplicative weights on that matrix;
- ``nature.csv``: exact long-run per-step reward, off-paved and collision rates of the
  composite and every primitive under each of nature's 12 traffic processes, and
  ``worst_case.csv``: each policy's worst process;
- ``composite.npz`` (a :class:`lanegame.grid.Policy` over the road's rows; the thesis's
  per-state mixture), ``composite_purified.npz`` (each region's largest-weight primitive,
  beyond the thesis) and ``composite_assigned.npz`` (beyond the thesis: one primitive per
  region found by an exact search on the road model, started from the best of the purified
  composite and every primitive on the whole road; never worse than either), with
  ``--assign-rows`` also ``composite_assigned_rows.npz`` (the same search with one
  primitive per row); ``assignment.csv``: the primitive of each region (and row);
- ``composite_gpi.npz`` and ``composite_gated.npz`` (beyond the thesis; docs/model.md section
  4.9): generalised policy improvement over the primitives and the region composites, and a
  gate that picks one primitive per state by policy iteration restricted to the primitives'
  own actions; each is at least every primitive and region composite in every state, in the
  discounted criterion of the collision-aware reward (``--collision-weight``, the factor on
  ``no_collision``, doubled while the composite collides more than ``--collision-budget``
  per step; Hedge and the region assignment keep the thesis's equal-weights reward).
  ``gate.npz``: the gate ``k`` (C, L, N), GPI's member per state, and
  the long-run occupancy of each cell split by who drives there; ``gate.csv``: per region
  and primitive (or library member) the share of states and of long-run occupancy;
- ``manifest.json`` (the search's cost under ``assignment_search``: exact evaluations,
  rounds (``sweeps``), seconds; the state-level composites' under ``state_composition``:
  seconds, exact evaluations, peak traced memory, the measured discounted guarantee margin,
  the exact long-run reward per step);
- ``figure.png`` in the style of thesis Figures 4.12-4.22: (a) terrain, (b) game value per
  region against iteration, (c) lane usage and collisions per region, (d) final weights,
  and beyond the thesis (e) which primitive the gate drives where along the road.
"""

from __future__ import annotations

import time
from dataclasses import asdict

import numpy as np
import pandas as pd

from ..adapters.registry import backend_names
from ..errors import SettingError, UserError
from ..grid.model import RoadModel
from ..grid.operators import limit_blas_threads, long_run_tally
from ..grid.size import configurations
from ..grid.space import Policy
from ..learning.composition import (
    CompositionConfig,
    CompositionResult,
    action_blocks,
    assign_primitives,
    compose,
    long_run_blocks,
    nature_processes,
)
from ..learning.planning import COLLISION_BUDGET, COLLISION_WEIGHT
from ..learning.state_composition import (
    StateCompositionConfig,
    gate_occupancy,
    gate_shares,
    region_preference,
    state_compositions,
)
from ..scenarios import Road
from .results import EXPERIMENTS, Experiment, RoadComposition
from .values import Basis

__all__ = [
    "EXPERIMENTS",
    "STATE_COMPOSITES",
    "Experiment",
    "check_fit",
    "check_plan",
    "gate_arrays",
    "get_experiment",
    "region_usage",
    "road_plan",
    "run_composition",
    "state_inputs",
    "state_level",
    "weights_table",
    "worst_case_table",
    "worst_cases",
]

VALUES_FROM = backend_names("drive")  # any registered backend can drive Monte Carlo values


def get_experiment(exp_id: str) -> Experiment:
    for e in EXPERIMENTS:
        if e.id == exp_id:
            return e
    raise SettingError("experiment", f"unknown experiment {exp_id!r} (choose from "
                                   f"{', '.join(e.id for e in EXPERIMENTS)})")


# ---------------------------------------------------------------------------------------------
# The basis and the road


def road_plan(road: Road) -> list[str | None]:
    """The basis road each region of ``road`` is built from: per region (``region_length``
    rows), the thesis suite's basis road (R1..R8) whose terrain it repeats, else None (a
    region of its own; thesis 4.4: the evaluation roads are basis roads in sequence)."""
    from ..scenarios import load_road, load_suite

    D = road.region_length
    basis = [load_road(n) for n in load_suite("thesis").basis]
    plan: list[str | None] = []
    for r in range(road.n_regions):
        region = road.terrain[r * D:(r + 1) * D]
        plan.append(next((b.name for b in basis if b.lanes == road.lanes
                          and b.terrain.shape == region.shape
                          and np.array_equal(b.terrain, region)), None))
    return plan


def check_plan(road: Road, basis: Basis, subset: bool = True) -> None:
    """Refuse composing ``road`` from a basis of the thesis's basis roads (every primitive
    named R1..R8) that lacks a primitive the road's regions are built from
    (:func:`road_plan`): road6 (R3 -> R4 -> R1) from a basis without R1 would be composed
    from the other primitives without a word. One-line :class:`SettingError` of ``basis``
    naming the missing primitive(s); with ``subset`` it points to ``use`` (compose's way to
    compose from a subset knowingly; ``evaluate`` has none)."""
    from ..scenarios import load_suite

    names = basis.names
    if not set(names) <= set(load_suite("thesis").basis):
        return  # a basis of the user's own roads: their plan is not known here
    plan = road_plan(road)
    missing = [n for n in dict.fromkeys(p for p in plan if p is not None) if n not in names]
    if missing:
        where = ", ".join(f"region {i + 1} is {p}" for i, p in enumerate(plan) if p in missing)
        raise SettingError("basis", f"has no {', '.join(missing)} (policies/"
                                    f"{missing[0]}.npz), a primitive {road.name} needs "
                                    f"({where}; its plan: "
                                    f"{' -> '.join(p or '?' for p in plan)}); learn it"
                                    + (", or name the primitives to compose from with `use`"
                                       if subset else " into the basis, or give a basis that "
                                       "has it"),
                           basis.source or None)


def check_fit(road: Road, basis: Basis) -> None:
    """Every primitive's table fits ``road`` (lanes, region length, car configurations),
    from arithmetic alone: checked before any model of the road is built. One-line
    :class:`UserError` led by the basis's source."""
    basis_dir = basis.source or "basis"
    policies = basis.policies
    for p in policies:
        if p.table.shape[1] != road.lanes:
            raise UserError(f"{basis_dir}: --basis: policy {p.name} is for {p.table.shape[1]} "
                            f"lanes; road {road.name} ({road.source}) has {road.lanes}")
    C = configurations(road.lanes, road.region_length)
    for p in policies:
        t = p.table
        if t.shape[:2] != (C, road.lanes) or t.shape[2] != road.region_length:
            raise UserError(f"{basis_dir}: --basis: policy {p.name} table {t.shape} does not fit "
                            f"road {road.name} ({C} configs, {road.lanes} lanes, region length "
                            f"{road.region_length})")


# ---------------------------------------------------------------------------------------------
# Exact summaries of a road policy


def region_usage(model: RoadModel, table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Long-run lane usage (R, L) (share of a region's steps ending in each lane) and
    collisions per step (R,) in each region, exact (thesis Figures 4.12-4.22 (c);
    docs/model.md section 5.3)."""
    t = long_run_tally(model, model.blocks(table)[..., None], tol=1e-13, max_laps=100_000)
    D, R, L = model.region_length, model.n_regions, model.lanes
    lanes = t.mass[..., 0].reshape(R, D, L).sum(axis=1)  # by region and ending lane
    coll = t.collisions[..., 0].reshape(R, D * L).sum(axis=1)
    mass = lanes.sum(axis=1, keepdims=True)
    return lanes / mass, coll / mass[:, 0]


def worst_case_table(road: Road, policies: list[Policy], names: list[str]) -> pd.DataFrame:
    """Exact long-run per-step rates of each policy under each of nature's 12 processes
    (:func:`lanegame.learning.composition.nature_processes`): columns policy, process,
    spawn_probability, lane_weights, reward_per_step, off_paved_rate, collision_rate."""
    rows = []
    blocks = None  # the policies' action blocks (N, 3, C, L, m): the same for every process
    for pr in nature_processes(road.lanes):
        m = RoadModel.from_road(road, spawn_probability=pr.spawn_probability,
                                lane_weights=np.array(pr.lane_weights))
        if blocks is None:
            blocks = action_blocks(np.stack([m.table(p) for p in policies], axis=3), 2)
        lr = long_run_blocks(m, blocks)
        for i, name in enumerate(names):
            rows.append({"policy": name, "process": pr.name,
                         "spawn_probability": pr.spawn_probability,
                         "lane_weights": " ".join(f"{w:.3f}" for w in pr.lane_weights),
                         "reward_per_step": float(lr["reward"][i]),
                         "off_paved_rate": float(lr["off_paved"][i]),
                         "collision_rate": float(lr["collisions"][i])})
    return pd.DataFrame(rows)


def worst_cases(table: pd.DataFrame) -> pd.DataFrame:
    """Each policy's worst process by reward per step (one row per policy, input order)."""
    idx = table.groupby("policy", sort=False)["reward_per_step"].idxmin()
    return table.loc[idx.to_numpy(), ["policy", "process", "reward_per_step", "off_paved_rate",
                                  "collision_rate"]].reset_index(drop=True)


# ---------------------------------------------------------------------------------------------
# Running


def _sampler(values_from: str, workers: int = 1):
    """Monte Carlo sampler for ``--values-from``: None (the grid simulator inside the
    composition) or a backend of :mod:`lanegame.adapters.registry`."""
    if values_from == "grid":
        return None
    from ..adapters.registry import get_backend

    backend = get_backend(values_from, "values_from")

    def sample(road, policy, episodes, steps, seed):
        from ..grid.simulator import Records

        seeds = [seed * 1009 + e for e in range(episodes)]
        recs = backend.drive(road, policy, steps, seeds, workers)
        fields = Records.__dataclass_fields__
        return Records(**{f: np.concatenate([getattr(r, f) for r in recs], axis=1)
                          for f in fields})

    return sample


def run_composition(road: Road, basis: Basis, cfg: CompositionConfig,
                    values_from: str = "grid", progress: bool = True, label: str | None = None,
                    nature_table: bool = True) -> RoadComposition:
    """Compose ``road`` from the primitives of ``basis`` (all of them, in its order; a subset
    is :meth:`Basis.subset`): every output of ``lanegame compose`` (module docstring) in
    memory, written by :func:`lanegame.evaluation.runs.write_composition`; ``label`` is the
    figure's title. Reads and writes nothing. BLAS runs single-threaded meanwhile
    (:func:`lanegame.grid.operators.limit_blas_threads`)."""
    with limit_blas_threads():
        return _run_composition(road, basis, cfg, values_from, progress, label, nature_table)


def weights_table(res: CompositionResult, names: list[str], regions: int) -> pd.DataFrame:
    """weights.csv (long format): iteration, region, player (agent|nature), strategy,
    weight; iteration 0 is the uniform start, T the final weights."""
    T, R, n = res.weights.shape[0] - 1, regions, len(names)
    it = np.arange(T + 1)
    wrows = pd.DataFrame({
        "iteration": np.repeat(it, R * n), "region": np.tile(np.repeat(np.arange(1, R + 1), n),
                                                             T + 1),
        "player": "agent", "strategy": np.tile(names, (T + 1) * R),
        "weight": res.weights.reshape(-1)})
    if len(res.processes) > 1:
        M = len(res.processes)
        pnames = [p.name for p in res.processes]
        nrows = pd.DataFrame({
            "iteration": np.repeat(it, R * M),
            "region": np.tile(np.repeat(np.arange(1, R + 1), M), T + 1),
            "player": "nature", "strategy": np.tile(pnames, (T + 1) * R),
            "weight": res.nature_weights.reshape(-1)})
        wrows = pd.concat([wrows, nrows], ignore_index=True)
    return wrows


def _run_composition(road: Road, primitives: Basis, cfg: CompositionConfig, values_from: str,
                     progress: bool, label: str | None, nature_table: bool) -> RoadComposition:
    started = time.time()
    check_fit(road, primitives)
    names, basis, digest = list(primitives.names), list(primitives.policies), primitives.digest
    res = compose(road, basis, cfg, names=names, progress=progress,
                  sampler=_sampler(values_from))
    T, R = cfg.iterations, road.n_regions
    gv = pd.DataFrame({"iteration": np.repeat(np.arange(1, T + 1), R),
                       "region": np.tile(np.arange(1, R + 1), T),
                       "game_value": res.game_values.reshape(-1)})
    games = pd.DataFrame([{k: v for k, v in g.items() if k != "lp_weights"} | {
        "lp_weights": " ".join(f"{x:.3f}" for x in g["lp_weights"])} for g in res.games])
    # each composite with the metadata its file carries (lanegame.evaluation.runs saves it)
    saved: dict[str, Policy] = {}

    def keep(label: str, pol: Policy, **extra) -> Policy:
        pol.meta.update(road=road.name, basis=names, basis_hash=digest, config=asdict(cfg),
                        values_from=values_from, **extra)
        saved[label] = pol
        return pol

    comp = keep("composite", Policy(res.policy.table, f"composite:{road.name}", {}))
    pur = keep("composite-purified",
               Policy(res.purified(basis).table, f"composite-purified:{road.name}", {}))
    model = RoadModel.from_road(road)
    assigned, search, arows = assignment_search(model, basis, names, res, cfg)
    for pol, _, info in assigned:
        keep(pol.name.split(":")[0], pol, search=info)
    state, state_cost, gate_rows, drive = state_level(model, basis, names, res, assigned[0][0],
                                                      cfg.collision_weight,
                                                      cfg.collision_budget)
    for label_ in STATE_COMPOSITES:
        keep(label_, getattr(state, label_.split("-")[1]),
             state_composition=state_cost[label_])
    usage, coll = region_usage(model, comp.table)
    nat = worst = None
    extra_names = [a[0].name.split(":")[0] for a in assigned] + list(STATE_COMPOSITES)
    if nature_table:
        nat = worst_case_table(road, [comp, pur, *(a[0] for a in assigned), state.gpi,
                                      state.gated, *basis],
                               ["composite", "composite-purified", *extra_names, *names])
        worst = worst_cases(nat)
    return RoadComposition(
        road=road, config=cfg, basis_dir=primitives.source, names=tuple(names),
        basis_hash=digest,
        values_from=values_from, label=label, result=res, composites=saved,
        weights=weights_table(res, names, R), game_values=gv, games=games, assignment=arows,
        gate=gate_rows, gate_arrays=gate_arrays(state, names, drive), nature=nat,
        worst_case=worst, usage=usage, collisions=coll, search=search, state_cost=state_cost,
        composition_seconds=res.seconds, solver_stats=res.extra, started=started,
        seconds=round(time.time() - started, 3))


def assignment_search(model: RoadModel, basis: list[Policy], names: list[str],
                      res: CompositionResult, cfg: CompositionConfig):
    """The exact region-assignment search beside Hedge
    (:func:`lanegame.learning.composition.assign_primitives`), started from the purified
    composition; with ``cfg.assign_rows`` also the per-row search, started from the region
    result. Returns ``(policies, search, table)``: ``[(policy, composite name, cost dict)]``, the
    cost per composite (exact evaluations, sweeps, seconds, exact long-run reward per step,
    start) and the assignment table (composite, segment, first_row, last_row, primitive)."""
    N = model.rows
    found = [("composite-assigned",
              assign_primitives(model, basis, start=res.final_weights.argmax(axis=1)))]
    if cfg.assign_rows:
        found.append(("composite-assigned-rows",
                      assign_primitives(model, basis, 1, start=found[0][1].row_assignment(N))))
    policies, search, rows = [], {}, []
    for label, a in found:
        info = {"evaluations": a.evaluations, "sweeps": a.sweeps,
                "seconds": round(a.seconds, 3), "reward_per_step": a.reward,
                "start": names[int(a.start[4:])] + " everywhere" if a.start.startswith("all:")
                else "purified composite", "start_reward_per_step": a.start_reward,
                "segment_rows": a.segment_rows}
        search[label] = info
        policies.append((a.policy(basis, N, f"{label}:{model.name}"), label, info))
        for k, i in enumerate(a.assignment):
            rows.append({"composite": label, "segment": k + 1,
                         "first_row": k * a.segment_rows + 1,
                         "last_row": (k + 1) * a.segment_rows, "primitive": names[int(i)]})
    return policies, search, pd.DataFrame(rows)


#: The state-level composites (:mod:`lanegame.learning.state_composition`).
STATE_COMPOSITES = ("composite-gpi", "composite-gated")


def state_inputs(res: CompositionResult, assigned: Policy, region_length: int
                 ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The region composites of the GPI library as row assignments (the assigned composite,
    ``assigned.meta["row_assignment"]``, then the purified composite of ``res``) and the
    primitives' preference per region (:func:`lanegame.learning.state_composition.
    region_preference`: the assignment's primitive, then the final Hedge weights)."""
    row_assign = np.asarray(assigned.meta["row_assignment"], dtype=np.int64)
    comps = {"composite-assigned": row_assign,
             "composite-purified": np.repeat(res.final_weights.argmax(axis=1), region_length)}
    return comps, region_preference(res.final_weights, row_assign[::region_length])


def state_level(model: RoadModel, basis: list[Policy], names: list[str],
                res: CompositionResult, assigned: Policy,
                collision_weight: float = COLLISION_WEIGHT,
                collision_budget: float | None = COLLISION_BUDGET):
    """``composite-gpi`` and ``composite-gated`` on ``model``
    (:func:`lanegame.learning.state_composition.state_compositions`) for the collision-aware
    reward: ``collision_weight`` on ``no_collision``, doubled for a composite that collides
    more than ``collision_budget`` per step (docs/model.md section 4.9): the GPI library is
    the assigned composite (``assigned``, its ``meta["row_assignment"]``), the purified
    composite of ``res`` and the primitives; ties go to the region composition's preference
    (the assignment's primitive, then the final Hedge weights). Returns ``(result, cost,
    table, drive)``: the cost per composite for the manifest (seconds, exact evaluations,
    peak traced memory in MB, the measured discounted guarantee, the exact long-run reward
    per step, ...), the gate table (who
    drives in each region: composite, region, first_row, last_row, member, state_share,
    occupancy_share) and ``drive[name]`` (N, L, k) the long-run occupancy of each cell split
    by the member driving there (``gated``: by primitive; ``gpi``: by library member)."""
    import tracemalloc

    comps, pref = state_inputs(res, assigned, model.region_length)
    own_trace = not tracemalloc.is_tracing()
    if own_trace:
        tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    tracemalloc.reset_peak()
    sc = state_compositions(model, basis, comps, pref, names=names,
                            config=StateCompositionConfig(collision_weight=collision_weight,
                                                          collision_budget=collision_budget))
    peak = (tracemalloc.get_traced_memory()[1] - base) / 2**20
    if own_trace:
        tracemalloc.stop()
    t0 = time.perf_counter()
    drive = {"gated": gate_occupancy(model, sc.gate, sc.gated.table, len(names)),
             "gpi": gate_occupancy(model, sc.gpi_member, sc.gpi.table, len(sc.members))}
    rows = [{"composite": "composite-gated", **r}
            for r in gate_shares(model, sc.gate, drive["gated"], names)]
    rows += [{"composite": "composite-gpi", **r}
             for r in gate_shares(model, sc.gpi_member, drive["gpi"], sc.members)]
    lr = long_run_blocks(model, action_blocks(np.stack([sc.gpi.table, sc.gated.table],
                                                       axis=3), 2))["reward"]
    occupancy_seconds = time.perf_counter() - t0
    common = {"library": sc.members, "exact_evaluations": sc.evaluations,
              "collision_budget": collision_budget, "weights_tried": sc.weights_tried,
              "peak_memory_mb": round(peak, 1), "seconds_total": round(sc.seconds["total"], 3),
              "summary_seconds": round(occupancy_seconds, 3),
              "states": int(np.prod(model.shape))}
    cost = {"composite-gpi": {"seconds": round(sc.seconds["gpi"], 3),
                              "reward_per_step": float(lr[0]),
                              "collision_weight": sc.collision_weights["composite-gpi"],
                              "collision_rate": sc.collision_rates["composite-gpi"],
                              "guarantee_margin": sc.guarantee["composite-gpi"],
                              "start_value": sc.start_values["composite-gpi"], **common},
            "composite-gated": {"seconds": round(sc.seconds["gated"], 3),
                                "reward_per_step": float(lr[1]),
                                "collision_weight": sc.collision_weights["composite-gated"],
                                "collision_rate": sc.collision_rates["composite-gated"],
                                "iterations": sc.iterations, "start": sc.gate_start,
                                "guarantee_margin": sc.guarantee["composite-gated"],
                                "start_value": sc.start_values["composite-gated"], **common}}
    return sc, cost, pd.DataFrame(rows), drive


def gate_arrays(sc, names: list[str], drive: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The arrays of ``gate.npz``: ``gate`` (C, L, N) the primitive the gate drives in each
    state (index into ``primitives``), ``gpi_member`` (C, L, N) the library member GPI follows
    (index into ``members``), ``gated_occupancy`` (N, L, n) and ``gpi_occupancy`` (N, L, m)
    the long-run occupancy of each cell split by who drives there."""
    return {"gate": sc.gate.astype(np.int16), "gpi_member": sc.gpi_member.astype(np.int16),
            "primitives": np.array(names), "members": np.array(sc.members),
            "gated_occupancy": drive["gated"], "gpi_occupancy": drive["gpi"]}
