"""``lanegame demo``: parse the options into a :class:`~lanegame.pipeline.demo.DemoConfig`,
drive the road (:func:`lanegame.pipeline.demo.demo`), print the table and, with ``--out``,
write it into a run directory (:func:`lanegame.evaluation.basis_runs.write_demo`)."""

from __future__ import annotations

import argparse
import contextlib
import time

from ..evaluation.basis_runs import write_demo
from ..evaluation.speed import drive_budget
from ..grid.size import check_size
from ..pipeline import demo as pipeline
from ..pipeline.budget import announce, check_memory, demo_episode_bytes
from ..pipeline.demo import POLICIES, DemoConfig
from ..road import Road
from ..runio import run_directory
from ..scenarios import load_road
from .options import add_memory_option, add_out_options, seed

# --help: what the command does and writes, then examples (docs/cli.md is built from these)
DESCRIPTION = """\
Drives N episodes of T steps on the grid under the expert (thesis 4.3.1) or the random
policy (thesis 4.3.2), and prints per lane the share of time spent in it, the off-paved and
collision rates per step and the lane's feature expectation (thesis 4.2.1), then a totals row
and the no_collision feature. Each Monte Carlo value comes with its 95% confidence interval
beside the exact value of a T-step drive from the road's exact model; the feature column
also gives the exact infinite-horizon value (docs/model.md section 1).

The discounted sums estimate the feature expectations only when gamma^T is small
(0.99^1000 = 4e-5); the thesis's episodes of T = 100 steps truncate them (0.99^100 = 0.37).
"""

EPILOG = """\
examples:
  lanegame demo R3
  lanegame demo road6 --policy random --episodes 200 --steps 500 --out runs/demo
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo", help="drive a road; Monte Carlo rates and features beside the exact model",
        description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("road", metavar="ROAD", help="built-in road name or a road .toml file")
    p.add_argument("--policy", choices=POLICIES, default="expert",
                   help="the expert (thesis 4.3.1) or the random policy (default: expert)")
    p.add_argument("--episodes", type=int, default=1000, metavar="N",
                   help="episodes to simulate, at least 2 (default: 1000)")
    p.add_argument("--steps", type=int, default=1000, metavar="T",
                   help="steps per episode (default: 1000). gamma^T must be small for the "
                        "discounted sums to estimate mu (0.99^1000 = 4e-5); the thesis used "
                        "T = 100 (0.99^100 = 0.37)")
    p.add_argument("--seed", type=seed, default=0, metavar="S", help="random seed (default: 0)")
    p.add_argument("--out", metavar="DIR", help="also write DIR/demo.csv and DIR/manifest.json")
    add_out_options(p)
    add_memory_option(p)
    p.set_defaults(func=run)


def _check(args: argparse.Namespace) -> DemoConfig:
    return pipeline.check_config(DemoConfig(road=args.road, policy=args.policy,
                                            episodes=args.episodes, steps=args.steps,
                                            seed=args.seed))


def run(args: argparse.Namespace) -> int:
    started = time.time()
    config = _check(args)
    road = load_road(config.road)
    check_size(road, limit=args.max_memory)
    # the drives' budget: episodes run in chunks of a bounded number of step records
    held = pipeline.chunk_episodes(config.episodes, config.steps)
    # and each episode's statistics, kept until the table is made
    check_memory(config.steps, config.episodes, args.max_memory, held=held,
                 place="--steps {steps:,} x --episodes {replicates:,}",
                 advice="lower --steps or --episodes", rows=config.episodes,
                 row_bytes=demo_episode_bytes(road.lanes), row_what="episodes' statistics")
    # the run-directory rule (lanegame.runio): refused before anything is driven
    with (run_directory(args.out, "demo", overwrite=args.overwrite) if args.out is not None
          else contextlib.nullcontext()) as rd:
        chunks = -(-config.episodes // held)
        announce(drive_budget("grid", config.steps, held, chunks,
                              f"{config.episodes:,} episodes ({chunks:,} batch(es) of "
                              f"{held:,})", rows=config.episodes,
                              row_bytes=demo_episode_bytes(road.lanes)))
        return _run(args, config, road, rd, started)


def _run(args: argparse.Namespace, config: DemoConfig, road: Road, rd, started: float) -> int:
    result = pipeline.demo(road, config)
    gT = result.gamma_T
    print(f"road {road.name} ({road.rows} rows x {road.lanes} lanes, D = {road.region_length}, "
          f"p = {road.spawn_probability:g}), policy {config.policy}: {config.episodes} episodes "
          f"x {config.steps} steps, seed {config.seed}, gamma {config.gamma:g}")
    print(pipeline.format_table(result.table))
    print("time share, off-paved, collisions: per step, split by the lane the step ends in; "
          "mu: discounted feature sums. MC: mean ± 95% CI half-width; exact: the exact model "
          f"for a {config.steps}-step drive; exact inf: mu of the infinite discounted sum.")
    if gT > 1e-3:
        print(f"note: gamma^T = {gT:.2g}: the {config.steps}-step sums truncate mu; "
              "compare them with 'mu exact', not 'mu exact inf'.")
    if rd is not None:
        write_demo(result, rd.staging, started)
        print(f"wrote {rd.path / 'demo.csv'} and {rd.path / 'manifest.json'}")
    return 0

