"""``lanegame record``: a person drives, and the drive becomes a demonstration set
(docs/demonstrations.md).

``lanegame record ROAD --backend highway --out DIR`` opens highway-env's window on the road,
with the terrain on the lanes (green paved, brown unpaved) and the episode and step above.
Up changes to the lane on the left, Down to the lane on the right, no key stays (highway-env's
own manual-control keys); one decision per second of simulated time, ``--fps`` decisions per
second of your time. Esc or closing the window ends the session: the episodes completed so
far are written. ``--keys FILE`` drives headless from timed key presses (``TIME KEY`` per
line in time order, KEY one of left, right, hold-left, hold-right, release, esc, close),
through the same event loop.

DIR gets the set as ``lanegame demos`` writes it (Minari dataset, steps.parquet,
manifest.json); ``lanegame basis ROAD --demos DIR`` learns from it. Needs
``pip install 'lanegame[highway,demos]'``.
"""

from __future__ import annotations

import argparse
import time

from ..errors import UserError
from ..evaluation.files import write_demonstration_run
from ..runio import run_directory
from .options import add_out_options, positive_int, seed


def _fps(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: not a number") from None
    if not 0.1 <= value <= 60:
        raise argparse.ArgumentTypeError(f"{value}: decisions per second must lie in [0.1, 60]")
    return value


EPILOG = """\
examples:
  lanegame record R3 --out runs/me-r3
  lanegame record R3 --keys keys.txt --episodes 3 --out runs/scripted
  lanegame basis R3 --demos runs/me-r3 --out runs/basis-me
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "record", help="drive a road yourself in highway-env's window; write the set",
        description=__doc__.split("\n\n", 1)[1], epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("road", metavar="ROAD", help="built-in road name or road file")
    p.add_argument("--backend", default="highway", choices=("highway",),
                   help="the simulator with a window (highway-env)")
    p.add_argument("--traffic", default="thesis", metavar="MODE",
                   help="highway-env traffic: thesis, idm or mobil (MODE[:spread=F])")
    p.add_argument("--episodes", type=positive_int, default=3, metavar="N",
                   help="episodes to record (default 3)")
    p.add_argument("--steps", type=positive_int, default=200, metavar="T",
                   help="decisions per episode (default 200; lanegame basis's own demos use "
                        "2500: a shorter drive truncates the discounted sums, 0.99^200 = 0.13)")
    p.add_argument("--seed", type=seed, default=0,
                   help="traffic seed: episode e meets the traffic of lanegame demos ROAD "
                        "--backend highway --seed S (default 0)")
    p.add_argument("--keys", metavar="FILE",
                   help="headless: timed key presses instead of the keyboard")
    p.add_argument("--fps", type=_fps, default=1.0,
                   help="decisions per second of wall-clock time in the window (default 1)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    add_out_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    started = time.time()
    from ..demos import record as rec
    from ..demos import store
    from ..scenarios import load_road
    from .options import traffic_from_args

    road = load_road(args.road)
    cfg = rec.RecordConfig(episodes=args.episodes, steps=args.steps, seed=args.seed,
                           keys=args.keys, fps=args.fps,
                           traffic=traffic_from_args(args, "highway"))
    if cfg.keys is not None:
        rec.parse_keys(cfg.keys)  # a bad key file is refused before the directory is made
    elif not rec.has_display():
        raise UserError("no display for highway-env's window (DISPLAY is not set); record "
                        "headless with --keys FILE (timed key presses)")
    store.require_minari("--out")  # Minari is needed to write the set: say so before driving
    with run_directory(args.out, "record", overwrite=args.overwrite) as rd:
        demos = rec.record(road, cfg, progress=True)
        if demos.n_episodes == 0:
            raise UserError("no episode was completed; nothing written")
        dataset_id = write_demonstration_run(demos, rd.staging, "record", cfg, cfg.seed,
                                             started)
        print(demos.describe())
        print(f"wrote {rd.path}/{store.MINARI_DIR}/{dataset_id}, {store.PARQUET}, "
              f"manifest.json")
    return 0
