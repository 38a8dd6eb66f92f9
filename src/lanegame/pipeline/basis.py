"""Phase 1: learn one primitive policy per basis road from the expert's demonstrations
(thesis 4.3, Algorithm 2; docs/model.md section 3); ``lanegame basis`` (:mod:`lanegame.cli.basis`)
computes with :func:`run_basis` and writes with :func:`lanegame.evaluation.basis_runs.write_basis`.

Each road (default: the ``basis`` suite, R1..R8) is learned independently, in a process pool of
``workers`` processes. The expert (thesis 4.3.1) drives ``demos`` demonstrations of ``demo_steps``
steps; their mean discounted feature sums are the ``mu_E`` the learners see (the exact ``mu_E``
of the model is reported beside it). A demonstration set (``demo_set``: a directory written by
``lanegame demos`` / ``lanegame record``, or a Minari dataset id; docs/demonstrations.md) is
learned from instead: ``mu_E`` is the mean of its episodes' discounted feature sums, and a set
whose lanes, region length or observation space differ from the road's, an empty one or one
with actions outside {0, 1, 2} is refused. Learners (``learners``): ``mwal`` (thesis Algorithm
2, best responses ``solver = "exact"`` on the exact model or ``"mc"``, Monte Carlo control,
thesis Algorithm 1), ``lpal`` (one linear program), ``projection`` (Abbeel & Ng) and ``bc``
(behaviour cloning). The random policy (4.3.2) is always evaluated as the baseline.

Nothing here writes: :func:`run_basis` returns a :class:`BasisResult`; the run directory
(policies/, basis.csv, basis.parquet, figures/, manifest.json) is
:mod:`lanegame.evaluation.basis_runs`'s, which also reads it back.

basis.csv columns: game_value = min_i (mu(i) - mu_E(i)) of the apprentice's exact mu against
the estimated mu_E; game_value_true the same against the exact mu_E; lpal_value = v* for the
estimated mu_E; expert_game_value = the expert's exact mu against the estimated mu_E (a lower
bound on v*); max_abs_gap = ``max_i |mu(i) - mu_E(i)|``;
``expert_``/``apprentice_``/``random_`` off_paved, collisions and reward (features summed
with equal weights) are exact long-run per-step rates;
filled_share = the share of states the learned mixture never reaches on its road, which act
as the learner's own iterates mixed with their weights (MWAL's best responses, LPAL's columns,
projection's iterates; behaviour cloning: the demonstrations' frequencies in coarser states),
never at random; seconds = the learner's time plus the road's shared setup (model, demonstrations,
baselines); demo_source = where mu_E came from ("expert on grid", "expert on highway (thesis
traffic)", "set DIR (policy: ...)"). Rows for lpal and bc have iterations 0 and solver "lp" /
"counts".
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from concurrent.futures import as_completed
from dataclasses import dataclass

import numpy as np

from ..adapters.registry import backend_names, get_backend
from ..errors import SettingError, UserError
from ..grid.model import RoadModel
from ..grid.simulator import expert_policy, simulate_road
from ..grid.space import Policy, collision_value, feature_names
from ..learning.hedge import STEP_SIZES
from ..learning.learners import Learner, get_learner, learner_names
from ..learning.planning import SOLVERS
from ..scenarios import Road, resolve_roads
from ..seeds import child_seeds, demo_seed, generator
from ..traffic import DEFAULT_TRAFFIC, Traffic
from ..workers import process_pool
from .calibrate import adapter_module

DEMO_SOURCES = backend_names("demos")  # the registry's backends that drive demonstrations
COLUMNS = (
    "road", "learner", "solver", "iterations", "demos", "game_value", "game_value_true",
    "lpal_value", "expert_game_value", "max_abs_gap",
    "expert_off_paved", "expert_collisions", "expert_reward",
    "apprentice_off_paved", "apprentice_collisions", "apprentice_reward",
    "random_off_paved", "random_collisions", "random_reward", "filled_share", "seconds",
    "demo_source",
)


@dataclass(frozen=True)
class BasisConfig:
    """Settings of one ``lanegame basis`` run.

    learners: learners in order; the first one's policies are DIR/policies/<road>.npz
    solver: MWAL/projection best responses: "exact" (policy iteration) or "mc" (Algorithm 1)
    iterations: MWAL/projection iterations T (thesis 100)
    step_size: MWAL Hedge step: "tuned" (default: Hedge's eta = sqrt(8 ln k / T) over the
        observed gain spread; the apprentice's game value is within 0.02 of the expert's on
        every basis road at T = 100), "thesis" beta = 1/(1+sqrt(2 ln k/T)) (thesis Algorithm
        2; far from converged at T = 100: -1.32 on R3 against the expert's -0.23), or
        "optimistic" (optimistic Hedge with the tuned step)
    demos: expert demonstrations [episodes] (thesis 500)
    demo_set: a demonstration set (a directory written by ``lanegame demos`` / ``record``, or
        a Minari dataset id; :mod:`lanegame.demos`) to learn from instead of driving the
        expert: ``mu_E`` is estimated from its episodes (``demos``, ``demo_steps`` and
        ``demos_from`` are then unused)
    demo_steps: their length [steps]. 2,500 makes the truncated tail of the infinite discounted
        sum ``0.5 gamma^T / (1 - gamma)`` 6e-10 feature units, below LPAL's tolerance; at
        700 it is 0.044 on the no-collision feature, which the max-min game reads as a real
        margin of every learner over the expert
    demos_from: backend that drives the demonstrations: grid, highway or sumo
    demo_traffic: the simulator's traffic mode for them (lanegame.traffic)
    mc_episodes, mc_steps, mc_epsilon, mc_batch: Monte Carlo control (thesis 100, 100, 0.01, 1)
    seed: master seed; road i uses the i-th child of SeedSequence(seed)
    workers: processes
    gamma: discount (thesis 0.99)
    figures: write the PNG figures
    compare_steps: also run MWAL with the other step size; both curves in the game-value plot
    """

    learners: tuple[str, ...] = ("mwal",)
    solver: str = "exact"
    iterations: int = 100
    step_size: str = "tuned"
    demos: int = 500
    demo_steps: int = 2500
    demos_from: str = "grid"
    mc_episodes: int = 100
    mc_steps: int = 100
    mc_epsilon: float = 0.01
    mc_batch: int = 1
    seed: int = 0
    workers: int = 1
    gamma: float = 0.99
    figures: bool = True
    compare_steps: bool = False
    demo_traffic: Traffic = DEFAULT_TRAFFIC
    demo_set: str | None = None


# -- the results (frozen; eq=False: they hold arrays) ---------------------------------------------
@dataclass(frozen=True, eq=False)
class RoadPlot:
    """What a road's figures draw (thesis Figures 4.3-4.11; the game-value curve). Keyed by
    "expert", "apprentice" (the first learner), "random": mu (k,) exact feature expectations;
    lane_share, collisions (L,) per lane in an exact 100-step drive; then mu_E (k,), v*, the
    expert's game value, MWAL's game value per iteration (T,) per step size, Hedge's bound."""

    mu: Mapping[str, np.ndarray]
    lane_share: Mapping[str, np.ndarray]
    collisions: Mapping[str, np.ndarray]
    mu_E: np.ndarray
    lpal_value: float
    expert_game_value: float
    curves: Mapping[str, np.ndarray]
    bound: float


@dataclass(frozen=True, eq=False)
class RoadResult:
    """One basis road learned by every configured learner.

    rows: one basis-table row (:data:`COLUMNS`) per learner, in ``cfg.learners`` order;
    policies: learner -> its stationary policy (C, L, D, 3), named ``<road>:<learner>``, whose
    ``meta`` is what its .npz stores (mu, mu_E, mu_E_true, the learner's game values per
    iteration, ...); mu_E (k,) the demonstrations' mean discounted feature sums; mu_E_true (k,)
    the expert's exact ones; plot: the figures' data (None when read back from a run
    directory, which keeps no figure data)."""

    road: Road
    rows: tuple[dict, ...]
    policies: Mapping[str, Policy]
    mu_E: np.ndarray
    mu_E_true: np.ndarray
    plot: RoadPlot | None = None

    def game_values(self, learner: str) -> np.ndarray:
        """The learner's trace: the game value of its running mixture per iteration (T,);
        empty for lpal and bc."""
        return np.asarray(self.policies[learner].meta.get("game_values", []), dtype=float)


@dataclass(frozen=True, eq=False)
class BasisResult:
    """A basis run: ``results[i]`` is ``roads[i]`` learned under ``config``; ``started`` the
    wall-clock start (``time.time()``), ``seconds`` the wall time of the learning (each row
    holds its road's own ``seconds``)."""

    roads: tuple[Road, ...]
    config: BasisConfig
    results: tuple[RoadResult, ...]
    started: float = 0.0
    seconds: float = 0.0

    def table(self):
        """The basis table (pandas, :data:`COLUMNS`; road by road, learner by learner)."""
        import pandas as pd

        return pd.DataFrame([row for res in self.results for row in res.rows],
                            columns=list(COLUMNS))


# -- the sampler adapter (learning never imports the simulator) ----------------------------------
class GridSampler:
    """Adapts :func:`lanegame.grid.simulator.simulate_road` to
    :class:`lanegame.learning.montecarlo.Sampler`: features per step rebuilt from the records
    (terrain of the end lane; -1 on a collision, +0.5 otherwise)."""

    def __init__(self, road: Road, gamma: float):
        self.road, self.gamma = road, gamma

    def __call__(self, table, episodes, steps, rng):
        from ..learning.montecarlo import Samples

        drive = simulate_road(self.road, Policy(table, "mc"), episodes, steps, rng,
                              self.gamma, record=True)
        rec = drive.records
        assert rec is not None  # record=True
        L = self.road.lanes
        feats = np.zeros(rec.lane.shape + (L + 1,))
        np.put_along_axis(feats, rec.lane[..., None].astype(np.int64),
                          rec.terrain[..., None].astype(np.float64), axis=-1)
        feats[..., L] = collision_value(rec.collision)
        return Samples(rec.config, rec.prev_lane, rec.row, rec.action, feats)


_SETS: dict[str, object] = {}  # demonstration sets read in this process (workers inherit them)


def read_demo_set(path: str):
    """The demonstration set ``path`` (:func:`lanegame.demos.load`), read once per process."""
    from ..demos import load

    if path not in _SETS:
        _SETS[path] = load(path)
    return _SETS[path]


def load_demo_set(path: str, road: Road):
    """The demonstration set ``path`` (:func:`lanegame.demos.load`), checked against ``road``
    (:meth:`lanegame.demos.Demonstrations.check_road`: lanes, region length, observation space,
    not empty, actions in {0, 1, 2}); a refusal is a :class:`SettingError` of ``demo_set``."""
    demos = read_demo_set(path)
    try:
        demos.check_road(road, path)
    except SettingError:
        raise
    except UserError as exc:  # "<path>: <place>: <problem>"
        raise SettingError("demo_set", str(exc)) from None
    return demos


def demo_source(cfg: BasisConfig) -> str:
    """Where a run's ``mu_E`` came from (basis.csv's ``demo_source``): ``set <path> (<how it
    was made>)`` or ``expert on <backend>[ (<traffic> traffic)]``."""
    if cfg.demo_set is not None:
        src = getattr(_SETS.get(cfg.demo_set), "source", {}) or {}
        if src.get("kind") == "trajectory":
            how = f"trajectory {src.get('trajectory')}, ego {src.get('ego')}"
        else:
            who = "human" if src.get("human") else src.get("policy", "unknown")
            traffic = src.get("traffic")
            how = f"{who} on {src.get('backend', 'unknown')}" + (
                f" ({traffic} traffic)" if traffic not in (None, "grid") else "")
        return f"set {cfg.demo_set} ({how})"
    if cfg.demos_from == "grid":
        return "expert on grid"
    return f"expert on {cfg.demos_from} ({cfg.demo_traffic} traffic)"


class _SetRecords:
    """A set's steps in the fields behaviour cloning reads (flat arrays (n,))."""

    def __init__(self, demos):
        self.config = demos.config()
        self.prev_lane = demos.lane
        self.row = demos.row
        self.action = demos.action


def learners(cfg: BasisConfig) -> tuple[Learner, ...]:
    """The registered learners ``cfg.learners`` names, in order (:func:`check_config` has
    checked the names)."""
    return tuple(get_learner(name) for name in cfg.learners)


def demonstrations(road: Road, expert: Policy, cfg: BasisConfig, rng: np.random.Generator):
    """Expert demonstrations: (features (E, k) discounted sums, records or None). With
    ``cfg.demo_set`` the set's episodes (:meth:`lanegame.demos.Demonstrations.feature_sums`,
    the simulator's summation order) and its steps; ``rng`` is then not drawn from."""
    if cfg.demo_set is not None:
        demos = load_demo_set(cfg.demo_set, road)
        return demos.feature_sums(cfg.gamma), _SetRecords(demos)
    if cfg.demos_from == "grid":
        drive = simulate_road(road, expert, cfg.demos, cfg.demo_steps, rng, cfg.gamma,
                              record=any(learner.needs_records for learner in learners(cfg)))
        return drive.features, drive.records
    # the registry imports the adapter (a one-line error when its simulator is missing)
    demo_features = adapter_module(cfg.demos_from, "demos", "demos_from").demo_features
    seed = demo_seed(rng)
    traffic = cfg.demo_traffic  # the adapters' defaults are the thesis's
    extra = ({} if traffic == DEFAULT_TRAFFIC
             else {"options": get_backend(cfg.demos_from).options(traffic)})
    feats = np.asarray(demo_features(road, expert, cfg.demos, cfg.demo_steps, seed,
                                     gamma=cfg.gamma, **extra), dtype=np.float64)
    if feats.shape != (cfg.demos, road.lanes + 1):
        raise SettingError("demos_from", f"{cfg.demos_from}: adapter returned features of "
                           f"shape {feats.shape}, expected {(cfg.demos, road.lanes + 1)}")
    return feats, None


def learn_road(road: Road, cfg: BasisConfig, seed_seq, progress: bool = False) -> dict:
    """Learn every configured learner on one basis road; returns rows, policies and plot
    data (picklable, for the process pool)."""
    from dataclasses import replace

    from ..learning import apprenticeship as ap
    from ..learning.learners import Demonstrations, LearnerConfig, LearnerResult, StateActions
    from ..learning.montecarlo import MCConfig

    started = time.perf_counter()
    rng = generator(seed_seq)
    model = RoadModel.from_road(road, gamma=cfg.gamma)
    expert = expert_policy(road.terrain, road.region_length)
    demo_feats, records = demonstrations(road, expert, cfg, rng)
    mu_E = demo_feats.mean(axis=0)
    n_demos = int(demo_feats.shape[0])
    mu_E_true = model.feature_expectations(expert)
    mu_expert = mu_E_true  # the expert's exact feature expectations
    random = ap.random_policy(model)
    mu_random = model.feature_expectations(random)
    rates = {"expert": model.long_run_rates(expert), "random": model.long_run_rates(random)}
    t0 = time.perf_counter()
    lp = ap.lpal(model, mu_E)
    lp_seconds = time.perf_counter() - t0
    base_seconds = time.perf_counter() - started - lp_seconds

    mc = (MCConfig(cfg.mc_episodes, cfg.mc_steps, cfg.mc_epsilon, cfg.mc_batch,
                   mu_episodes=100, mu_steps=cfg.demo_steps) if cfg.solver == "mc" else None)
    settings = LearnerConfig(cfg.iterations, cfg.step_size, solver=cfg.solver, mc=mc,
                             sampler=None if mc is None else GridSampler(road, cfg.gamma),
                             progress=progress, label=road.name)
    demos = Demonstrations(mu_E, StateActions.of(records))
    facts = {"mu_E": mu_E, "mu_E_true": mu_E_true, "n_demos": n_demos, "lpal_value": lp.value,
             "rates": rates}

    rows, policies, curves, mus = [], {}, {}, {}
    for learner in learners(cfg):
        name = learner.name
        t0 = time.perf_counter()
        # the LP was solved above (its v* is every row's lpal_value): its solution is reused
        res = (LearnerResult.from_lpal(lp, name) if learner.solves_lp
               else learner.learn(model, demos, settings, rng))
        policy, extra = res.policy, res.record()
        if learner.hedge_step:
            curves[f"{name} ({cfg.step_size} step)"] = res.trace.game_values
            if cfg.compare_steps:
                other = "thesis" if cfg.step_size != "thesis" else "tuned"
                alt = learner.learn(model, demos, replace(settings, step_size=other), rng)
                curves[f"{name} ({other} step)"] = alt.trace.game_values
                extra[f"game_values_{other}"] = alt.trace.game_values.tolist()
        seconds = time.perf_counter() - t0 + (lp_seconds if learner.solves_lp else 0.0)
        row, meta, mus[name] = _learner_row(road, cfg, learner, policy, res.iterations,
                                            extra, seconds + base_seconds, model, facts)
        rows.append(row)
        policies[name] = (policy.table, meta)
    first = policies[cfg.learners[0]][0]
    fh = {"expert": model.finite_horizon(expert, 100),
          "apprentice": model.finite_horizon(first, 100),
          "random": model.finite_horizon(random, 100)}
    plot = {"mu": {"expert": mu_expert, "apprentice": mus[cfg.learners[0]],
                   "random": mu_random},
            "lane_share": {k: v["lane_share"] for k, v in fh.items()},
            "collisions": {k: v["lane_collisions"] for k, v in fh.items()},
            "mu_E": mu_E, "lpal_value": lp.value,
            "expert_game_value": ap.game_value(mu_expert, mu_E), "curves": curves,
            "bound": ap.mwal_regret_bound(model.n_features, cfg.iterations, cfg.gamma)}
    return {"road": road, "rows": rows, "policies": policies, "plot": plot,
            "mu_E": mu_E, "mu_E_true": mu_E_true}


def _learner_row(road: Road, cfg: BasisConfig, learner: Learner, policy, iterations: int,
                 extra: dict, seconds: float, model: RoadModel, facts: dict
                 ) -> tuple[dict, dict, np.ndarray]:
    """One learner's row of basis.csv (:data:`COLUMNS`), its policy file's metadata and its
    exact feature expectations mu (k,), from the road's ``facts`` (the demonstrations' mu_E,
    the expert's exact mu_E_true, their count, LPAL's v* and the expert's and the random
    policy's long-run rates)."""
    from ..learning import apprenticeship as ap

    mu_E, mu_E_true = facts["mu_E"], facts["mu_E_true"]
    mu = model.feature_expectations(policy)
    rate = model.long_run_rates(policy)
    solver = cfg.solver if learner.solver is None else learner.solver
    row = {"road": road.name, "learner": learner.name, "solver": solver,
           "iterations": iterations, "demos": facts["n_demos"],
           "game_value": ap.game_value(mu, mu_E),
           "game_value_true": ap.game_value(mu, mu_E_true),
           "lpal_value": facts["lpal_value"],
           "expert_game_value": ap.game_value(mu_E_true, mu_E),
           "max_abs_gap": float(np.max(np.abs(mu - mu_E)))}
    for who, r in (("expert", facts["rates"]["expert"]), ("apprentice", rate),
                   ("random", facts["rates"]["random"])):
        for key in ("off_paved", "collisions", "reward"):
            row[f"{who}_{key}"] = float(r[key])
    row["filled_share"] = float(policy.meta.get("filled_share", float("nan")))
    row["seconds"] = seconds
    row["demo_source"] = demo_source(cfg)
    meta = {"road": road.name, "learner": learner.name, "solver": solver,
            "iterations": iterations, "demos": facts["n_demos"], "mu": mu.tolist(),
            "mu_E": mu_E.tolist(), "mu_E_true": mu_E_true.tolist(),
            "game_value": row["game_value"], "lpal_value": facts["lpal_value"],
            "filled_share": row["filled_share"],
            "features": list(feature_names(road.lanes)), **extra}
    return row, meta, mu


def road_result(raw: dict) -> RoadResult:
    """The :class:`RoadResult` of :func:`learn_road`'s picklable dict (rows, ``policies``
    learner -> (table, meta), ``plot``, ``mu_E``, ``mu_E_true``)."""
    road, plot = raw["road"], raw["plot"]
    policies = {learner: Policy(table, f"{road.name}:{learner}", meta)
                for learner, (table, meta) in raw["policies"].items()}
    return RoadResult(road, tuple(raw["rows"]), policies, raw["mu_E"], raw["mu_E_true"],
                      RoadPlot(**plot))


# -- a basis run ---------------------------------------------------------------------------------
def check_config(cfg: BasisConfig) -> BasisConfig:
    """``cfg`` if its settings are usable, else a one-line :class:`SettingError` naming the
    setting and the problem."""
    names = learner_names()  # the registry's, at this moment (a learner may be added)
    for name in cfg.learners:
        if name not in names:
            raise SettingError("learners", f"{name!r}: unknown learner (choose from "
                                           f"{', '.join(names)})")
    for setting, value, choices in (("solver", cfg.solver, SOLVERS),
                                    ("step_size", cfg.step_size, STEP_SIZES),
                                    ("demos_from", cfg.demos_from, DEMO_SOURCES)):
        if value not in choices:
            raise SettingError(setting, f"{value!r}: choose from {', '.join(choices)}")
    for setting in ("iterations", "demos", "demo_steps", "workers", "mc_episodes", "mc_steps",
                    "mc_batch"):
        value = getattr(cfg, setting)
        if value < 1:
            raise SettingError(setting, f"{value}: must be a positive integer")
    if cfg.demos < 2:
        raise SettingError("demos", f"{cfg.demos}: at least 2 demonstrations are needed")
    if not 0.0 <= cfg.mc_epsilon <= 1.0:
        raise SettingError("mc_epsilon", f"{cfg.mc_epsilon}: must lie in [0, 1]")
    if cfg.demo_set is not None and cfg.demos_from != "grid":
        raise SettingError("demos_from", f"{cfg.demos_from}: not with a demonstration set "
                                         f"(the set {cfg.demo_set} is what the learners see)")
    for learner in learners(cfg):
        if learner.needs_records and cfg.demos_from != "grid":
            raise SettingError("learners", f"{learner.name}: needs state-action records, "
                                           f"which only demonstrations on the grid provide "
                                           f"(got {cfg.demos_from})")
    return cfg


def basis_roads(items: list[str]) -> list[Road]:
    """The basis roads named by ``items`` (road names, suite names or files; default the
    ``basis`` suite), each once; a road of more than one region is refused."""
    roads = resolve_roads(items or ["basis"])
    seen: dict[str, Road] = {}
    out = []
    for road in roads:
        if road.name in seen:
            if seen[road.name] != road:
                raise UserError(f"{road.source}: name: {road.name!r} is also the name of a "
                                f"different road in {seen[road.name].source}")
            continue
        if road.n_regions != 1:
            raise UserError(f"{road.source}: terrain: {road.name} has {road.n_regions} "
                            f"regions; a basis road is one region of {road.region_length} rows")
        seen[road.name] = road
        out.append(road)
    return out


def run_basis(roads: list[Road], cfg: BasisConfig, progress: bool = True,
              finished: Callable[[Road, RoadResult], None] | None = None,
              done: Mapping[str, RoadResult] | None = None) -> BasisResult:
    """Learn all ``roads`` (a process pool when ``cfg.workers > 1``; road i seeded by the i-th
    child of ``cfg.seed``) and return them in the order of ``roads``; nothing is written.

    done: roads already learned with these settings, by name (an interrupted run's
    checkpoints, :func:`lanegame.evaluation.basis_runs.load_finished`): not learned again.
    finished: called with each road as soon as it is learned (the caller's checkpoint)."""
    from tqdm import tqdm

    started, t0 = time.time(), time.perf_counter()
    seeds = child_seeds(cfg.seed, len(roads))
    results: dict[str, RoadResult] = {r.name: done[r.name] for r in roads
                                      if done and r.name in done}
    todo = [(road, ss) for road, ss in zip(roads, seeds, strict=True)
            if road.name not in results]

    def learned(road: Road, result: RoadResult) -> None:
        results[road.name] = result
        if finished is not None:
            finished(road, result)
        bar.update()

    bar = tqdm(total=len(roads), initial=len(results), desc="basis roads", unit="road",
               disable=not progress)
    if cfg.workers == 1 or len(todo) <= 1:
        for road, ss in todo:
            learned(road, road_result(learn_road(road, cfg, ss, progress=progress)))
    else:
        # at most one process per road; Ctrl-C stops them at once (lanegame.workers)
        with process_pool(cfg.workers, len(todo)) as pool:
            futures = {pool.submit(learn_road, road, cfg, ss): road for road, ss in todo}
            for fut in as_completed(futures):
                learned(futures[fut], road_result(fut.result()))
    bar.close()
    return BasisResult(tuple(roads), cfg, tuple(results[r.name] for r in roads), started,
                       time.perf_counter() - t0)

