"""Drive a road and compare Monte Carlo with the exact model; run as ``lanegame demo``
(:mod:`lanegame.cli.demo`), which writes the result with
:func:`lanegame.evaluation.basis_runs.write_demo` (this module writes nothing).

Drives ``N`` episodes of ``T`` steps with the batched simulator (docs/model.md section 1, thesis
Appendix A ``simulate``) under the expert (thesis 4.3.1) or the random policy (thesis 4.3.2),
and prints per lane: the share of time spent in it, the off-paved rate and the collision rate
(per step, split by the lane the step ends in), and the feature expectation of the lane's
feature (thesis 4.2.1); then a totals row and the no_collision feature. Each Monte Carlo value
comes with its 95% confidence interval (mean +- half-width over the episodes) beside the exact
value of a ``T``-step drive from the exact model (``RoadModel.finite_horizon``); the feature
column also gives the infinite-horizon exact ``mu`` (``RoadModel.feature_expectations``).

The discounted sums estimate ``mu`` only when ``gamma^T`` is small (0.99^1000 = 4e-5); the
thesis's episodes of T = 100 steps truncate it (0.99^100 = 0.37).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..errors import SettingError
from ..grid.model import GAMMA, RoadModel
from ..grid.simulator import expert_policy, simulate_road
from ..grid.space import car_space, feature_names, uniform_policy
from ..road import Road, off_paved
from ..seeds import generator

POLICIES = ("expert", "random")
# Records cost ~16 bytes per episode-step; simulate in chunks of at most this many.
_CHUNK_CELLS = 2_000_000


@dataclass(frozen=True)
class DemoConfig:
    """What ``lanegame demo`` drives (saved in ``manifest.json``)."""

    road: str                # built-in road name or road file
    policy: str = "expert"   # "expert" (thesis 4.3.1) or "random" (4.3.2)
    episodes: int = 1000     # [episodes] Monte Carlo sample size, >= 2
    steps: int = 1000        # [steps] per episode T; gamma^T small for mu
    seed: int = 0            # numpy.random.default_rng seed
    gamma: float = GAMMA     # discount of the feature sums (thesis 0.99)


@dataclass(frozen=True, eq=False)
class DemoResult:
    """A drive of ``road`` as ``config`` says: ``table`` is :func:`demo_table`'s (one row per
    lane, ``total``, ``no_collision``); ``stats`` the per-episode statistics it summarises
    (:func:`simulate_stats`: share, off_paved, collisions (E, L), features (E, k)), or None
    when read back from a run directory."""

    road: Road
    config: DemoConfig
    table: pd.DataFrame
    stats: dict[str, np.ndarray] | None = None

    @property
    def gamma_T(self) -> float:
        """``gamma^T``: what the ``T``-step discounted sums leave out of ``mu``."""
        return float(self.config.gamma ** self.config.steps)


def make_policy(road: Road, kind: str):
    """The expert over the road's rows, or the random policy over one region's rows."""
    if kind == "expert":
        return expert_policy(road.terrain, road.region_length)
    n_configs = car_space(road.lanes, road.region_length).size
    return uniform_policy(road.lanes, road.region_length, n_configs)


def _mean_ci(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and Student-t 95% half-width over axis 0 (episodes; :func:`lanegame.stats.t_half`,
    docs/model.md section 9.2)."""
    from ..stats import t_half

    return x.mean(axis=0), np.asarray(t_half(x, axis=0))


def chunk_episodes(episodes: int, steps: int) -> int:
    """Episodes simulated at once: at most ``_CHUNK_CELLS`` step records (at least one
    episode)."""
    return max(1, min(episodes, _CHUNK_CELLS // max(1, steps)))


def simulate_stats(road: Road, policy, episodes: int, steps: int, rng: np.random.Generator,
                   gamma: float = GAMMA, progress: bool = True) -> dict[str, np.ndarray]:
    """Per-episode statistics of a drive, each with one row per episode:
    ``share``, ``off_paved``, ``collisions`` (E, L) per step, split by the lane the step ends
    in; ``features`` (E, k) the discounted feature sums. Episodes run in chunks so that the
    per-step records stay small."""
    L = road.lanes
    chunk = chunk_episodes(episodes, steps)
    sizes = [chunk] * (episodes // chunk) + ([episodes % chunk] if episodes % chunk else [])
    out: dict[str, list[np.ndarray]] = {"share": [], "off_paved": [], "collisions": [],
                                        "features": []}
    bar = None
    if progress and len(sizes) > 1:
        from tqdm import tqdm

        bar = tqdm(total=episodes, desc="simulate", unit="episode", leave=False)
    lanes = np.arange(L)[:, None, None]
    for size in sizes:
        d = simulate_road(road, policy, size, steps, rng, gamma, record=True,
                          progress=progress and bar is None)
        rec = d.records
        assert rec is not None  # record=True
        ends = rec.lane[None] == lanes  # (L, T, E)
        out["share"].append(ends.mean(axis=1).T)
        out["off_paved"].append((ends & np.asarray(off_paved(rec.terrain))[None]).mean(axis=1).T)
        out["collisions"].append((ends & rec.collision[None]).mean(axis=1).T)
        out["features"].append(d.features)
        if bar is not None:
            bar.update(size)
    if bar is not None:
        bar.close()
    return {k: np.concatenate(v) for k, v in out.items()}


def demo_table(road: Road, stats: dict, exact: dict, mu: np.ndarray) -> pd.DataFrame:
    """One row per lane, then ``total`` and ``no_collision``; for each quantity the Monte Carlo
    mean (``_mc``), its 95% half-width (``_ci95``) and the exact value (``_exact``; the feature
    also ``feature_exact_inf``, the infinite-horizon ``mu``). NaN where not applicable."""
    L = road.lanes
    names = feature_names(L)
    cols = {}
    nan = np.full(2, np.nan)
    for key, ex in (("share", exact["lane_share"]), ("off_paved", exact["lane_off_paved"]),
                    ("collisions", exact["lane_collisions"])):
        per_lane = stats[key]
        m, h = _mean_ci(per_lane)
        tm, th = _mean_ci(per_lane.sum(axis=1, keepdims=True))
        cols[f"{key}_mc"] = np.concatenate([m, tm, nan[:1]])
        cols[f"{key}_ci95"] = np.concatenate([h, th, nan[:1]])
        cols[f"{key}_exact"] = np.concatenate([ex, [ex.sum()], nan[:1]])
    f = stats["features"]
    m, h = _mean_ci(f)
    tm, th = _mean_ci(f[:, :L].sum(axis=1, keepdims=True))
    cols["feature_mc"] = np.concatenate([m[:L], tm, m[L:]])
    cols["feature_ci95"] = np.concatenate([h[:L], th, h[L:]])
    ft = exact["features"]
    cols["feature_exact"] = np.concatenate([ft[:L], [ft[:L].sum()], ft[L:]])
    cols["feature_exact_inf"] = np.concatenate([mu[:L], [mu[:L].sum()], mu[L:]])
    frame = pd.DataFrame(cols)
    frame.insert(0, "row", list(names[:L]) + ["total", names[L]])
    return frame


def _fmt(mean: float, half: float, exact: float, digits: int) -> tuple[str, str]:
    if np.isnan(mean):
        return "-", "-"
    return f"{mean:.{digits}f} ± {half:.{digits}f}", f"{exact:.{digits}f}"


def format_table(frame: pd.DataFrame) -> str:
    """The printed table: Monte Carlo ``mean ± 95% half-width`` beside the exact values."""
    rows = []
    for _, r in frame.iterrows():
        out = {"": r["row"]}
        for key, title, digits in (("share", "time share", 3), ("off_paved", "off-paved", 4),
                                   ("collisions", "collisions", 4), ("feature", "mu", 3)):
            mc, ex = _fmt(r[f"{key}_mc"], r[f"{key}_ci95"], r[f"{key}_exact"], digits)
            out[f"{title} MC"] = mc
            out[f"{title} exact"] = ex
        out["mu exact inf"] = f"{r['feature_exact_inf']:.3f}"
        rows.append(out)
    return pd.DataFrame(rows).to_string(index=False)


def check_config(config: DemoConfig) -> DemoConfig:
    """``config`` if it can be driven, else a one-line :class:`SettingError` naming the
    setting."""
    if config.episodes < 2:
        raise SettingError("episodes", f"{config.episodes}: need at least 2 episodes "
                                       "(for a confidence interval)")
    if config.steps < 1:
        raise SettingError("steps", f"{config.steps}: need at least 1 step")
    if config.policy not in POLICIES:
        raise SettingError("policy", f"{config.policy!r}: choose from {', '.join(POLICIES)}")
    return config


def demo(road: Road, config: DemoConfig, progress: bool = True) -> DemoResult:
    """Drive ``road`` as ``config`` says; the result's table (:func:`demo_table`) has one row
    per lane, a totals row and the no_collision feature, Monte Carlo (mean, 95% half-width)
    beside the exact model's ``config.steps``-step values and its infinite-horizon ``mu``."""
    policy = make_policy(road, config.policy)
    model = RoadModel.from_road(road, gamma=config.gamma)
    rng = generator(config.seed)
    stats = simulate_stats(road, policy, config.episodes, config.steps, rng, config.gamma,
                           progress=progress)
    exact = model.finite_horizon(policy, config.steps)
    mu = model.feature_expectations(policy)
    return DemoResult(road, config, demo_table(road, stats, exact, mu), stats)
