"""``lanegame basis``: parse the options into a :class:`~lanegame.pipeline.basis.BasisConfig`,
learn the basis (:func:`lanegame.pipeline.basis.run_basis`), write it into a run directory
(:func:`lanegame.evaluation.basis_runs.write_basis`; each learned road is checkpointed there for
``--resume``) and print its table."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import SettingError, UserError
from ..evaluation import basis_runs
from ..fmt import fixed
from ..grid.size import check_size
from ..learning.hedge import STEP_SIZES
from ..learning.learners import learner_names
from ..learning.planning import SOLVERS
from ..pipeline import basis as pipeline
from ..pipeline.basis import DEMO_SOURCES, BasisConfig
from ..runio import run_directory
from ..traffic import DEFAULT_TRAFFIC
from .options import (
    add_memory_option,
    add_out_options,
    add_traffic_options,
    seed,
    traffic_from_args,
    workers,
)

# --help: what the command does and writes, then examples (docs/cli.md is built from these)
DESCRIPTION = """\
Phase 1: learns one primitive policy per basis road from the expert's demonstrations
(default: the basis suite, R1..R8; each road independently, --workers at a time). The expert
(thesis 4.3.1) drives --demos demonstrations of --demo-steps steps; their mean discounted
feature sums are the expert's feature expectations the learners see (the exact ones are
reported beside them). Learners (--learner, repeatable or comma-separated): mwal (thesis
Algorithm 2, with exact best responses or, --solver mc, the thesis's Monte Carlo control),
lpal (one linear program), projection (Abbeel & Ng) and bc (behaviour cloning). The random
policy (thesis 4.3.2) is evaluated as the baseline.

Writes into DIR: policies/<road>.npz (the first learner's policies, the ones Phase 2 uses;
every learner's are in policies/<learner>/<road>.npz), basis.csv and basis.parquet (one row
per road and learner: game values, the LPAL optimum, long-run off-paved, collision and reward
rates of expert, apprentice and random, seconds), figures/<road>.png (as thesis Figures
4.3-4.11), figures/<road>_game_value.png and manifest.json. A `note:` line names every
apprentice whose long-run reward is more than 0.01 below the expert's.

States the learned mixture never reaches on its basis road act as the learner's own iterates
do there (behaviour cloning: the demonstrations' frequencies in coarser states), never at
random; filled_share in basis.csv is their share (docs/model.md section 3.5).
"""

EPILOG = """\
examples:
  lanegame basis --out runs/basis
  lanegame basis --step-size thesis --iterations 100 --out runs/basis-thesis
  lanegame basis R3 R6 --learner mwal,lpal --out runs/basis-two
  lanegame basis --demos-from highway --demos 40 --workers 2 --out runs/basis-hw
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "basis", help="Phase 1: learn one primitive policy per basis road (MWAL, LPAL, ...)",
        description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("roads", nargs="*", metavar="ROAD",
                   help="basis road names, suite names or .toml files (default: the basis "
                        "suite, R1..R8)")
    p.add_argument("--learner", action="append", metavar="NAME",
                   help=f"one of {', '.join(learner_names())}; repeat or comma-separate for "
                        "several (default mwal); the first learner's policies are used downstream")
    p.add_argument("--solver", default="exact", choices=SOLVERS,
                   help="best responses: exact (policy iteration on the exact model) or mc "
                        "(Monte Carlo control, thesis Algorithm 1)")
    p.add_argument("--iterations", type=int, default=100, metavar="T",
                   help="MWAL/projection iterations (default 100)")
    p.add_argument("--step-size", default="tuned", choices=STEP_SIZES,
                   help="MWAL step: tuned (Hedge's sqrt(8 ln k/T) over the observed gain "
                        "spread), thesis (beta = 1/(1+sqrt(2 ln k/T)); the thesis's settings "
                        "are --step-size thesis --iterations 100) or optimistic (optimistic "
                        "Hedge)")
    p.add_argument("--demos", type=_demos, default=500, metavar="N|SET",
                   help="a number of expert demonstrations to drive (default 500), or a "
                        "demonstration set to learn from: a directory written by lanegame "
                        "demos / record, or a Minari dataset id (docs/demonstrations.md); "
                        "without ROAD the set's road is learned (a directory named by digits "
                        "is written ./500)")
    p.add_argument("--demo-steps", type=int, default=2500, metavar="STEPS",
                   help="steps per demonstration (default 2500: the truncated discounted tail "
                        "is below 1e-9 feature units)")
    p.add_argument("--demos-from", default="grid", choices=DEMO_SOURCES,
                   help="backend that drives the demonstrations")
    add_traffic_options(p, scenario=False)
    p.add_argument("--mc-episodes", type=int, default=100,
                   help="Monte Carlo control episodes per iteration (default 100, thesis)")
    p.add_argument("--mc-steps", type=int, default=100,
                   help="steps per Monte Carlo control episode (default 100, thesis)")
    p.add_argument("--mc-epsilon", type=float, default=0.01,
                   help="epsilon of the epsilon-soft policy (default 0.01, thesis)")
    p.add_argument("--mc-batch", type=int, default=1,
                   help="episodes per policy improvement (default 1, Algorithm 1)")
    p.add_argument("--seed", type=seed, default=0, help="master seed (default 0)")
    p.add_argument("--workers", type=workers, default=1, metavar="N",
                   help="processes, one road each (default 1)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--compare-steps", action="store_true",
                   help="also run MWAL with the other step size and plot both game-value "
                        "curves (the CSV rows use --step-size)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    add_out_options(p, resume=True)
    add_memory_option(p)
    p.set_defaults(func=run)


def _demos(text: str) -> int | str:
    """``--demos``: a count (digits) or a demonstration set (anything else)."""
    if text.strip().lstrip("+-").isdigit():
        return int(text)
    if not text.strip():
        raise argparse.ArgumentTypeError("empty: a number of demonstrations or a set")
    return text


def _parse_learners(values) -> tuple[str, ...]:
    out: list[str] = []
    for v in values or ["mwal"]:
        for name in v.split(","):
            name = name.strip()
            if name not in learner_names():
                raise UserError(f"--learner: {name!r}: unknown learner (choose from "
                                f"{', '.join(learner_names())})")
            if name not in out:
                out.append(name)
    return tuple(out)


# the options of the settings whose option is not named after them (errors.option_name)
_OPTIONS = {"learners": "learner", "demo_set": "demos"}


def _option_error(exc: SettingError) -> SettingError:
    """``exc`` with the setting as ``lanegame basis`` spells its option."""
    return SettingError(_OPTIONS.get(exc.setting, exc.setting), exc.problem)


def config_from_args(args) -> BasisConfig:
    """The checked :class:`BasisConfig` of parsed ``lanegame basis`` options."""
    try:
        return _config_from_args(args)
    except SettingError as exc:
        raise _option_error(exc) from None


def _config_from_args(args) -> BasisConfig:
    learners = _parse_learners(args.learner)
    return pipeline.check_config(BasisConfig(
        learners, args.solver, args.iterations, args.step_size,
        args.demos if isinstance(args.demos, int) else 500, args.demo_steps,
        args.demos_from, args.mc_episodes, args.mc_steps, args.mc_epsilon, args.mc_batch,
        args.seed, args.workers, figures=not args.no_figures, compare_steps=args.compare_steps,
        demo_traffic=traffic_from_args(args, args.demos_from)
        if args.demos_from in DEMO_SOURCES else DEFAULT_TRAFFIC,
        demo_set=None if isinstance(args.demos, int) else args.demos))


def run(args: argparse.Namespace) -> int:
    started = time.time()
    cfg = config_from_args(args)
    items = list(args.roads)
    if cfg.demo_set is not None:
        demos = pipeline.read_demo_set(cfg.demo_set)
        if not items:  # the set's own road (its file, else the built-in's name)
            items = [demos.road_source if Path(demos.road_source).is_file() else demos.road]
    roads = pipeline.basis_roads(items)
    if cfg.demo_set is not None:
        if len(roads) != 1:
            raise UserError(f"--demos {cfg.demo_set}: a set demonstrates one road; name one "
                            f"ROAD (got {len(roads)})")
        try:  # refused before the run directory
            pipeline.load_demo_set(cfg.demo_set, roads[0])
        except SettingError as exc:
            raise _option_error(exc) from None
        if demos.road != roads[0].name:
            print(f"note: the set was recorded on {demos.road}; learning {roads[0].name} "
                  f"from it")
    for road in roads:  # the size guard, before any model is built
        check_size(road, limit=args.max_memory)
    with run_directory(args.out, "basis", overwrite=args.overwrite, resume=args.resume) as rd:
        return _run(args, cfg, roads, rd, started)


def _run(args: argparse.Namespace, cfg: BasisConfig, roads, rd, started: float) -> int:
    done = basis_runs.load_finished(rd.staging, roads, cfg)  # an interrupted run's roads
    if done:
        print(f"resuming: {len(done)} road(s) already finished ({', '.join(done)})")
    try:
        result = pipeline.run_basis(roads, cfg, done=done,
                                    finished=basis_runs.checkpointer(rd.staging, cfg))
    except SettingError as exc:
        raise _option_error(exc) from None
    table = basis_runs.write_basis(result, rd.staging, started)
    cols = ["road", "learner", "game_value", "lpal_value", "expert_game_value",
            "apprentice_reward", "expert_reward", "random_reward", "seconds"]
    print(table[cols].to_string(index=False, float_format=fixed(4)))
    for line in basis_runs.below_expert(table):
        print(line)
    figures = "figures/, " if cfg.figures else ""
    print(f"wrote {rd.path}/basis.csv, basis.parquet, policies/, {figures}manifest.json")
    return 0
