"""``lanegame compose``: parse the options into a
:class:`~lanegame.learning.composition.CompositionConfig`, compose one road
(:func:`lanegame.pipeline.compose.run_composition`), write it into a run directory
(:func:`lanegame.evaluation.runs.write_composition`) and print a summary."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import pandas as pd

from ..errors import UserError
from ..evaluation.runs import write_composition
from ..fmt import fixed
from ..grid.size import check_size
from ..learning.composition import NATURES, SOLVERS, VALUES, CompositionConfig
from ..learning.composition import STEP_SIZES as COMPOSITION_STEPS
from ..learning.planning import MAX_COLLISION_WEIGHT
from ..pipeline.compose import (
    EXPERIMENTS,
    VALUES_FROM,
    check_fit,
    check_plan,
    get_experiment,
    load_basis,
    run_composition,
)
from ..pipeline.results import RoadComposition
from ..runio import run_directory
from ..scenarios import load_road
from ..scenarios.catalogue import empty_road_name
from .options import add_memory_option, add_out_options, seed


def config_from_args(args) -> CompositionConfig:
    if args.iterations < 1:
        raise UserError(f"--iterations: {args.iterations}: need at least 1")
    solver = args.solver
    if getattr(args, "values_from", "grid") != "grid":
        solver = "mc"  # a simulator gives samples, not a model
    if args.refresh_every < 1:
        raise UserError(f"--refresh-every: {args.refresh_every}: need at least 1")
    if not args.gain_scale > 0:
        raise UserError(f"--gain-scale: {args.gain_scale}: must be positive")
    return CompositionConfig(iterations=args.iterations, values=args.values, nature=args.nature,
                             solver=solver, seed=getattr(args, "seed", 0),
                             refresh_every=args.refresh_every, gain_scale=args.gain_scale,
                             step_size=args.step_size, assign_rows=args.assign_rows,
                             collision_weight=collision_weight_from_args(args),
                             collision_budget=collision_budget_from_args(args))


def collision_weight_from_args(args) -> float:
    """``--collision-weight``, refused unless a finite number >= 1."""
    w = args.collision_weight
    if not (math.isfinite(w) and w >= 1):
        raise UserError(f"--collision-weight: {w:g}: need a number >= 1 (1: a collision costs "
                        f"what the equal-weights reward says)")
    return float(w)


def collision_budget_from_args(args) -> float | None:
    """``--collision-budget``: a finite number >= 0, or ``off`` (None: no search)."""
    text = str(args.collision_budget).strip()
    if text.lower() == "off":
        return None
    try:
        b = float(text)
    except ValueError:
        b = math.nan
    if not (math.isfinite(b) and b >= 0):
        raise UserError(f"--collision-budget: {text}: need a number >= 0 (collisions per "
                        f"step) or off")
    return b


def add_collision_weight_option(p) -> None:
    """``--collision-weight W`` and ``--collision-budget B`` (compose, evaluate,
    reproduce)."""
    p.add_argument("--collision-weight", type=float, default=CompositionConfig.collision_weight,
                   metavar="W",
                   help="the factor on no_collision in the reward composite-gpi, "
                        "composite-gated and the oracle optimal optimise (default "
                        f"{CompositionConfig.collision_weight:g}; 1: the equal-weights reward, "
                        "as before). Hedge and the region assignment keep the thesis's reward; "
                        "every score reported is the equal-weights reward (docs/model.md "
                        "section 4.9)")
    p.add_argument("--collision-budget", default=str(CompositionConfig.collision_budget),
                   metavar="B|off",
                   help="collisions per step: each of those three policies that collides more "
                        "in the long run is computed again with the weight doubled, up to "
                        f"{MAX_COLLISION_WEIGHT:g} (default {CompositionConfig.collision_budget:g}"
                        "; off: --collision-weight alone, with --collision-weight 1 the "
                        "composites of the equal-weights reward to the bit)")


def add_composition_options(p) -> None:
    """Options shared by compose, evaluate and reproduce."""
    p.add_argument("--iterations", type=int, default=1000, metavar="T",
                   help="Hedge iterations (thesis 1,000; default 1000)")
    p.add_argument("--values", choices=VALUES, default="counterfactual",
                   help="region values: counterfactual (default) or thesis")
    p.add_argument("--nature", choices=NATURES, default="random",
                   help="random: the road's traffic (thesis); adversarial: 12 processes")
    p.add_argument("--solver", choices=SOLVERS, default="exact",
                   help="exact road model (default) or mc (Monte Carlo, thesis settings)")
    p.add_argument("--refresh-every", type=int, default=CompositionConfig.refresh_every,
                   metavar="K", help="recompute region values every K iterations "
                   f"(default {CompositionConfig.refresh_every}; 1 = every iteration)")
    p.add_argument("--gain-scale", type=float, default=1.0, metavar="S",
                   help="Hedge gain (S dV + 2) / 4; 1 = thesis Appendix B (default)")
    p.add_argument("--step-size", choices=COMPOSITION_STEPS, default="tuned",
                   help="Hedge step: tuned (default; eta = sqrt(8 ln n / T) over the gains' "
                        "spread per region) or thesis (beta = 1/(1+sqrt(2 ln n/T)))")
    p.add_argument("--assign-rows", action="store_true",
                   help="also search one primitive per row (composite-assigned-rows; "
                        "finer than the thesis's regions, for bands that move every row)")
    add_collision_weight_option(p)


# --help: what the command does and writes, then examples (docs/cli.md is built from these)
DESCRIPTION = """\
Phase 2: composes the basis policies on a road (thesis Algorithm 3): one weight vector over
the primitives per region, updated by multiplicative weights against nature. ROAD is a
built-in road name or a road file; --experiment ID runs one of the thesis's section 4.4
experiments instead (road and basis subset built in; --list-experiments lists them). The
basis is DIR/policies/<name>.npz as `lanegame basis` writes it; --use R1,R2 restricts it.
Defaults: counterfactual region values, the road's own random traffic, exact values,
T = 1,000 iterations (docs/model.md section 4).

Writes into --out: weights.csv (iteration, region, player, strategy, weight),
game_values.csv, games.csv (each region's game value, checked by a linear program),
nature.csv and worst_case.csv (every policy under nature's 12 traffic processes), the three
composites composite.npz (the thesis's per-state mixture), composite_purified.npz (each
region's largest-weight primitive) and composite_assigned.npz (one primitive per region from
an exact search; never worse than a primitive on the grid), assignment.csv, figure.png (as
thesis Figures 4.12-4.22) and manifest.json.
"""

EPILOG = """\
examples:
  lanegame compose road6 --basis runs/basis --out runs/road6
  lanegame compose road1 --basis runs/basis --use R7,R8 --out runs/road1-r78
  lanegame compose --experiment road1-R7R8 --basis runs/basis --out runs/exp
  lanegame compose --list-experiments
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "compose", help="Phase 2: compose the basis policies on a road (thesis Algorithm 3)",
        usage="lanegame compose (ROAD | --experiment ID) --basis DIR --out DIR [options]\n"
              "       lanegame compose --list-experiments",
        description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("road", nargs="?", metavar="ROAD", help="built-in road name or road file")
    p.add_argument("--experiment", metavar="ID", help="one of the thesis 4.4 experiments")
    p.add_argument("--list-experiments", action="store_true", help="list them and exit")
    p.add_argument("--basis", metavar="DIR", help="output of lanegame basis")
    p.add_argument("--use", metavar="R1,R2,...", help="basis subset (default: all)")
    add_composition_options(p)
    p.add_argument("--values-from", choices=VALUES_FROM, default="grid",
                   help="grid (default), or sample values in highway-env / SUMO (implies mc)")
    p.add_argument("--seed", type=seed, default=0, help="Monte Carlo seed (default 0)")
    p.add_argument("--out", metavar="DIR", help="output directory (required)")
    add_out_options(p)
    add_memory_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.list_experiments:
        for e in EXPERIMENTS:
            used = ",".join(e.use) if e.use else "all"
            print(f"{e.id:12s} road {e.road:7s} basis {used:18s} thesis Fig {e.figure}: "
                  f"{e.description}")
        return 0
    if args.experiment is not None and not args.experiment.strip():
        raise UserError(f"--experiment: {args.experiment!r}: the ID is empty (one of "
                        f"{', '.join(e.id for e in EXPERIMENTS)}; is a shell variable unset?)")
    if args.road is not None and not args.road.strip():
        raise empty_road_name()
    if bool(args.road) == bool(args.experiment):
        raise UserError("ROAD: give a road or --experiment ID (not both)")
    if not args.basis:
        raise UserError("--basis: required (a directory written by lanegame basis)")
    if args.out is None:
        raise UserError("--out: required")
    use = None
    if args.use is not None:  # `--use ""` (an unset variable) is not "all": leave it out
        use = [u.strip() for u in args.use.split(",") if u.strip()]
        if not use:
            raise UserError(f"--use: {args.use!r}: no basis policy named (e.g. --use R1,R2; "
                            f"leave --use out for all)")
        twice = sorted({u for u in use if use.count(u) > 1})
        if twice:
            raise UserError(f"--use: {args.use!r}: {', '.join(twice)} named more than once "
                            f"(each basis policy once)")
    label = None
    if args.experiment:
        exp = get_experiment(args.experiment)
        road = load_road(exp.road)
        use = use or (list(exp.use) if exp.use else None)
        label = f"{exp.id} (thesis Figure {exp.figure}): {exp.description}"
    else:
        road = load_road(args.road)
    cfg = config_from_args(args)
    # validate before creating anything: the basis, its fit to the road, the model's size
    names, basis, _ = load_basis(args.basis, use)
    check_fit(road, basis, args.basis)
    if use is None:  # the whole basis: it must hold every primitive the road is built from
        check_plan(road, names, args.basis)
    check_size(road, limit=args.max_memory)
    with run_directory(args.out, "compose", overwrite=args.overwrite) as rd:
        rc = run_composition(road, args.basis, use, cfg, args.values_from, label=label)
        write_composition(rc, rd.staging)
        _print_summary(rc, rd.path)
    return 0


def _print_summary(rc: RoadComposition, out: Path) -> None:
    road = rc.road
    print(f"{road.name}: final weights per region")
    fw = pd.DataFrame(rc.final_weights, columns=list(rc.names),
                      index=[f"region {r + 1}" for r in range(road.n_regions)])
    print(fw.to_string(float_format=fixed(3)))
    print(pd.DataFrame(rc.games.to_dict("records")).to_string(index=False,
                                                             float_format=fixed(4)))
    if rc.worst_case is not None:
        print("worst case over nature's 12 processes (exact long-run rates):")
        print(rc.worst_case.to_string(index=False, float_format=fixed(4)))
    for label, info in rc.search.items():
        print(f"{label}: {info['reward_per_step']:.4f} per step (exact long run; start "
              f"{info['start']} {info['start_reward_per_step']:.4f}), "
              f"{info['evaluations']} exact evaluations in {info['seconds']:.1f} s")
    for label, info in rc.state_cost.items():
        print(f"{label}: {info['reward_per_step']:.4f} per step (exact long run), discounted "
              f"value at least every library member's in every state (least margin "
              f"{info['guarantee_margin']:.3g}), {info['seconds']:.1f} s")
    nature = "nature.csv, worst_case.csv, " if rc.worst_case is not None else ""
    print(f"wrote {out}/weights.csv, game_values.csv, games.csv, {nature}composite.npz, "
          f"composite_purified.npz, composite_assigned.npz, composite_gpi.npz, "
          f"composite_gated.npz, assignment.csv, gate.csv, gate.npz, figure.png, "
          f"manifest.json")

