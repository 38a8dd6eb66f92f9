"""``lanegame demos``: write a demonstration set (docs/demonstrations.md).

Two sources:

* ``lanegame demos ROAD --out DIR``: drive ``--policy`` (expert, random or a policy .npz) on
  ``--backend`` (grid, highway or sumo; ``--traffic``) for ``--episodes`` episodes of
  ``--steps`` steps. The defaults and the seeding are ``lanegame basis``'s own
  demonstrations, so on the grid ``lanegame basis ROAD --demos DIR`` learns from exactly the
  episodes ``lanegame basis ROAD`` drives (same ``--seed``).
* ``lanegame demos --from-fcd trace.xml --scenario my.sumocfg --ego VEH_ID --out DIR``: read
  a SUMO floating-car-data trace (``sumo --fcd-output``) of your own scenario and discretise
  the ego's trajectory with the SUMO adapter's geometry (rows by distance, lanes by index,
  the nearest cars of the other vehicles in the same time step, terrain from the network's
  lane parameters); lane changes become left/right actions.

DIR gets the set as a Minari dataset (DIR/minari/<dataset_id>/, readable with
``minari.load_dataset`` once MINARI_DATASETS_PATH=DIR/minari), DIR/steps.parquet (one row per
step) and DIR/manifest.json. ``lanegame.demos.load(DIR)`` reads it in Python. Needs
``pip install 'lanegame[demos]'``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..adapters.registry import backend_names
from ..errors import UserError
from ..evaluation.files import write_demonstration_run
from ..runio import run_directory
from .options import add_memory_option, add_out_options, add_traffic_options, positive_int, seed

EPILOG = """\
examples:
  lanegame demos R3 --episodes 500 --out runs/demos-r3
  lanegame basis R3 --demos runs/demos-r3 --out runs/basis-r3
  lanegame demos road6 --policy random --backend highway --episodes 5 --steps 200 --out runs/rnd
  lanegame demos --from-fcd fcd.xml --scenario my.sumocfg --ego ego0 --out runs/fcd
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demos", help="write a demonstration set (Minari + Parquet) from a policy or an FCD trace",
        description=__doc__.split("\n\n", 1)[1], epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("road", nargs="?", metavar="ROAD",
                   help="built-in road name or road file (default with --scenario: its road)")
    p.add_argument("--policy", default="expert", metavar="POLICY",
                   help="expert (thesis 4.3.1), random (4.3.2) or a policy .npz file")
    p.add_argument("--backend", default="grid", choices=backend_names("drive"),
                   help="where the policy drives")
    add_traffic_options(p)
    p.add_argument("--episodes", type=positive_int, default=500, metavar="N",
                   help="episodes (default 500, as lanegame basis)")
    p.add_argument("--steps", type=positive_int, default=2500, metavar="T",
                   help="decisions per episode (default 2500, as lanegame basis)")
    p.add_argument("--seed", type=seed, default=0, help="master seed (default 0)")
    p.add_argument("--from-fcd", metavar="TRACE.xml",
                   help="read a SUMO FCD trace instead of driving (needs --scenario, --ego)")
    p.add_argument("--ego", metavar="VEH_ID",
                   help="with --from-fcd: the vehicle to follow (comma-separated: several)")
    p.add_argument("--collisions", metavar="FILE.xml",
                   help="with --from-fcd: SUMO's --collision-output of the same run (default: "
                        "a collision is a car in the ego's row of its new lane)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    add_out_options(p)
    add_memory_option(p)
    p.set_defaults(func=run)


def _road(args):
    from ..scenarios import load_road
    from ..scenarios.sumocfg import is_scenario

    if args.scenario and not is_scenario(args.scenario):
        raise UserError(f"--scenario: {args.scenario}: expected a SUMO configuration (.sumocfg)")
    if args.scenario and not Path(args.scenario).is_file():
        raise UserError(f"--scenario: {args.scenario}: no such file")
    if args.road and args.scenario:
        raise UserError("ROAD and --scenario: give one (the scenario is its own road)")
    item = args.road or args.scenario
    if not item:
        raise UserError("ROAD: name a road (or give --scenario)")
    return load_road(str(item))


def run(args: argparse.Namespace) -> int:
    started = time.time()
    from ..demos import store

    store.require_minari("--out")  # Minari writes the set: say so before anything is driven
    if args.from_fcd:
        from ..demos import fcd

        if not args.scenario:
            raise UserError("--from-fcd: needs --scenario my.sumocfg (the network the trace "
                            "was driven on)")
        if not args.ego:
            raise UserError("--from-fcd: needs --ego VEH_ID (the vehicle whose trajectory is "
                            "the demonstration)")
        if args.road:
            raise UserError("ROAD: not with --from-fcd (the road is the scenario's)")
        fcfg = fcd.FcdConfig(trace=str(args.from_fcd), scenario=str(args.scenario),
                             ego=str(args.ego), collisions=args.collisions)
        fcd.check_inputs(fcfg)
        config: object = fcfg
        with run_directory(args.out, "demos", overwrite=args.overwrite) as rd:
            demos = fcd.fcd_demos(fcfg)
            return _write(rd, demos, config, None, started, store)
    from ..demos.drive import DEMO_BACKENDS, DriveConfig, drive_demos, resolve_policy
    from .options import traffic_from_args

    if args.backend not in DEMO_BACKENDS:
        raise UserError(f"--backend: {args.backend!r}: choose from {', '.join(DEMO_BACKENDS)}")
    if args.ego or args.collisions:
        raise UserError(f"{'--ego' if args.ego else '--collisions'}: only with --from-fcd")
    road = _road(args)
    cfg = DriveConfig(policy=args.policy, backend=args.backend,
                      traffic=traffic_from_args(args, args.backend), episodes=args.episodes,
                      steps=args.steps, seed=args.seed)
    resolve_policy(road, cfg.policy)  # a bad policy is refused before the directory is made
    # every episode's records at once, and the set's recorded steps (lanegame.pipeline.budget)
    from ..pipeline.budget import DEMO_STEP_BYTES, check_memory

    check_memory(cfg.steps + 1, cfg.episodes, args.max_memory,
                 place=f"--steps {cfg.steps:,} x --episodes {{replicates:,}}",
                 advice="lower --episodes or --steps", rows=cfg.episodes * (cfg.steps + 1),
                 row_bytes=DEMO_STEP_BYTES, row_what="recorded steps of the set")
    with run_directory(args.out, "demos", overwrite=args.overwrite) as rd:
        print(f"driving {cfg.policy} on {road.name} ({cfg.backend}): {cfg.episodes} episodes "
              f"x {cfg.steps} steps, seed {cfg.seed}")
        demos = drive_demos(road, cfg, progress=True)
        return _write(rd, demos, cfg, cfg.seed, started, store)


def _write(rd, demos, config, seed_value, started: float, store) -> int:
    import numpy as np

    mu = demos.mu(0.99)
    dataset_id = write_demonstration_run(demos, rd.staging, "demos", config, seed_value,
                                         started, {"mu_gamma_0.99": np.asarray(mu).tolist()})
    print(demos.describe())
    names = ", ".join(f"{n} {v:.4f}" for n, v in zip(demos.feature_names, mu, strict=True))
    print(f"mu (gamma 0.99): {names}")
    print(f"wrote {rd.path}/{store.MINARI_DIR}/{dataset_id}, {store.PARQUET}, manifest.json")
    print(f"  Minari: MINARI_DATASETS_PATH={rd.path}/{store.MINARI_DIR} then "
          f"minari.load_dataset({dataset_id!r})")
    return 0
