"""``lanegame evaluate``: parse the options into an
:class:`~lanegame.pipeline.evaluate.EvaluateConfig`, evaluate the roads
(:func:`lanegame.pipeline.evaluate.evaluate_roads`), write the result into a run directory
(:func:`lanegame.evaluation.runs.write_evaluation`) and print the targets and the metrics."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from dataclasses import replace
from typing import Any

import pandas as pd

from ..adapters.registry import BACKENDS
from ..errors import UserError
from ..evaluation.basis_runs import load_basis, load_calibration
from ..evaluation.runs import (
    load_finished_roads,
    render_composites,
    reusable_composition,
    road_checkpointer,
    targets,
    write_evaluation,
)
from ..evaluation.speed import drive_budget
from ..pipeline.budget import announce, check_memory
from ..pipeline.evaluate import (
    EvaluateConfig,
    check_roads,
    evaluate_roads,
    policy_count,
)
from ..pipeline.roles import Role, role_of
from ..pipeline.values import Basis, Calibration
from ..road import Road
from ..runio import run_directory
from ..scenarios import check_distinct, resolve_roads
from .compose import add_composition_options
from .compose import config_from_args as comp_cfg
from .console import metrics_text
from .options import (
    add_memory_option,
    add_out_options,
    add_traffic_options,
    scenario_roads,
    seed,
    traffic_from_args,
    workers,
)

# --help: what the command does and writes, then examples (docs/cli.md is built from these)
DESCRIPTION = """\
Composes the basis on each road (--roads: built-in names, suite names or road files;
default the thesis suite, road1..road11) and drives every composite, the oracle `optimal`
(the optimal policy of the road's own reward, collisions weighted --collision-weight, on its
exact model: the ceiling, not a learner), the demonstrator `expert` (the thesis's heuristic
expert: the yardstick, never shown to the composition) and every primitive for --steps
steps, --replicates times, on --backend (grid, highway or sumo). Compositions already in DIR
made from the same basis files and settings are reused.
--calibrated FILE runs the grid with the traffic of a `lanegame calibrate` result;
--scenario FILE.sumocfg drives a SUMO scenario of your own as it is.

Writes into DIR: metrics.csv and metrics.parquet (per road, policy and backend: off-paved,
collision and reward rates per step with 95% half-widths, and the exact rates on the grid),
gaps.csv (each policy's share of the random-to-optimal gap beside its exact off-paved and
collision rates, the demonstrator's, whether it is as good as the demonstrator in both, and
its distance from the front), front.csv and fronts/<road>.png (each grid road's exact front
of off-paved rate against collisions), expert.csv (every policy against the demonstrator on
the three rates), comparisons.csv (exact on the grid, paired elsewhere),
assignment_search.csv, the
thesis's Tables C.1 and C.2 beside ours (table_c1.csv, table_c2.csv, tables.md), the figures
and manifest.json; compositions/<road>/ holds each composition (docs/model.md section 5).
"""

EPILOG = """\
examples:
  lanegame evaluate --basis runs/basis --out runs/eval
  lanegame evaluate --basis runs/basis --roads road6 --steps 500 --replicates 4 --out runs/ev6
  lanegame evaluate --basis runs/basis --backend highway --traffic mobil --roads road6 \\
      --out runs/mobil
  lanegame evaluate --basis runs/basis --backend sumo --scenario my.sumocfg --out runs/my
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "evaluate", help="drive composites and primitives on the roads (thesis 4.5, App. C)",
        description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--basis", required=True, metavar="DIR", help="output of lanegame basis")
    p.add_argument("--roads", nargs="+", metavar="NAME|FILE|SUITE",
                   help="roads (default: the thesis suite, or only --scenario's road)")
    add_traffic_options(p)
    p.add_argument("--steps", type=int, default=4500, help="steps per drive (default 4500)")
    p.add_argument("--replicates", type=int, default=20, help="drives per policy (default 20)")
    p.add_argument("--backend", default="grid", choices=list(BACKENDS),
                   help="grid (default), highway or sumo")
    p.add_argument("--workers", type=workers, default=1, metavar="N",
                   help="processes for simulator backends (default 1)")
    p.add_argument("--calibrated", metavar="FILE", help="calibration.json: grid traffic")
    p.add_argument("--seed", type=seed, default=0, help="master seed (default 0)")
    p.add_argument("--margin", type=float, default=0.01, metavar="R",
                   help="equivalence margin of the paired composite-vs-primitive verdicts, "
                        "reward per step (default 0.01; docs/model.md section 9)")
    add_yardstick_options(p)
    p.add_argument("--no-nature-table", action="store_true",
                   help="skip each composition's worst case over nature's 12 processes")
    p.add_argument("--render", metavar="DIR",
                   help="highway backend: save PNG frames of each road's composite drive, "
                        "terrain drawn on the road, into DIR/<road>/")
    add_composition_options(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    add_out_options(p, resume=True)
    add_memory_option(p)
    p.set_defaults(func=run)


def add_yardstick_options(p) -> None:
    """--off-paved-tolerance and --collision-tolerance: when a policy counts as good as the
    demonstrator (docs/model.md section 5.6); evaluate's and reproduce's."""
    p.add_argument("--off-paved-tolerance", type=float, default=0.005, metavar="R",
                   help="as good as the demonstrator: off-paved rate at most the "
                        "demonstrator's plus R per step (default 0.005; docs/model.md "
                        "section 5.6)")
    p.add_argument("--collision-tolerance", type=float, default=0.0005, metavar="R",
                   help="... and collisions at most the demonstrator's plus R per step "
                        "(default 0.0005)")


def tolerances_from_args(args) -> dict[str, Any]:
    """The two tolerances, each refused unless a number >= 0 (keyword arguments of
    :class:`~lanegame.pipeline.evaluate.EvaluateConfig`: floats)."""
    out: dict[str, Any] = {}
    for opt, name in (("--off-paved-tolerance", "off_paved_tolerance"),
                      ("--collision-tolerance", "collision_tolerance")):
        v = getattr(args, name, None)
        if v is None:
            continue
        if not v >= 0 or v == float("inf"):
            raise UserError(f"{opt}: {v}: need a finite rate >= 0 per step")
        out[name] = float(v)
    return out


def config_from_args(args) -> EvaluateConfig:
    if args.steps < 1:
        raise UserError(f"--steps: {args.steps}: need at least 1")
    if args.replicates < 2:
        raise UserError(f"--replicates: {args.replicates}: an interval needs at least 2 drives")
    margin = getattr(args, "margin", 0.01)
    if not margin >= 0:
        raise UserError(f"--margin: {margin}: need a margin >= 0")
    args.values_from = "grid"
    traffic = traffic_from_args(args, "grid" if args.calibrated else args.backend)
    return EvaluateConfig(args.steps, args.replicates, args.backend, max(1, args.workers),
                          args.seed, args.calibrated, comp_cfg(args),
                          not args.no_nature_table, traffic, margin,
                          **tolerances_from_args(args))


def verdict_line(name: str, tn: dict) -> str:
    """One composite's paired verdicts against the best primitive, and the never-worse
    count (Holm); roads without an interval are named as undecided, never counted lost."""
    v = tn["verdicts"]
    line = (f"{name} against the best primitive (paired 95% t interval of reward per step): "
            f"better on {v['better']}, equivalent {v['equivalent']}, tied {v['tied']}, worse "
            f"{v['worse']} of {tn['roads']} roads")
    if v["undecided"]:
        line += f" ({v['undecided']} undecided: no interval)"
    return line + (f"; never worse than any primitive (Holm, 5%) on {tn['never_worse']} of "
                   f"{tn['decided']}")


def print_targets(metrics: pd.DataFrame, gaps: pd.DataFrame | None = None,
                  comparisons: pd.DataFrame | None = None,
                  aggregates: pd.DataFrame | None = None) -> dict:
    t = targets(metrics, gaps=gaps, comparisons=comparisons)
    for name in [p for p in dict.fromkeys(metrics.policy) if role_of(p) is Role.COMPOSITE]:
        tn = targets(metrics, name, gaps, comparisons)
        if tn["verdicts"] and sum(tn["verdicts"].values()):
            line = verdict_line(name, tn)
        else:
            line = (f"{name}: reward per step >= every primitive's (within its CI) on "
                    f"{tn['reward_ok']} of {tn['decided']} roads")
        line += (f"; lowest off-paved rate on {tn['off_paved_best']} (thesis: "
                 f"{tn['thesis_off_paved_best']} of {tn['thesis_roads']})")
        if aggregates is not None and len(aggregates):
            a = aggregates[(aggregates.policy == name)
                           & (aggregates.statistic == "mean_gap_closed")]
            if len(a):
                r = a.iloc[0]
                line += (f"; mean gap closed {r.value:.3f} [95% bootstrap {r.low:.3f}, "
                         f"{r.high:.3f}]")
        elif "gap_closed" in tn["table"]:
            line += (f"; share of the random-to-optimal gap closed: mean "
                     f"{tn['table'].gap_closed.mean():.3f}, min {tn['table'].gap_closed.min():.3f}")
        # every score beside its collision rate (docs/model.md section 5.6)
        coll = metrics[metrics.policy == name].collision_rate.mean()
        line += f"; collisions per step: mean {coll:.4f}"
        print(line)
    return t


def run(args: argparse.Namespace) -> int:
    started = time.time()
    cfg = config_from_args(args)
    # the inputs, each read once: the calibration, the roads and the basis
    calibration = load_calibration(args.calibrated) if args.calibrated else None
    roads = check_distinct(resolve_roads(scenario_roads(args)))
    basis = load_basis(args.basis)
    # traffic, basis and size must fit every road before anything is written
    check_roads(roads, basis, cfg, calibration, args.max_memory)
    render = getattr(args, "render", None)
    if render and cfg.backend != "highway":
        raise UserError(f"--render: {render}: frames are drawn by the highway backend only "
                        f"(use --backend highway)")
    # the drives' budget: refused past --max-memory before anything runs, announced when long
    # and every drive's row of replicates.csv, kept until the run is written
    policies = policy_count(cfg, len(basis))
    rows = policies * len(roads) * cfg.replicates
    check_memory(cfg.steps, cfg.replicates, args.max_memory, rows=rows,
                 row_what="rows of replicates.csv")
    with contextlib.ExitStack() as stack:
        # the run-directory rule (lanegame.runio); --resume reuses the finished compositions
        rd = stack.enter_context(run_directory(args.out, "evaluate", overwrite=args.overwrite,
                                               resume=args.resume))
        rr = (stack.enter_context(run_directory(render, "evaluate", setting="render",
                                                overwrite=args.overwrite))
              if render else None)
        # once the output directories are accepted (the speed may be measured first)
        announce(drive_budget(cfg.backend, cfg.steps, cfg.replicates, policies * len(roads),
                              f"{policies} policies x {len(roads)} "
                              f"road{'s' * (len(roads) > 1)} x {cfg.replicates:,} "
                              f"replicates", cfg.workers, rows=rows))
        return _run(args, cfg, roads, basis, calibration, rd, rr, started)


def _run(args: argparse.Namespace, cfg: EvaluateConfig, roads: list[Road], basis: Basis,
         calibration: Calibration | None, rd, rr, started: float) -> int:
    out = rd.staging
    render_dir = rr.staging if rr is not None else None
    # the roads an interrupted run finished (--resume) are not driven again, and each road
    # is saved as it finishes, so that Ctrl-C keeps it; a composition already in the run is
    # reused when made from the same basis files with the same settings
    digest = basis.digest
    done = load_finished_roads(out, roads, digest, cfg)
    given = {r.name: rc for r in roads if r.name not in done
             and (rc := reusable_composition(out, r, basis, cfg)) is not None}
    if done:
        print(f"lanegame: resuming: {len(done)} of {len(roads)} roads already evaluated "
              f"({', '.join(done)})", file=sys.stderr)
    result = evaluate_roads(roads, basis, cfg, calibration, given, done=done,
                            finished=road_checkpointer(out, roads, digest, cfg))
    result = replace(result, started=started)
    tabs = write_evaluation(result, out)
    if render_dir is not None:
        render_composites(result, render_dir, calibration=calibration)
    metrics = result.metrics
    from ..evaluation.yardstick import provenance_line, yardstick_lines

    for line in yardstick_lines(metrics, {"off_paved_rate": cfg.off_paved_tolerance,
                                          "collision_rate": cfg.collision_tolerance}):
        print(line)
    note = provenance_line(args.basis)
    if note:
        print(note)
    print_targets(metrics, result.gaps, tabs["comparisons"], tabs["aggregates"])
    print(metrics_text(metrics))
    # the files this run made (a simulator's run has no exact front or model check)
    made = [n for n in WROTE if (out / n.rstrip("/")).exists()]
    print(f"wrote {rd.path}/{', '.join(made)}")
    return 0


#: The files an evaluate run may write, in the order the "wrote" line names them.
WROTE = ("metrics.csv", "metrics.parquet", "replicates.csv", "replicates.parquet",
         "comparisons.csv", "aggregates.csv", "expert.csv", "gaps.csv", "front.csv", "fronts/",
         "model_check.csv", "assignment_search.csv", "table_c1.csv", "table_c2.csv",
         "tables.md", "figure_4_24.png", "figure_4_25.png", "manifest.json")

