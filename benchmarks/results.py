"""Regenerate the results page, ``docs/results.md``, and the figure ``docs/figures/drive.png``.

    python benchmarks/results.py                       # everything, the full budgets
    python benchmarks/results.py --only simulator,env  # rerun these, keep the others' data
    python benchmarks/results.py --smoke               # tiny budgets into a temporary folder
    python benchmarks/results.py --render              # rewrite the page from the stored data

Each section runs one measurement (``lanegame reproduce`` or a ``benchmarks/bench_*.py``
script) and keeps its JSON output, with the date, the commit, the machine (cores, load
average before and after) and the command, in ``benchmarks/results/<section>.json``. The
page is then written from those files only, so every figure in it comes from this script;
``--only`` reruns some sections and re-renders the others from their stored data.

``--smoke`` runs every section on a tiny budget (seconds to a minute) into ``--out``'s folder
(default: a new temporary folder) and never touches ``docs/``: it checks that the script and
the measurements it calls still work; its figures mean nothing.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
PAGE = ROOT / "docs" / "results.md"
DATA = BENCH / "results"
FIGURE = ROOT / "docs" / "figures" / "drive.png"
FIGURE_ROAD = "road6"

# the columns of the provenance table every section carries (tests/test_docs_results.py)
META_COLUMNS = ("date (UTC)", "commit", "machine", "load before / after", "command")


@dataclass(frozen=True)
class Section:
    """One measurement: ``run(smoke, work)`` returns ``(command, result)``; ``render(result)``
    returns the section's Markdown table(s)."""

    name: str
    title: str
    text: str
    run: Callable[[bool, Path], tuple[str, dict]]
    render: Callable[[dict], str]


# --- running -------------------------------------------------------------------------------

def _bench(script: str, args: list[str], smoke_args: list[str] | None = None):
    """A section runner for ``benchmarks/<script>`` (one JSON object on stdout)."""

    def run(smoke: bool, work: Path) -> tuple[str, dict]:
        argv = [f"benchmarks/{script}", *(smoke_args if smoke and smoke_args is not None
                                          else ["--smoke"] if smoke else args)]
        env = dict(os.environ, MPLBACKEND="Agg", SDL_VIDEODRIVER="dummy")
        r = subprocess.run([sys.executable, *argv], cwd=ROOT, capture_output=True, text=True,
                           env=env, check=False)
        if r.returncode != 0:
            raise SystemExit(f"results: {script} exited {r.returncode}:\n{r.stderr[-2000:]}")
        return "python " + shlex.join(argv), json.loads(r.stdout)

    return run


def _run_reproduce(smoke: bool, work: Path) -> tuple[str, dict]:
    """``lanegame reproduce`` (smoke: a tiny reproduction on two roads with a one-iteration
    basis), read back from its run directory; also draws the README's figure."""
    import pandas as pd

    out = work / "reproduce"
    t0 = time.time()
    if smoke:
        from lanegame.learning.composition import CompositionConfig
        from lanegame.pipeline.evaluate import EvaluateConfig
        from lanegame.pipeline.reproduce import ReproduceConfig, reproduce

        sys.path.insert(0, str(BENCH))
        from bench_reproduce import standin_basis  # each basis road's expert as its primitive

        cfg = ReproduceConfig(
            experiments=(), roads=(FIGURE_ROAD,),
            evaluate=EvaluateConfig(steps=60, replicates=2, nature_table=False,
                                    composition=CompositionConfig(iterations=3,
                                                                  refresh_every=3)),
            quick=True)
        out.mkdir(parents=True)
        import contextlib

        with contextlib.redirect_stdout(sys.stderr):
            from lanegame.evaluation.runs import write_reproduction

            write_reproduction(reproduce(cfg, standin_basis(work / "standin-basis"), workers=1),
                               out)
        command = "python benchmarks/results.py --smoke (the experts as the basis, one road)"
    else:
        argv = ["lanegame", "reproduce", "--out", str(out)]
        r = subprocess.run([sys.executable, "-m", "lanegame.cli", *argv[1:]], cwd=ROOT,
                           env=dict(os.environ, MPLBACKEND="Agg"), check=False,
                           stdout=sys.stderr)
        if r.returncode != 0:
            raise SystemExit(f"results: lanegame reproduce exited {r.returncode}")
        command = "lanegame reproduce --out RUN"
    wall = time.time() - t0
    from lanegame.evaluation.thesis_targets import targets
    from lanegame.pipeline.roles import Role, is_primitive, role_of

    ev = out / "evaluation"
    metrics = pd.read_csv(ev / "metrics.csv")
    gaps = pd.read_csv(ev / "gaps.csv")
    composites = [p for p in dict.fromkeys(metrics.policy) if role_of(p) is Role.COMPOSITE]
    comparisons = pd.read_csv(ev / "comparisons.csv")
    summary = {}
    for c in composites:
        # the paired verdicts against the best primitive (not overlapping intervals)
        t = targets(metrics, c, gaps, comparisons)
        summary[c] = {"reward_ok": t["reward_ok"], "roads": t["roads"],
                      "off_paved_best": t["off_paved_best"],
                      "mean_margin": t["mean_margin"],
                      "thesis_off_paved_best": t["thesis_off_paved_best"],
                      "mean_gap_closed": float(t["table"].get("gap_closed",
                                                              pd.Series(dtype=float)).mean())}
    per_road = []
    head = composites[0]
    for road, g in metrics.groupby("road", sort=False):
        g = g.set_index("policy")
        prim = g[[is_primitive(p) for p in g.index]]
        best = prim.reward_per_step.idxmax()
        gap = gaps[(gaps.road == road) & (gaps.policy == head)].gap_closed
        per_road.append({
            "road": road, "composite": head,
            "composite_reward": float(g.at[head, "reward_per_step"]),
            "composite_ci95": float(g.at[head, "reward_ci95"]),
            "best_primitive": best, "primitive_reward": float(prim.at[best, "reward_per_step"]),
            "optimal_reward": float(g.at["optimal", "reward_per_step"])
            if "optimal" in g.index else None,
            "gap_closed": float(gap.iloc[0]) if len(gap) else None,
            "composite_off_paved": float(g.at[head, "off_paved_rate"]),
            "primitive_off_paved_min": float(prim.off_paved_rate.min()),
            "composite_collisions": float(g.at[head, "collision_rate"])})
    figure_road = FIGURE_ROAD if FIGURE_ROAD in set(metrics.road) else per_road[0]["road"]
    drive = draw_drive(out, figure_road, head, work / "drive.png")
    man = json.loads((out / "manifest.json").read_text())
    return command, {"wall_seconds": round(wall, 1), "steps": int(metrics.steps.iloc[0]),
                     "replicates": int(metrics.replicates.iloc[0]), "summary": summary,
                     "roads": per_road, "drive": drive,
                     "times": {k: round(float(v), 1) for k, v in man.get("times", {}).items()},
                     "pairing": pairing(pd.read_csv(ev / "replicates.csv"), composites)}


def pairing(reps, composites: list[str]) -> dict:
    """What common random numbers gain: per composite, over the roads, the paired t
    half-width of (composite - best primitive) reward per step against Welch's unpaired
    half-width of the same drives (``lanegame.stats.paired`` / ``welch_half``)."""
    import numpy as np

    from lanegame.pipeline.roles import is_primitive
    from lanegame.stats import paired, welch_half

    out = {}
    for c in composites:
        ratios = []
        for _, g in reps.groupby("road", sort=False):
            w = g.pivot_table(index="policy", columns="replicate", values="reward_per_step")
            prims = [p for p in w.index if is_primitive(p)]
            if c not in w.index or not prims:
                continue
            best = w.loc[prims].mean(axis=1).idxmax()
            a, b = w.loc[c].to_numpy(), w.loc[best].to_numpy()
            pr = paired(a, b)
            ratios.append((pr.high - pr.low) / 2 / welch_half(a, b))
        r = np.array(ratios)
        out[c] = {"median_ratio": float(np.median(r)), "roads": int(r.size),
                  "at_most_half": int((r <= 0.5).sum())}
    return out


def draw_drive(run: Path, road_name: str, policy: str, path: Path) -> dict:
    """The README's figure: ``road_name``'s terrain (lanegame's own terrain drawing) with one
    lap of ``policy``'s drive on the grid, taken after three laps of warm-up (seed 0), and its
    collisions marked. Returns what the caption states."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from lanegame.evaluation.figures import draw_terrain, png_bytes, terrain_legend_handles
    from lanegame.grid import Policy
    from lanegame.grid.simulator import simulate_road
    from lanegame.scenarios import load_road

    road = load_road(road_name)
    suffix = {"composite": "", "composite-purified": "_purified",
              "composite-assigned": "_assigned"}.get(policy, "")
    pol = Policy.load(run / "evaluation" / "composites" / f"{road_name}{suffix}.npz")
    n = road.rows
    rec = simulate_road(road, pol, episodes=1, steps=4 * n, rng=np.random.default_rng(0),
                        record=True).records
    lap = slice(3 * n, 4 * n)
    lanes = rec.lane[lap, 0].astype(int)
    prev = rec.prev_lane[lap, 0].astype(int)
    rows = rec.row[lap, 0].astype(int)
    hit = rec.collision[lap, 0].astype(bool)
    fig = Figure(figsize=(4.6, 0.32 * n + 2.4), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    draw_terrain(ax, road, title=f"{road.name}: one lap of {policy}", legend=False)
    xs, ys = [], []
    for r, a, b in zip(rows, prev, lanes, strict=True):
        xs += [a, b]
        ys += [r - 0.45, r + 0.45]
    handles = terrain_legend_handles()
    handles += ax.plot(xs, ys, color="tab:blue", linewidth=2.2, label="the car's lane")
    if hit.any():
        handles += ax.plot(lanes[hit], rows[hit], "x", color="tab:red", markersize=9, mew=2.5,
                           label="collision")
    # under the lane axis, clear of its label, so that no cell is hidden
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.0), borderaxespad=4.6,
              fontsize=7, frameon=False, ncols=2)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(png_bytes(fig, dpi=110))
    return {"road": road.name, "policy": policy, "rows": n, "collisions": int(hit.sum()),
            "off_paved_steps": int((rec.terrain[lap, 0] <= 0).sum())}


# --- rendering -----------------------------------------------------------------------------

def _table(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join("" if v is None else str(v) for v in row) + " |" for row in rows]
    return "\n".join(out)


def _f(x, digits: int = 3) -> str:
    return "" if x is None else f"{x:.{digits}f}"


def _rate(x) -> str:
    return "" if x is None else f"{x:,.0f}"


def render_reproduce(r: dict) -> str:
    summary = _table(
        ["composite", "roads not worse than the best primitive (paired t interval)",
         "lowest off-paved rate",
         "mean margin over the best primitive", "mean share of the random-to-optimal gap"],
        [[f"`{c}`", f"{s['reward_ok']} of {s['roads']}", f"{s['off_paved_best']} of "
          f"{s['roads']}", _f(s["mean_margin"]), f"{100 * s['mean_gap_closed']:.1f}%"]
         for c, s in r["summary"].items()])
    roads = _table(
        ["road", "composite reward per step", "best primitive", "its reward", "optimal",
         "gap closed", "off-paved: composite / best primitive", "collisions per step"],
        [[x["road"], f"{_f(x['composite_reward'])} ± {_f(x['composite_ci95'])}",
          x["best_primitive"], _f(x["primitive_reward"]), _f(x["optimal_reward"]),
          "" if x["gap_closed"] is None else f"{100 * x['gap_closed']:.1f}%",
          f"{_f(x['composite_off_paved'])} / {_f(x['primitive_off_paved_min'])}",
          _f(x["composite_collisions"], 4)] for x in r["roads"]])
    d = r["drive"]
    times = r.get("times", {})
    steps = ", ".join(f"{k} {times[k]:.0f} s" for k in ("basis", "compositions", "evaluation",
                                                        "report") if k in times)
    pairing = ""
    if r.get("pairing"):
        pairing = (
            "\n\nWhat common random numbers gain (every policy meets the same traffic in "
            "replicate j): the paired t half-width of composite minus the best primitive "
            "against Welch's unpaired half-width of the same drives, over the roads.\n\n"
            + _table(["composite", "median paired / unpaired half-width",
                      "roads at or under 0.5"],
                     [[f"`{c}`", _f(p["median_ratio"], 2),
                       f"{p['at_most_half']} of {p['roads']}"]
                      for c, p in r["pairing"].items()]))
    return (f"Wall time of the whole run: **{r['wall_seconds']:.0f} s**"
            + (f" ({steps})" if steps else "") + f"; drives of "
            f"{r['steps']} steps x {r['replicates']} seeds per policy and road.\n\n"
            f"{summary}{pairing}\n\n"
            f"Per road, the first composite (`{r['roads'][0]['composite']}`):\n\n"
            f"{roads}\n\n"
            f"The figure `docs/figures/drive.png` (in the README) is {d['road']} with one lap "
            f"of `{d['policy']}` from this run ({d['rows']} rows, {d['off_paved_steps']} "
            f"off-paved steps, {d['collisions']} collisions).")


#: run directories of the full-budget suites to read (``--compare-run``, ``--robustness-run``):
#: each takes an hour or more, so the agreement section reads them rather than running them
SUITE_RUNS: dict[str, Path] = {}

_SMOKE_SUITE = """name = "agreement-smoke"
description = "results.py --smoke: one road on SUMO and the grid calibrated on it"
basis = ["R4", "R6"]
roads = ["road6"]

[batch]
kind = "evaluate"
backends = ["sumo", "grid-calibrated"]
calibrate = ["sumo"]
learners = ["mwal"]
seeds = [0]

[batch.settings]
steps = 60
replicates = 2
iterations = 3
basis_iterations = 2
demos = 5
calibration_steps = 100
"""


def _agreement_of(run: Path) -> dict:
    """The equivalence tests' counts of one batch run directory (its agreement.csv), with the
    run's budget, date and wall time from its manifest."""
    import pandas as pd

    from lanegame.pipeline.verdicts import agreement_counts

    man = json.loads((run / "manifest.json").read_text())
    agr = pd.read_csv(run / "agreement.csv")
    counts = agreement_counts(agr)
    # the collision rows the tests call different: how much more (or less) the simulator
    # collides than the grid predicts, as the median ratio per simulator and traffic mode
    coll = agr[(agr.metric == "collision_rate") & (agr.verdict == "different")]
    ratio = {f"{sim} {mode}": float((g.sim_mean / g.grid_exact).median())
             for (sim, mode), g in coll.groupby(["simulator", "traffic"], sort=False)}
    return {"collision_ratio": ratio,
            "suite": man.get("suite"), "settings": man.get("settings", {}),
            "started": man.get("started"), "seconds": man.get("seconds"),
            "quick": bool(man.get("config", {}).get("quick")),
            "counts": counts[["simulator", "traffic", "rows", "equivalent", "different",
                              "collision_rate_different", "inconclusive",
                              "median_drives"]].to_dict("records")}


def _run_agreement(smoke: bool, work: Path) -> tuple[str, dict]:
    """The calibrated grid against each simulator as equivalence tests (docs/model.md section
    9): ``lanegame batch compare --quick`` run here (smoke: a one-road suite), and the
    full-budget ``compare`` and ``robustness`` runs named by ``--compare-run`` and
    ``--robustness-run``, read from their directories."""
    out = work / "compare-quick"
    if smoke:
        suite = work / "agreement-smoke.toml"
        suite.write_text(_SMOKE_SUITE, encoding="utf-8")
        argv = [str(suite), "--workers", "1"]
        command = "python benchmarks/results.py --smoke (one road, SUMO and calibrated grid)"
    else:
        argv = ["compare", "--quick", "--workers", "2"]
        command = "lanegame batch compare --quick --workers 2 --out RUN"
    r = subprocess.run([sys.executable, "-m", "lanegame.cli", "batch", *argv, "--out",
                        str(out)], cwd=ROOT, env=dict(os.environ, MPLBACKEND="Agg"),
                       check=False, stdout=sys.stderr)
    if r.returncode != 0:
        raise SystemExit(f"results: lanegame batch exited {r.returncode}")
    from lanegame.pipeline.verdicts import MARGINS

    runs = {"quick": _agreement_of(out)}
    for name, d in SUITE_RUNS.items():
        runs[name] = _agreement_of(d)
        command += f"; read {name} run started {runs[name]['started']}"
    return command, {"runs": runs, "margins": dict(MARGINS)}


_METRIC = {"off_paved_rate": "off-paved", "collision_rate": "collisions",
           "reward_per_step": "reward"}


def _collision_finding(r: dict) -> str:
    """The sentence on the collision rates the tests call different, if any run has them."""
    ratio = {k: v for run in r["runs"].values()
             for k, v in run.get("collision_ratio", {}).items()}
    if not ratio:
        return ""
    return (" Where the grid's collision rate is `different`, the simulator collides "
            + ", ".join(f"{v:.0f} times as often ({k})" for k, v in ratio.items())
            + " at the median: the grid's state has every car approach one row per step "
              "in its own lane, and has no place for cars at other speeds, bunched behind "
              "slower ones or changing lanes (docs/traffic.md section 2, what the grid cannot "
              "see). That is a finding about the grid's traffic model, not a failure of the "
              "test.")


def render_agreement(r: dict) -> str:
    rows = []
    for run in r["runs"].values():
        st = run.get("settings", {})
        budget = (f"`{run['suite']}`" + (" `--quick`" if run.get("quick") else "")
                  + f", {st.get('steps', '?')} x {st.get('replicates', '?')}")
        for c in run["counts"]:
            md = c.get("median_drives")
            rows.append([budget, c["simulator"], c["traffic"], c["rows"], c["equivalent"],
                         c["different"], c.get("collision_rate_different", ""),
                         c["inconclusive"],
                         f"{100 * c['inconclusive'] / c['rows']:.1f}%" if c["rows"] else "",
                         "" if md is None or md != md else f"{md:.0f}"])
    runs = [f"`{run['suite']}` ({run['started']}, {run['seconds'] / 60:.0f} min wall)"
            for run in r["runs"].values() if not run.get("quick") and run.get("seconds")]
    return (_table(["suite, steps x drives", "simulator", "traffic", "rows", "equivalent",
                    "different", "of them collision rates", "inconclusive",
                    "share inconclusive", "median drives to decide"], rows)
            + "\n\nA row is one (road, policy, metric): the simulator's per-drive rates "
              "against the calibrated grid's exact expectation, a TOST at 5% with the margins "
              "of docs/model.md section 9.4 (" + ", ".join(
                  f"{_METRIC.get(m, m)} {v:g}" for m, v in r["margins"].items())
            + " per step). The last column is the median, over the inconclusive rows, of the "
              "drives that would decide each at its observed spread."
            + _collision_finding(r)
            + (f" Full-budget runs read: {', '.join(runs)}." if runs else ""))


def render_simulator(r: dict) -> str:
    b, ref = r["batched"], r["reference_loop"]
    return _table(["quantity", "value"], [
        ["road, policy", f"{r['road']}, {r['policy']}"],
        ["batched simulator, steps/s", _rate(b["steps_per_s"])],
        ["batched, recording every step, steps/s", _rate(b.get("steps_per_s_with_records"))],
        ["one-step-at-a-time loop, steps/s", _rate(ref["steps_per_s"])],
        ["speed-up", f"{r['speedup']}x (target {r['target_speedup']}x)"]])


def render_model(r: dict) -> str:
    return _table(["quantity", "value"], [
        ["road (cars x lanes x rows)", f"{r['road']} ({' x '.join(map(str, r['shape_CLN']))})"],
        ["states", f"{r['states']:,}"],
        ["traffic matrix nonzeros", f"{r['traffic_nnz']:,}"],
        ["build", f"{r['build_s']:.3f} s"],
        ["build, peak Python allocations", f"{r['build_peak_tracemalloc_MiB']:.1f} MiB"],
        ["one Bellman backup (median)", f"{r['backup_bellman_max']['median_ms']:.2f} ms"],
        ["exact evaluation of the expert (median)",
         f"{r['evaluate_expert']['median_ms']:.1f} ms"]])


def render_env(r: dict) -> str:
    rows = [[f"native vector env (`vector_entry_point`), N = {r['num_envs']}",
             _rate(r["native_vector"]["steps_per_s"])],
            [f"`SyncVectorEnv` of `GridRoad-v0`, N = {r['num_envs']}",
             _rate(r["sync_vector"]["steps_per_s"])],
            ["one `GridRoad-v0` (`gym.make`, wrappers included)",
             _rate(r["single_env"]["steps_per_s"])]]
    if r.get("highway_env"):
        rows.append(["one `TerrainHighway-v0`", _rate(r["highway_env"]["steps_per_s"])])
    rows += [[f"native vector env, N = {n}", _rate(v)]
             for n, v in r.get("native_scaling_steps_per_s", {}).items()]
    return (_table(["environment", "steps/s"], rows)
            + f"\n\nNative over `SyncVectorEnv`: {r['speedup_vs_sync']}x (target "
              f"{r['target_speedup_vs_sync']}x).")


def render_sizes(r: dict) -> str:
    def cpu(s: dict, key: str) -> str:
        return "" if s.get(key) is None else f"{s[key]:.1f} s"

    return _table(
        ["lanes x D", "configurations", "states", "guard's estimate", "peak memory", "build",
         "learn", "learn (CPU)"],
        [[f"{s['lanes']} x {s['region_length']}", f"{s['configurations']:,}",
          f"{s['states']:,}", f"{s['estimate_mib']:.0f} MiB", f"{s['peak_rss_mib']:.0f} MiB",
          f"{s['build_s']:.2f} s", "" if s.get("learn_s") is None else f"{s['learn_s']:.1f} s",
          cpu(s, "learn_cpu_s")]
         for s in r["sizes"]]) + (
        f"\n\nLearning: MWAL with {r['iterations']} exact best responses on "
        f"{r['demos']} demonstrations; build and learn in wall time, learn (CPU) in the "
        "process's CPU time (the figure to read on a loaded machine). Peak memory (VmHWM) "
        "includes about 190 MiB of Python, the libraries and the compiled kernels, which the "
        "guard's estimate counts (`lanegame.grid.size.BASE_BYTES`).")


def render_sumo(r: dict) -> str:
    c, w = r["per_step_cpu_us"], r["per_step_us"]
    split = "simulationStep {simulationStep} + other SUMO calls {other_sumo_calls} + " \
            "lanegame {lanegame} = {total}"
    return _table(["quantity", "value"], [
        ["road, decisions per drive", f"{r['road']}, {r['steps']:,}"],
        ["bare `simulationStep` in the adapter's drives (CPU / wall)",
         f"{_rate(r['bare_steps_per_cpu_s'])} / {_rate(r['bare_steps_per_s'])} steps/s"],
        ["adapter decisions (CPU / wall)",
         f"{_rate(r['adapter_steps_per_cpu_s'])} / {_rate(r['adapter_steps_per_s'])} /s"],
        [f"slowdown, CPU / wall (target {r['target_slowdown']})",
         f"{r['slowdown_cpu']} / {r['slowdown']}"],
        ["slowdown with the step's timer counted as lanegame's (CPU / wall)",
         f"{r['slowdown_cpu_step_timed']} / {r['slowdown_step_timed']}"],
        ["per decision, CPU µs", split.format(**c)],
        ["per decision, wall µs", split.format(**w)],
        ["SUMO vehicles created (passed cars recycled)", f"{r['cars_created']}"],
        ["episode reset (`simulation.load`), mean / max", f"{r['reset_ms']} / "
         f"{r['reset_ms_max']} ms"]]) + (
        "\n\nThe CPU figures are this thread's time (libsumo runs in-process), less the "
        "timer's own cost; on a loaded machine they are the ones to read (the wall clock also "
        "counts the time other processes hold the cores). The ratios move by 10-20% from run "
        "to run on a loaded machine.")


def _us(x) -> str:
    return "" if x is None else (f"{x:,.0f}" if x >= 100 else f"{x:.1f}")


def render_kernels(r: dict) -> str:
    head = ["road", "layer", "operator", "numpy µs", "numba µs", "numba speed-up",
            "scipy.sparse µs (prebuilt)", "scipy.sparse µs (with build)"]
    rows = [[k["road"], f"{k['label']} {tuple(k['shape'])}", k["op"], _us(k["numpy_us"]),
             _us(k["numba_us"]), f"{k['numba_speedup']}x", _us(k["scipy_us"]),
             _us(k["scipy_with_build_us"])] for k in r["rows"]]
    c = r["compile"]
    names = {"cold_cache": "first run (empty numba cache: compiles)",
             "warm_cache": "later run (kernels loaded from the cache)",
             "numpy_reference": "`LANEGAME_KERNELS=numpy` (no numba)"}
    comp = _table(["`" + c["command"] + "`", "wall", "CPU"],
                  [[names[k], f"{c[k]['best_wall_s']:.2f} s", f"{c[k]['best_cpu_s']:.2f} s"]
                   for k in names])
    worst = max(k["numba_max_abs_diff"] for k in r["rows"])
    return (_table(head, rows)
            + "\n\nCPU time of one call on the calling thread, best of several loops (one BLAS "
              "thread; the kernels are serial). scipy.sparse: the lane shift as a sparse matrix "
              "built from the action blocks, applied by scipy's CSR product (prebuilt: what a "
              "lap repeated by GMRES could reuse). Largest difference of a compiled kernel from "
              f"the numpy reference: {worst:.1e}. (`--pythran` adds the same kernel source "
              "compiled ahead of time by pythran, where it is installed.)"
            + "\n\nThe compile cost, best of " + str(c["runs"]) + " fresh processes each:\n\n"
            + comp)


def render_learning(r: dict) -> str:
    rows = []
    one = r.get("mwal_exact_one_road")
    if one:
        rows.append([f"MWAL, exact best responses, T = {one['T']}, {one.get('step_size', '')} "
                     f"step, {one['road']}",
                     f"{one['seconds']:.1f} s", _f(one["game_value"])])
    lp = r.get("lpal_one_road")
    if lp:
        rows.append([f"LPAL, {lp['road']}", f"{lp['seconds']:.1f} s", _f(lp["v_star"])])
    al = r.get("mwal_exact_all")
    if al:
        rows.append([f"MWAL on all {len(al['roads'])} basis roads, {al['workers']} workers",
                     f"{al['seconds']:.1f} s",
                     "worst " + _f(min(x["game_value"] for x in al["roads"]))])
    return _table(["learner", "seconds", "game value"], rows)


SECTIONS = (
    Section("reproduce", "The thesis's evaluation (`lanegame reproduce`)",
            "The composites against the basis primitives on the thesis roads, on the grid, with "
            "every default (the tutorial *Reproduce the thesis* explains the "
            "columns).", _run_reproduce, render_reproduce),
    Section("agreement", "The calibrated grid against the simulators",
            "Is the grid, with traffic calibrated on a simulator's arrivals, equivalent to "
            "highway-env and SUMO? Equivalence tests per budget, simulator and traffic mode.",
            _run_agreement, render_agreement),
    Section("learning", "Phase 1 learning time",
            "Exact MWAL and LPAL on the basis roads, the expert's exact feature expectations "
            "as mu_E.",
            _bench("bench_learning.py", ["--skip-mc"], ["--smoke", "--skip-mc"]),
            render_learning),
    Section("simulator", "The batched grid simulator",
            "Steps per second of the batched numpy simulator against a one-step-at-a-time "
            "loop, in the same run.", _bench("bench_simulator.py", []), render_simulator),
    Section("model", "The exact model", "Building the exact model of the longest thesis "
            "road and one Bellman backup on it.", _bench("bench_model.py", []), render_model),
    Section("env", "Gymnasium environments", "Steps per second of `lanegame/GridRoad-v0` "
            "under random actions.", _bench("bench_env.py", []), render_env),
    Section("kernels", "The layer kernels",
            "The exact model's layer steps (docs/model.md section 1.6) per implementation, on "
            "the layer shapes the pipeline produces, and what the compiled kernels cost a "
            "command the first time and later (docs/development.md, \"Compiled kernels\").",
            _bench("bench_kernels.py", ["--sizes", "5x5,6x6", "--repeats", "3"]), render_kernels),
    Section("sumo", "The SUMO backend's speed",
            "Bare `simulationStep` against the adapter's decisions on the same drive "
            "(`benchmarks/bench_sumo.py`: observation, discretiser, policy draw, lane move, "
            "arrivals with recycled cars, step, collision latch).",
            _bench("bench_sumo.py", []), render_sumo),
    Section("sizes", "Reachable sizes of the exact model",
            "One basis road of `L` lanes and regions of `D` rows per fresh process.",
            _bench("bench_sizes.py", ["--sizes", "5x5,6x6,7x5,8x5,7x6"]), render_sizes),
)


def machine() -> str:
    return f"{os.cpu_count()} cores, {platform.system()} {platform.machine()}, Python " \
           f"{platform.python_version()}"


def commit() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, check=True,
                              capture_output=True, text=True).stdout.strip()
        # what this script itself writes (the stored data, the page, the figure) is not a
        # change to the code measured: an earlier section's output must not mark the next
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                ".", ":(exclude)benchmarks/results", ":(exclude)docs/results.md",
                                ":(exclude)docs/figures"],
                               cwd=ROOT, check=True, capture_output=True, text=True).stdout
        return head + ("+changes" if dirty.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def measure(section: Section, smoke: bool, work: Path) -> dict:
    print(f"results: {section.name} ...", file=sys.stderr, flush=True)
    load0 = os.getloadavg()[0]
    t0 = time.time()
    command, result = section.run(smoke, work)
    return {"meta": {"date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M"),
                     "commit": commit(), "machine": machine(),
                     "load": [round(load0, 2), round(os.getloadavg()[0], 2)],
                     "seconds": round(time.time() - t0, 1), "command": command,
                     "smoke": smoke},
            "result": result}


def render_page(data: dict[str, dict]) -> str:
    parts = ["# Results", "",
             "Every number on this page is written by `python benchmarks/results.py` from the "
             "measurements it runs; nothing here is typed by hand. Each section says when, on "
             "which commit and machine, and with which command it was measured. Times depend "
             "on the machine and on its load (the 1-minute load average before and after is "
             "given): compare figures measured in the same section, not across machines.", ""]
    for s in SECTIONS:
        if s.name not in data:
            continue
        m, r = data[s.name]["meta"], data[s.name]["result"]
        parts += [f"## {s.title}", "", s.text, "",
                  _table(list(META_COLUMNS), [[m["date"], f"`{m['commit']}`", m["machine"],
                                               f"{m['load'][0]} / {m['load'][1]}",
                                               f"`{m['command']}`"]]), "",
                  s.render(r), ""]
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
    ap.add_argument("--smoke", action="store_true", help="tiny budgets into a temporary folder")
    ap.add_argument("--only", metavar="NAMES",
                    help="comma-separated sections to rerun: " + ", ".join(
                        s.name for s in SECTIONS))
    ap.add_argument("--out", type=Path, help="the page to write (default docs/results.md; "
                    "with --smoke a temporary folder's results.md)")
    ap.add_argument("--render", action="store_true",
                    help="measure nothing: rewrite the page from the stored data")
    for name in ("compare", "robustness"):
        ap.add_argument(f"--{name}-run", type=Path, metavar="DIR",
                        help=f"the agreement section also reads this `lanegame batch {name}` "
                             "run directory (the full budget: an hour or more to run)")
    args = ap.parse_args(argv)
    for name in ("compare", "robustness"):
        d = getattr(args, f"{name}_run")
        if d is not None:
            if not (d / "agreement.csv").is_file() or not (d / "manifest.json").is_file():
                ap.error(f"--{name}-run: {d}: no agreement.csv and manifest.json (not a "
                         f"finished lanegame batch {name} run)")
            SUITE_RUNS[name] = d
    names = [s.name for s in SECTIONS]
    only = names if not args.only else [n.strip() for n in args.only.split(",")]
    if args.render:
        only = []
    unknown = sorted(set(only) - set(names))
    if unknown:
        ap.error(f"--only: no section {', '.join(unknown)} (sections: {', '.join(names)})")
    if args.smoke:
        out = args.out or Path(tempfile.mkdtemp(prefix="lanegame-results-")) / "results.md"
        data_dir, figure = out.parent / "results-data", out.parent / "figures" / "drive.png"
    else:
        out, data_dir, figure = args.out or PAGE, DATA, FIGURE
    data_dir.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="lanegame-results-work-"))
    for s in SECTIONS:
        if s.name in only:
            entry = measure(s, args.smoke, work)
            (data_dir / f"{s.name}.json").write_text(json.dumps(entry, indent=1) + "\n",
                                                     encoding="utf-8")
            if s.name == "reproduce":
                figure.parent.mkdir(parents=True, exist_ok=True)
                figure.write_bytes((work / "drive.png").read_bytes())
    data = {}
    for s in SECTIONS:
        f = data_dir / f"{s.name}.json"
        if f.exists():
            data[s.name] = json.loads(f.read_text(encoding="utf-8"))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render_page(data), encoding="utf-8")
    import shutil

    shutil.rmtree(work, ignore_errors=True)
    print(f"results: wrote {out} ({len(data)} sections) and {figure}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
