"""The run directories of Phase 1 and of the two commands beside it: the one writer (and reader)
of what :func:`lanegame.pipeline.basis.run_basis`, :func:`lanegame.pipeline.calibrate.calibrate`
and :func:`lanegame.pipeline.demo.demo` compute (those write nothing).

A basis run (``lanegame basis``; thesis 4.3), :func:`write_basis`:
DIR/policies/<road>.npz (the FIRST learner's stationary policy: the one Phase 2 uses; every
learner's policy is also in DIR/policies/<learner>/<road>.npz), DIR/basis.csv and
DIR/basis.parquet (one row per road and learner; columns
:data:`lanegame.pipeline.basis.COLUMNS`), DIR/figures/<road>.png (terrain, feature expectations
of expert, apprentice and random, lane usage and collisions per 100 steps, as thesis Figures
4.3-4.11), DIR/figures/<road>_game_value.png (MWAL's game value per iteration) and
DIR/manifest.json (settings, roads, ``mu_E`` and ``mu_E_true`` per road).
:func:`load_basis_result` reads one back into a :class:`~lanegame.pipeline.basis.BasisResult`.
While a run is unfinished its learned roads wait in DIR/.finished-roads/ (:func:`checkpointer`,
:func:`load_finished`), so that an interrupted run resumes where it stopped.

Phase 2's input is read from such a run by :func:`load_basis` (a
:class:`~lanegame.pipeline.values.Basis`: DIR/policies/<road>.npz, the first learner's), or
made in memory from a :class:`~lanegame.pipeline.basis.BasisResult` by :func:`basis_of`; the
paths of a basis run are named here once (:func:`policy_path`).

A calibration (``lanegame calibrate``): DIR/calibration.json and DIR/manifest.json
(:func:`write_calibration`, :func:`load_calibration_result`); the grid's traffic in it is read
by :func:`load_calibration` (a :class:`~lanegame.pipeline.values.Calibration`). A drive
(``lanegame demo``): DIR/demo.csv and DIR/manifest.json (:func:`write_demo`,
:func:`load_demo_result`).
"""

from __future__ import annotations

import io
import json
import math
import pickle
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, fields, replace
from pathlib import Path

import numpy as np

from ..errors import SettingError, UserError
from ..grid.space import Policy, feature_names
from ..pipeline.basis import BasisConfig, BasisResult, RoadPlot, RoadResult, run_basis
from ..pipeline.calibrate import CalibrateConfig, CalibrationResult
from ..pipeline.demo import DemoConfig, DemoResult
from ..pipeline.values import Basis, Calibration
from ..road import natural_key
from ..runio import atomic_write_bytes, atomic_write_text, read_checkpoint, write_manifest
from ..scenarios import Road, load_road
from ..traffic import parse_traffic
from .files import write_policy

__all__ = ["PARTIAL", "POLICIES", "basis_of", "below_expert", "checkpointer",
           "game_value_figure", "learn_and_write", "load_basis", "load_basis_result",
           "load_calibration", "load_calibration_result", "load_demo_result", "load_finished",
           "policy_path", "read_json_object", "road_figure", "write_basis", "write_calibration",
           "write_demo", "write_primitive"]

#: A basis run's policies: ``DIR/policies/<road>.npz`` (the first learner's, Phase 2's input)
#: and ``DIR/policies/<learner>/<road>.npz`` (every learner's).
POLICIES = "policies"


def policy_path(run: Path, road: str, learner: str | None = None) -> Path:
    """Where a basis run ``run`` keeps the policy of ``road`` (the first learner's, or
    ``learner``'s)."""
    d = Path(run) / POLICIES
    return (d if learner is None else d / learner) / f"{road}.npz"

# finished roads of an unfinished run, one pickle each (written and read only by this module,
# inside the run's own staging directory), so that Ctrl-C keeps them and --resume skips them
PARTIAL = ".finished-roads"


# -- checkpoints of an unfinished basis run --------------------------------------------------------
def _checkpoint_key(road: Road, cfg: BasisConfig) -> dict:
    # what a finished road's result depends on (not the worker count or the figures)
    return {"road": road, "config": {k: v for k, v in asdict(cfg).items()
                                     if k not in ("workers", "figures")}}


def load_finished(out: Path, roads: list[Road], cfg: BasisConfig) -> dict[str, RoadResult]:
    """The roads of ``roads`` that an interrupted run into ``out`` learned with the settings of
    ``cfg`` (:func:`checkpointer`), by name; absent or unreadable checkpoints are left out."""
    found = {}
    for road in roads:
        saved = read_checkpoint(Path(out) / PARTIAL / f"{road.name}.pkl", RoadResult)
        key = _checkpoint_key(road, cfg)  # absent, unreadable or other: learn the road again
        if saved is not None and all(saved.get(k) == v for k, v in key.items()):
            found[road.name] = saved["result"]
    return found


def checkpointer(out: Path, cfg: BasisConfig) -> Callable[[Road, RoadResult], None]:
    """The ``finished`` callback of :func:`~lanegame.pipeline.basis.run_basis` that saves each
    learned road into ``out`` for :func:`load_finished`."""
    def save(road: Road, result: RoadResult) -> None:
        atomic_write_bytes(Path(out) / PARTIAL / f"{road.name}.pkl",
                           pickle.dumps({**_checkpoint_key(road, cfg), "result": result}))

    return save


# -- figures -------------------------------------------------------------------------------------
_COLOURS = {"expert": "tab:red", "apprentice": "tab:green", "random": "tab:blue"}


def road_figure(road: Road, plot: RoadPlot, learner: str) -> bytes:
    """Thesis Figures 4.3-4.11: (a) terrain, (b) feature expectations of expert, apprentice and
    random, (c) lane usage and collisions per lane in a 100-step drive (exact expectations)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .figures import draw_terrain, png_bytes

    fig = Figure(figsize=(13, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3, gridspec_kw={"width_ratios": [0.8, 1.6, 1.6]})
    draw_terrain(axes[0], road, f"(a) {road.name}")
    names = feature_names(road.lanes)
    x = np.arange(len(names))
    labels = {"expert": "expert", "apprentice": f"apprentice ({learner})", "random": "random"}
    for j, who in enumerate(("expert", "apprentice", "random")):
        axes[1].bar(x + (j - 1) * 0.27, plot.mu[who], 0.27, color=_COLOURS[who],
                    label=labels[who])
    axes[1].set_xticks(x, names, rotation=20)
    axes[1].axhline(0, color="black", linewidth=0.6)
    axes[1].set_ylabel("feature expectation mu")
    axes[1].set_title("(b) feature expectations")
    axes[1].legend(fontsize=8)
    lanes = np.arange(road.lanes)
    ax = axes[2]
    for j, who in enumerate(("expert", "apprentice", "random")):
        ax.bar(lanes + (j - 1) * 0.27, 100 * plot.lane_share[who], 0.27,
               color=_COLOURS[who], alpha=0.8, label=f"{labels[who]}")
        ax.bar(lanes + (j - 1) * 0.27, 100 * plot.collisions[who], 0.27, color="black",
               alpha=0.9)
    ax.set_xticks(lanes, [str(k + 1) for k in lanes])
    ax.set_xlabel("lane (black: collisions)")
    ax.set_ylabel("steps in 100")
    ax.set_title("(c) lane usage and collisions")
    ax.legend(fontsize=8)
    return png_bytes(fig, dpi=100)


def game_value_figure(road: Road, plot: RoadPlot, title: str) -> bytes:
    """MWAL's game value of the running mixture per iteration, beside v* and the expert's."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .figures import png_bytes

    fig = Figure(figsize=(6, 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for label, curve in plot.curves.items():
        ax.plot(np.arange(1, len(curve) + 1), curve, label=label)
    ax.axhline(plot.lpal_value, color="black", linestyle="--", label="v* (LPAL)")
    ax.axhline(plot.expert_game_value, color="tab:red", linestyle=":", label="expert")
    ax.text(0.02, 0.03, f"Hedge regret bound at T = {len(next(iter(plot.curves.values())))}:"
            f" v* - {plot.bound:.1f}", transform=ax.transAxes, fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("iteration t")
    ax.set_ylabel("game value min_i (mu - mu_E)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return png_bytes(fig, dpi=100)


# -- a basis run ---------------------------------------------------------------------------------
def write_primitive(policy: Policy, road_name: str, out: Path) -> Path:
    """``policy`` as the primitive of road ``road_name`` in the basis directory ``out``:
    ``out/policies/<road>.npz``, the file Phase 2 reads. Returns its path."""
    path = policy_path(out, road_name)
    write_policy(policy, path)
    return path


def _write_road(res: RoadResult, cfg: BasisConfig, out: Path) -> None:
    """One road's policies (the first learner's also at policies/<road>.npz) and figures."""
    road = res.road
    for j, (learner, pol) in enumerate(res.policies.items()):
        if j == 0:
            write_primitive(pol, road.name, out)
        write_policy(pol, policy_path(out, road.name, learner))
    if cfg.figures and res.plot is not None:
        atomic_write_bytes(out / "figures" / f"{road.name}.png",
                           road_figure(road, res.plot, cfg.learners[0]))
        if res.plot.curves:
            atomic_write_bytes(out / "figures" / f"{road.name}_game_value.png",
                               game_value_figure(road, res.plot,
                                                 f"{road.name}: MWAL ({cfg.solver}), "
                                                 f"T = {cfg.iterations}"))


def write_basis(result: BasisResult, out: Path, started: float | None = None):
    """Write the basis run ``result`` into ``out`` (module docstring; figures when
    ``result.config.figures`` and the result holds their data) and drop the checkpoints of
    its unfinished run. ``started``: the run's start for the manifest (a ``time.time()``;
    default the learning's). Returns the basis table (one row per road and learner)."""
    out, cfg = Path(out), result.config
    table = result.table()
    for res in result.results:
        _write_road(res, cfg, out)
    atomic_write_text(out / "basis.csv", table.to_csv(index=False))
    buf = io.BytesIO()
    table.to_parquet(buf, index=False)
    atomic_write_bytes(out / "basis.parquet", buf.getvalue())
    extra = {"roads": [r.name for r in result.roads],
             "mu_E": {r.road.name: r.mu_E for r in result.results},
             "mu_E_true": {r.road.name: r.mu_E_true for r in result.results},
             "policies": "policies/<road>.npz: first learner " + cfg.learners[0]}
    write_manifest(out, "basis", cfg, cfg.seed,
                   result.started if started is None else started,
                   json.loads(json.dumps(extra, default=lambda v: v.tolist())))
    shutil.rmtree(out / PARTIAL, ignore_errors=True)  # complete: the checkpoints are done with
    return table


def learn_and_write(roads: list[Road], cfg: BasisConfig, out: Path, started: float,
                    progress: bool = True, checkpoint: bool = False):
    """Learn ``roads`` and write the basis run into ``out`` (what ``lanegame basis`` does; the
    former ``pipeline.basis.write_basis``); ``checkpoint``: save each learned road and reuse
    those an interrupted run saved. Returns the basis table."""
    done = load_finished(out, roads, cfg) if checkpoint else None
    result = run_basis(roads, cfg, progress=progress, done=done,
                       finished=checkpointer(out, cfg) if checkpoint else None)
    return write_basis(result, out, started)


def read_json_object(path: Path) -> dict:
    """The JSON object in the file ``path``; a one-line :class:`UserError` naming the file
    when it is missing, not JSON or not an object."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{path}: not a JSON file ({exc})") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a JSON object")
    return data


# -- Phase 2's input: the basis ------------------------------------------------------------------
def _not_a_basis(d: Path) -> str:
    """What ``d`` is instead of a basis, and advice that the run-directory rule accepts:
    ``lanegame basis --out d`` only when ``d`` is empty (an occupied directory is refused)."""
    try:
        command = json.loads((d / "manifest.json").read_text()).get("command")
    except (OSError, ValueError, AttributeError):
        command = None
    if command:
        return (f"it holds a `lanegame {command}` run; give the output directory of `lanegame "
                f"basis`, or run `lanegame basis --out NEWDIR` and pass NEWDIR as `basis`")
    if any(d.iterdir()):
        return "run `lanegame basis --out NEWDIR` and pass NEWDIR as `basis`"
    return f"run `lanegame basis --out {d}` first"


def _provenance(d: Path) -> dict:
    """The basis run's ``command`` and settings from its manifest (empty when it has none)."""
    try:
        man = json.loads((d / "manifest.json").read_text())
    except (OSError, ValueError):
        return {}
    return {k: man[k] for k in ("command", "config") if isinstance(man, dict) and k in man}


def load_basis(basis_dir, use: Sequence[str] | None = None, setting: str = "basis") -> Basis:
    """The :class:`~lanegame.pipeline.values.Basis` of the basis run ``basis_dir`` (``lanegame
    basis``): the primitives in ``DIR/policies/<name>.npz`` in natural name order, or in the
    order of ``use`` (:meth:`Basis.subset`). Every file is read and checked once; a missing
    directory, a directory without policies or a damaged file is a one-line
    :class:`SettingError` of ``setting`` naming the path."""
    d = Path(basis_dir)
    if not d.is_dir():
        raise SettingError(setting, "no such directory", d)
    pdir = d / POLICIES
    files = {p.stem: p for p in pdir.glob("*.npz")} if pdir.is_dir() else {}
    if not files:
        raise SettingError(setting, f"no policies/<road>.npz files ({_not_a_basis(d)})", d)
    if use:
        missing = [u for u in use if u not in files]
        if missing:
            raise SettingError("use", f"unknown basis polic{'y' if len(missing) == 1 else 'ies'} "
                                      f"{', '.join(missing)} (the basis in {d} has "
                                      f"{', '.join(sorted(files, key=natural_key))})")
        names = list(dict.fromkeys(use))
    else:
        names = sorted(files, key=natural_key)
    policies = []
    for name in names:
        try:
            pol = Policy.load(files[name])
        except (OSError, ValueError, KeyError) as exc:  # a damaged or foreign file
            raise SettingError(setting, f"not a policy file ({exc})", files[name]) from None
        policies.append(replace(pol, name=name, normalise=False))
    return Basis(tuple(names), tuple(policies), str(basis_dir), _provenance(d))


def basis_of(result: BasisResult, source: str | Path = "") -> Basis:
    """The :class:`~lanegame.pipeline.values.Basis` Phase 1 learned, in memory: each road's
    first learner's policy (the one ``DIR/policies/<road>.npz`` holds), named by its road, in
    natural order, with the metadata as its file keeps it; ``source``: where it is written,
    for messages. The same value :func:`load_basis` reads back from the run written from
    ``result`` (a test checks it)."""
    by_name = {r.road.name: next(iter(r.policies.values())) for r in result.results}
    names = sorted(by_name, key=natural_key)
    policies = tuple(replace(by_name[n], name=n,
                             meta=json.loads(json.dumps(by_name[n].meta, default=str)),
                             normalise=False)
                     for n in names)
    return Basis(tuple(names), policies, str(source),
                 {"command": "basis", "config": json.loads(json.dumps(
                     asdict(result.config), default=str))})


def _started(manifest: dict) -> float:
    try:
        return time.mktime(time.strptime(manifest["started"], "%Y-%m-%dT%H:%M:%S"))
    except (KeyError, TypeError, ValueError):
        return 0.0


def _basis_config(path: Path, data) -> BasisConfig:
    names = {f.name for f in fields(BasisConfig)}
    if not isinstance(data, dict) or not set(data) <= names:
        raise UserError(f"{path}: config: not the settings of a lanegame basis run")
    return BasisConfig(**{**data, "learners": tuple(data.get("learners", ("mwal",))),
                          "demo_traffic": parse_traffic(data.get("demo_traffic", "thesis"),
                                                        "demo_traffic")})


def load_basis_result(run: Path, roads: list[Road] | None = None) -> BasisResult:
    """The basis run in directory ``run`` (written by :func:`write_basis`) as the
    :class:`~lanegame.pipeline.basis.BasisResult` it was written from: settings, per road the
    rows (from basis.parquet, exact), every learner's policy, ``mu_E`` and ``mu_E_true``;
    the figures' data is not kept (``plot`` None). ``roads``: the run's roads, when they are
    road files rather than built-in names. Anything missing is a one-line :class:`UserError`."""
    import pandas as pd

    run = Path(run)
    manifest = read_json_object(run / "manifest.json")
    if manifest.get("command") != "basis":
        raise UserError(f"{run / 'manifest.json'}: command: not a lanegame basis run")
    cfg = _basis_config(run / "manifest.json", manifest.get("config"))
    names = list(manifest.get("roads", []))
    by_name = {r.name: r for r in roads or []}
    try:
        table = pd.read_parquet(run / "basis.parquet")
        results = []
        for name in names:
            road = by_name.get(name) or load_road(name)
            rows = tuple(r for r in table.to_dict("records") if r["road"] == name)
            policies = {learner: Policy.load(policy_path(run, name, learner))
                        for learner in cfg.learners}
            results.append(RoadResult(road, rows, policies,
                                      np.asarray(manifest["mu_E"][name], dtype=float),
                                      np.asarray(manifest["mu_E_true"][name], dtype=float)))
    except (OSError, KeyError, ValueError) as exc:
        raise UserError(f"{run}: not a complete lanegame basis run ({exc})") from None
    return BasisResult(tuple(r.road for r in results), cfg, tuple(results), _started(manifest),
                       float(manifest.get("seconds", 0.0)))


def below_expert(table, margin: float = 0.01) -> list[str]:
    """One line per apprentice whose long-run equal-weights reward per step is below the
    expert's by more than ``margin`` (the Phase 1 quality bar; docs/pipeline.md, "Phase 1",
    and docs/model.md section 3.10 explain why the game's answer can miss it on R6)."""
    low = table[table.apprentice_reward < table.expert_reward - margin]
    return [f"note: {r.learner} on {r.road} scores {r.apprentice_reward:.4f} per step in the "
            f"long run, more than {margin} below the expert's {r.expert_reward:.4f}"
            for r in low.itertuples()]


# -- a calibration -------------------------------------------------------------------------------
def write_calibration(result: CalibrationResult, path: Path, started: float) -> Path:
    """``path`` (the calibration JSON, :meth:`CalibrationResult.as_dict`) and the manifest
    beside it (``started``: the run's start, a ``time.time()``). Returns ``path``."""
    path = Path(path)
    atomic_write_text(path, json.dumps(result.as_dict(), indent=2) + "\n")
    write_manifest(path.parent, "calibrate", result.config, result.config.seed, started,
                   {"calibration": path.name})
    return path


def load_calibration_result(path: Path) -> CalibrationResult:
    """The :class:`CalibrationResult` of a calibration JSON written by
    :func:`write_calibration` (its settings from the manifest beside it)."""
    path = Path(path)
    data = read_json_object(path)
    config = read_json_object(path.parent / "manifest.json").get("config", {})
    try:
        cfg = CalibrateConfig(**{**config, "roads": tuple(config["roads"]),
                                 "traffic": parse_traffic(config.get("traffic", "thesis"))})
        return CalibrationResult.from_dict(data, cfg)
    except (KeyError, TypeError) as exc:
        raise UserError(f"{path}: not a lanegame calibrate result ({exc})") from None


def load_calibration(path) -> Calibration:
    """The grid's traffic of a ``lanegame calibrate`` result (``calibration.json``):
    ``spawn_probability``, ``lane_weights`` (L,) and the ``traffic`` mode it observed
    (``thesis`` for older files), as a :class:`~lanegame.pipeline.values.Calibration`;
    anything else is a one-line :class:`UserError` naming the file."""
    p = Path(path)
    data = read_json_object(p)
    sp = data.get("spawn_probability")
    if isinstance(sp, bool) or not isinstance(sp, (int, float)) or not 0 <= sp <= 1:
        raise UserError(f"{p}: spawn_probability: expected a number in [0, 1], got {sp!r}")
    w = data.get("lane_weights")
    if (not isinstance(w, list) or not w or any(isinstance(v, bool) or not isinstance(
            v, (int, float)) or v < 0 or not math.isfinite(v) for v in w) or sum(w) <= 0):
        raise UserError(f"{p}: lane_weights: expected a list of non-negative numbers, "
                        f"not all zero, got {w!r}")
    return Calibration(float(sp), tuple(float(v) for v in w),
                       str(data.get("traffic", "thesis")), str(path))


# -- a drive -------------------------------------------------------------------------------------
def write_demo(result: DemoResult, out: Path, started: float) -> list[Path]:
    """``out/demo.csv`` (the result's table) and ``out/manifest.json``; returns both paths."""
    out = Path(out)
    atomic_write_text(out / "demo.csv", result.table.to_csv(index=False))
    manifest = write_manifest(out, "demo", result.config, result.config.seed, started,
                              {"road_source": result.road.source, "gamma_T": result.gamma_T})
    return [out / "demo.csv", manifest]


def load_demo_result(run: Path) -> DemoResult:
    """The :class:`DemoResult` of a ``lanegame demo`` run directory (no per-episode
    statistics: ``stats`` None; the road from the config's ``road``)."""
    import pandas as pd

    run = Path(run)
    config = read_json_object(run / "manifest.json").get("config", {})
    try:
        cfg = DemoConfig(**config)
        return DemoResult(load_road(cfg.road), cfg, pd.read_csv(run / "demo.csv"))
    except (OSError, KeyError, TypeError) as exc:
        raise UserError(f"{run}: not a lanegame demo run ({exc})") from None
