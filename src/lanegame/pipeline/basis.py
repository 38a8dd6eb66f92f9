"""Phase 1: learn one primitive policy per basis road from the expert's demonstrations
(thesis 4.3, Algorithm 2; docs/model.md section 3); ``lanegame basis [ROAD ...] --out DIR``
(:mod:`lanegame.cli.basis`) runs it.

Each road (default: the ``basis`` suite, R1..R8) is learned independently, in a process pool of
``--workers`` processes. The expert (thesis 4.3.1) drives ``--demos`` demonstrations of
``--demo-steps`` steps; their mean discounted feature sums are the ``mu_E`` the learners see
(the exact ``mu_E`` of the model is reported beside it). ``--demos SET`` (a directory written
by ``lanegame demos`` / ``lanegame record``, or a Minari dataset id; docs/demonstrations.md)
learns from a demonstration set instead: ``mu_E`` is the mean of its episodes' discounted
feature sums, and a set whose lanes, region length or observation space differ from the road's,
an empty one or one with actions outside {0, 1, 2} is refused. Learners (``--learner``,
repeatable or a comma list): ``mwal`` (thesis Algorithm 2, best responses ``--solver exact`` on
the exact model or ``mc``, Monte Carlo control, thesis Algorithm 1), ``lpal`` (one linear
program), ``projection`` (Abbeel & Ng) and ``bc`` (behaviour cloning). The random policy
(4.3.2) is always evaluated as the baseline.

Writes DIR/policies/<road>.npz (the FIRST learner's stationary policy: the one Phase 2 uses;
every learner's policy is also in DIR/policies/<learner>/<road>.npz), DIR/basis.csv and
DIR/basis.parquet (one row per road and learner), DIR/figures/<road>.png (terrain, feature
expectations of expert, apprentice and random, lane usage and collisions per 100 steps, as
thesis Figures 4.3-4.11), DIR/figures/<road>_game_value.png (MWAL's game value per iteration)
and DIR/manifest.json.

States the learned mixture never reaches on its basis road act as the learner's own
iterates mixed with their weights (MWAL's best responses, LPAL's columns, projection's
iterates; behaviour cloning: the demonstrations' frequencies in coarser states), never at
random; filled_share is the share of states filled so.

basis.csv columns: game_value = min_i (mu(i) - mu_E(i)) of the apprentice's exact mu against
the estimated mu_E; game_value_true the same against the exact mu_E; lpal_value = v* for the
estimated mu_E; expert_game_value = the expert's exact mu against the estimated mu_E (a lower
bound on v*); max_abs_gap = ``max_i |mu(i) - mu_E(i)|``;
``expert_``/``apprentice_``/``random_`` off_paved, collisions and reward (features summed
with equal weights) are exact long-run per-step rates;
seconds = the learner's time plus the road's shared setup (model, demonstrations,
baselines); demo_source = where mu_E came from ("expert on grid", "expert on highway (thesis
traffic)", "set DIR (policy: ...)"). Rows for lpal and bc have iterations 0 and solver "lp" /
"counts".
"""

from __future__ import annotations

import io
import json
import pickle
import shutil
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..adapters.registry import backend_names, get_backend
from ..adapters.traffic import DEFAULT_TRAFFIC, Traffic
from ..errors import UserError
from ..grid.model import RoadModel
from ..grid.simulator import expert_policy, simulate_road
from ..grid.space import Policy, collision_value, feature_names
from ..runio import atomic_write_bytes, atomic_write_text, write_manifest
from ..scenarios import Road, resolve_roads

LEARNERS = ("mwal", "lpal", "projection", "bc")
STEP_SIZES = ("tuned", "thesis", "optimistic")
SOLVERS = ("exact", "mc")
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
    demo_traffic: the simulator's traffic mode for them (lanegame.adapters.traffic)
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
    not empty, actions in {0, 1, 2}); one-line :class:`UserError` naming ``--demos``."""
    demos = read_demo_set(path)
    demos.check_road(road, f"--demos {path}")  # type: ignore[attr-defined]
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


def demonstrations(road: Road, expert: Policy, cfg: BasisConfig, rng: np.random.Generator):
    """Expert demonstrations: (features (E, k) discounted sums, records or None). With
    ``cfg.demo_set`` the set's episodes (:meth:`lanegame.demos.Demonstrations.feature_sums`,
    the simulator's summation order) and its steps; ``rng`` is then not drawn from."""
    if cfg.demo_set is not None:
        demos = load_demo_set(cfg.demo_set, road)
        return demos.feature_sums(cfg.gamma), _SetRecords(demos)
    if cfg.demos_from == "grid":
        drive = simulate_road(road, expert, cfg.demos, cfg.demo_steps, rng, cfg.gamma,
                              record="bc" in cfg.learners)
        return drive.features, drive.records
    # the registry imports the adapter (a one-line error when its simulator is missing)
    demo_features = get_backend(cfg.demos_from, "demos_from", "demos").load(
        "demos_from").demo_features
    seed = int(rng.integers(2**31))
    traffic = cfg.demo_traffic  # the adapters' defaults are the thesis's
    extra = ({} if traffic == DEFAULT_TRAFFIC
             else {"options": get_backend(cfg.demos_from).options(traffic)})
    feats = np.asarray(demo_features(road, expert, cfg.demos, cfg.demo_steps, seed,
                                     gamma=cfg.gamma, **extra), dtype=np.float64)
    if feats.shape != (cfg.demos, road.lanes + 1):
        raise UserError(f"--demos-from: {cfg.demos_from}: adapter returned features of shape "
                        f"{feats.shape}, expected {(cfg.demos, road.lanes + 1)}")
    return feats, None


def learn_road(road: Road, cfg: BasisConfig, seed_seq, progress: bool = False) -> dict:
    """Learn every configured learner on one basis road; returns rows, policies and plot
    data (picklable, for the process pool)."""
    from ..learning import apprenticeship as ap
    from ..learning.montecarlo import MCConfig, MCResponder

    started = time.perf_counter()
    rng = np.random.default_rng(seed_seq)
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

    def responder():
        if cfg.solver == "exact":
            return ap.ExactResponder(model)
        mc = MCConfig(cfg.mc_episodes, cfg.mc_steps, cfg.mc_epsilon, cfg.mc_batch,
                      mu_episodes=100, mu_steps=cfg.demo_steps)
        return MCResponder(GridSampler(road, cfg.gamma), model.shape, cfg.gamma, mc, rng)

    rows, policies, curves, mus = [], {}, {}, {}
    for learner in cfg.learners:
        t0 = time.perf_counter()
        extra: dict = {}
        iterations = 0
        if learner == "mwal":
            res = ap.mwal(model, mu_E, cfg.iterations, responder(), cfg.step_size,
                          progress=progress, name=f"mwal:{road.name}")
            policy, iterations = res.policy, cfg.iterations
            curves[f"mwal ({cfg.step_size} step)"] = res.game_values
            extra = {"game_values": res.game_values.tolist(), "step_size": cfg.step_size}
            if cfg.compare_steps:
                other = "thesis" if cfg.step_size != "thesis" else "tuned"
                alt = ap.mwal(model, mu_E, cfg.iterations, responder(), other,
                              progress=progress, name=f"mwal-{other}:{road.name}")
                curves[f"mwal ({other} step)"] = alt.game_values
                extra[f"game_values_{other}"] = alt.game_values.tolist()
        elif learner == "projection":
            res = ap.projection(model, mu_E, cfg.iterations, responder(), progress=progress,
                                name=f"projection:{road.name}")
            policy, iterations = res.policy, len(res.mixture)
            extra = {"game_values": res.game_values.tolist(),
                     "mixture_weights": res.mixture.weights.tolist()}
        elif learner == "lpal":
            policy = lp.policy
        else:
            policy = ap.behaviour_cloning(records.config, records.prev_lane, records.row,
                                          records.action, model.n_configs, model.lanes,
                                          model.rows, configs=model.space.configs)
        seconds = time.perf_counter() - t0 + (lp_seconds if learner == "lpal" else 0.0)
        mu = model.feature_expectations(policy)
        mus[learner] = mu
        rate = model.long_run_rates(policy)
        solver = {"lpal": "lp", "bc": "counts"}.get(learner, cfg.solver)
        row = {"road": road.name, "learner": learner, "solver": solver,
               "iterations": iterations, "demos": n_demos,
               "game_value": ap.game_value(mu, mu_E),
               "game_value_true": ap.game_value(mu, mu_E_true),
               "lpal_value": lp.value,
               "expert_game_value": ap.game_value(mu_expert, mu_E),
               "max_abs_gap": float(np.max(np.abs(mu - mu_E)))}
        for who, r in (("expert", rates["expert"]), ("apprentice", rate),
                       ("random", rates["random"])):
            for key in ("off_paved", "collisions", "reward"):
                row[f"{who}_{key}"] = float(r[key])
        row["filled_share"] = float(policy.meta.get("filled_share", float("nan")))
        row["seconds"] = seconds + base_seconds
        row["demo_source"] = demo_source(cfg)
        rows.append(row)
        meta = {"road": road.name, "learner": learner, "solver": solver,
                "iterations": iterations, "demos": n_demos, "mu": mu.tolist(),
                "mu_E": mu_E.tolist(), "mu_E_true": mu_E_true.tolist(),
                "game_value": row["game_value"], "lpal_value": lp.value,
                "filled_share": row["filled_share"],
                "features": list(feature_names(road.lanes)), **extra}
        policies[learner] = (policy.table, meta)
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


# -- figures -------------------------------------------------------------------------------------
_COLOURS = {"expert": "tab:red", "apprentice": "tab:green", "random": "tab:blue"}


def road_figure(road: Road, plot: dict, learner: str) -> bytes:
    """Thesis Figures 4.3-4.11: (a) terrain, (b) feature expectations of expert, apprentice and
    random, (c) lane usage and collisions per lane in a 100-step drive (exact expectations)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..evaluation.figures import draw_terrain, png_bytes

    fig = Figure(figsize=(13, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3, gridspec_kw={"width_ratios": [0.8, 1.6, 1.6]})
    draw_terrain(axes[0], road, f"(a) {road.name}")
    names = feature_names(road.lanes)
    x = np.arange(len(names))
    labels = {"expert": "expert", "apprentice": f"apprentice ({learner})", "random": "random"}
    for j, who in enumerate(("expert", "apprentice", "random")):
        axes[1].bar(x + (j - 1) * 0.27, plot["mu"][who], 0.27, color=_COLOURS[who],
                    label=labels[who])
    axes[1].set_xticks(x, names, rotation=20)
    axes[1].axhline(0, color="black", linewidth=0.6)
    axes[1].set_ylabel("feature expectation mu")
    axes[1].set_title("(b) feature expectations")
    axes[1].legend(fontsize=8)
    lanes = np.arange(road.lanes)
    ax = axes[2]
    for j, who in enumerate(("expert", "apprentice", "random")):
        ax.bar(lanes + (j - 1) * 0.27, 100 * plot["lane_share"][who], 0.27,
               color=_COLOURS[who], alpha=0.8, label=f"{labels[who]}")
        ax.bar(lanes + (j - 1) * 0.27, 100 * plot["collisions"][who], 0.27, color="black",
               alpha=0.9)
    ax.set_xticks(lanes, [str(k + 1) for k in lanes])
    ax.set_xlabel("lane (black: collisions)")
    ax.set_ylabel("steps in 100")
    ax.set_title("(c) lane usage and collisions")
    ax.legend(fontsize=8)
    return png_bytes(fig, dpi=100)


def game_value_figure(road: Road, plot: dict, title: str) -> bytes:
    """MWAL's game value of the running mixture per iteration, beside v* and the expert's."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..evaluation.figures import png_bytes

    fig = Figure(figsize=(6, 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for label, curve in plot["curves"].items():
        ax.plot(np.arange(1, len(curve) + 1), curve, label=label)
    ax.axhline(plot["lpal_value"], color="black", linestyle="--", label="v* (LPAL)")
    ax.axhline(plot["expert_game_value"], color="tab:red", linestyle=":", label="expert")
    ax.text(0.02, 0.03, f"Hedge regret bound at T = {len(next(iter(plot['curves'].values())))}:"
            f" v* - {plot['bound']:.1f}", transform=ax.transAxes, fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("iteration t")
    ax.set_ylabel("game value min_i (mu - mu_E)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return png_bytes(fig, dpi=100)


# -- a basis run ---------------------------------------------------------------------------------
def check_config(cfg: BasisConfig) -> BasisConfig:
    """``cfg`` if its settings are usable, else a one-line :class:`UserError` naming the
    option (the ``lanegame basis`` spelling) and the problem."""
    for name in cfg.learners:
        if name not in LEARNERS:
            raise UserError(f"--learner: {name!r}: unknown learner (choose from "
                            f"{', '.join(LEARNERS)})")
    for opt, value, choices in (("--solver", cfg.solver, SOLVERS),
                                ("--step-size", cfg.step_size, STEP_SIZES),
                                ("--demos-from", cfg.demos_from, DEMO_SOURCES)):
        if value not in choices:
            raise UserError(f"{opt}: {value!r}: choose from {', '.join(choices)}")
    for opt, value in (("--iterations", cfg.iterations), ("--demos", cfg.demos),
                       ("--demo-steps", cfg.demo_steps), ("--workers", cfg.workers),
                       ("--mc-episodes", cfg.mc_episodes), ("--mc-steps", cfg.mc_steps),
                       ("--mc-batch", cfg.mc_batch)):
        if value < 1:
            raise UserError(f"{opt}: {value}: must be a positive integer")
    if cfg.demos < 2:
        raise UserError(f"--demos: {cfg.demos}: at least 2 demonstrations are needed")
    if not 0.0 <= cfg.mc_epsilon <= 1.0:
        raise UserError(f"--mc-epsilon: {cfg.mc_epsilon}: must lie in [0, 1]")
    if cfg.demo_set is not None and cfg.demos_from != "grid":
        raise UserError(f"--demos-from: {cfg.demos_from}: not with a demonstration set "
                        f"(--demos {cfg.demo_set} is what the learners see)")
    if "bc" in cfg.learners and cfg.demos_from != "grid":
        raise UserError(f"--learner: bc: needs state-action records, which only "
                        f"--demos-from grid provides (got {cfg.demos_from})")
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


# finished roads of an unfinished run, one pickle each (written and read only by this module,
# inside the run's own staging directory), so that Ctrl-C keeps them and --resume skips them
PARTIAL = ".finished-roads"


def _checkpoint_key(road: Road, cfg: BasisConfig) -> dict:
    # what a finished road's result depends on (not the worker count or the figures)
    return {"road": road, "config": {k: v for k, v in asdict(cfg).items()
                                     if k not in ("workers", "figures")}}


def _load_finished(out: Path, roads: list[Road], cfg: BasisConfig) -> dict[str, dict]:
    found = {}
    for road in roads:
        path = out / PARTIAL / f"{road.name}.pkl"
        try:
            saved = pickle.loads(path.read_bytes())
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ValueError):
            continue  # absent or unreadable: learn the road again
        key = _checkpoint_key(road, cfg)
        if saved.get("road") == key["road"] and saved.get("config") == key["config"]:
            found[road.name] = saved["result"]
    return found


def _save_finished(out: Path, road: Road, cfg: BasisConfig, result: dict) -> None:
    atomic_write_bytes(out / PARTIAL / f"{road.name}.pkl",
                       pickle.dumps({**_checkpoint_key(road, cfg), "result": result}))


def run_basis(roads: list[Road], cfg: BasisConfig, out: Path, progress: bool = True,
              checkpoint: bool = False) -> list:
    """Learn all roads (process pool when ``cfg.workers > 1``); returns the per-road results
    in the order of ``roads``. ``checkpoint``: save each finished road in ``out`` and reuse
    the roads a previous, interrupted call saved there with the same settings."""
    from tqdm import tqdm

    seeds = np.random.SeedSequence(cfg.seed).spawn(len(roads))
    results: dict[str, dict] = _load_finished(out, roads, cfg) if checkpoint else {}
    if results and progress:
        print(f"resuming: {len(results)} road(s) already finished ({', '.join(results)})")
    todo = [(road, ss) for road, ss in zip(roads, seeds, strict=True)
            if road.name not in results]

    def finished(road: Road, result: dict) -> None:
        results[road.name] = result
        if checkpoint:
            _save_finished(out, road, cfg, result)
        bar.update()

    bar = tqdm(total=len(roads), initial=len(results), desc="basis roads", unit="road",
               disable=not progress)
    if cfg.workers == 1 or len(todo) <= 1:
        for road, ss in todo:
            finished(road, learn_road(road, cfg, ss, progress=progress))
    else:
        import multiprocessing as mp

        ctx = mp.get_context("fork")
        with ProcessPoolExecutor(max_workers=min(cfg.workers, len(todo)),
                                 mp_context=ctx) as pool:
            futures = {pool.submit(learn_road, road, cfg, ss): road for road, ss in todo}
            for fut in as_completed(futures):
                finished(futures[fut], fut.result())
    bar.close()
    return [results[r.name] for r in roads]


def write_outputs(results: list, cfg: BasisConfig, out: Path):
    import pandas as pd

    rows = [row for res in results for row in res["rows"]]
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    for res in results:
        road = res["road"]
        for j, (learner, (tab, meta)) in enumerate(res["policies"].items()):
            pol = Policy(tab, f"{road.name}:{learner}", {})
            if j == 0:
                pol.save(out / "policies" / f"{road.name}.npz", **meta)
            pol.save(out / "policies" / learner / f"{road.name}.npz", **meta)
        if cfg.figures:
            atomic_write_bytes(out / "figures" / f"{road.name}.png",
                               road_figure(road, res["plot"], cfg.learners[0]))
            if res["plot"]["curves"]:
                atomic_write_bytes(out / "figures" / f"{road.name}_game_value.png",
                                   game_value_figure(road, res["plot"],
                                                     f"{road.name}: MWAL ({cfg.solver}), "
                                                     f"T = {cfg.iterations}"))
    atomic_write_text(out / "basis.csv", table.to_csv(index=False))
    buf = io.BytesIO()
    table.to_parquet(buf, index=False)
    atomic_write_bytes(out / "basis.parquet", buf.getvalue())
    return table


def write_basis(roads: list[Road], cfg: BasisConfig, out: Path, started: float,
                progress: bool = True, checkpoint: bool = False):
    """Learn ``roads`` (:func:`run_basis`) and write a whole basis directory into ``out``:
    policies/, basis.csv, basis.parquet, figures/ and manifest.json (``started``: the run's
    start, a ``time.time()``). Returns the basis table (one row per road and learner)."""
    results = run_basis(roads, cfg, out, progress=progress, checkpoint=checkpoint)
    table = write_outputs(results, cfg, out)
    extra = {"roads": [r.name for r in roads],
             "mu_E": {r["road"].name: r["mu_E"] for r in results},
             "mu_E_true": {r["road"].name: r["mu_E_true"] for r in results},
             "policies": "policies/<road>.npz: first learner " + cfg.learners[0]}
    write_manifest(out, "basis", cfg, cfg.seed, started, json.loads(json.dumps(
        extra, default=lambda v: v.tolist())))
    shutil.rmtree(out / PARTIAL, ignore_errors=True)  # complete: the checkpoints are done with
    return table


def below_expert(table, margin: float = 0.01) -> list[str]:
    """One line per apprentice whose long-run equal-weights reward per step is below the
    expert's by more than ``margin`` (the Phase 1 quality bar; docs/pipeline.md, "Phase 1",
    and docs/model.md section 3.10 explain why the game's answer can miss it on R6)."""
    low = table[table.apprentice_reward < table.expert_reward - margin]
    return [f"note: {r.learner} on {r.road} scores {r.apprentice_reward:.4f} per step in the "
            f"long run, more than {margin} below the expert's {r.expert_reward:.4f}"
            for r in low.itertuples()]
