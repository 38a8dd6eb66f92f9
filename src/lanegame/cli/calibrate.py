"""``lanegame calibrate``: parse the options into a
:class:`~lanegame.pipeline.calibrate.CalibrateConfig`, estimate the grid's traffic
(:func:`lanegame.pipeline.calibrate.calibrate`), write it into a run directory
(:func:`lanegame.evaluation.basis_runs.write_calibration`) and print the estimates."""

from __future__ import annotations

import time

from ..errors import SettingError, UserError
from ..pipeline import calibrate as pipeline
from ..pipeline.budget import announce, drive_budget
from ..pipeline.calibrate import BACKENDS, CalibrateConfig, CalibrationResult
from ..pipeline.traffic import road_traffic
from ..runio import run_directory
from ..scenarios import check_distinct, resolve_roads
from ..scenarios.sumocfg import is_scenario
from .options import add_out_options, add_traffic_options, scenario_roads, seed, traffic_from_args


def _table(result: CalibrationResult) -> str:
    lo, hi = result.spawn_ci95
    lines = [f"{'parameter':<18}{'estimate':>10}{'95% CI':>20}{'configured':>12}",
             (f"{'spawn p':<18}{result.spawn_probability:>10.4f}"
              f"{f'[{lo:.4f}, {hi:.4f}]':>20}"
              f"{result.configured_spawn_probability:>12.4f}")]
    for j, (w, (lo, hi), c) in enumerate(zip(result.lane_weights, result.lane_weights_ci95,
                                             result.configured_lane_weights, strict=True)):
        lines.append(f"{f'lane {j + 1} weight':<18}{w:>10.4f}{f'[{lo:.4f}, {hi:.4f}]':>20}"
                     f"{c:>12.4f}")
    lines.append(f"{result.arrivals} arrivals in {result.observed_steps} steps "
                 f"({result.backend})")
    return "\n".join(lines)


# --help: what the command does and writes, then examples (docs/cli.md is built from these)
DESCRIPTION = """\
Estimates the grid's traffic from a simulator: the spawn probability (Bernoulli maximum
likelihood) and the lane distribution (multinomial maximum likelihood) from the arrivals an
observer at the far edge of the window sees, with Wilson 95% intervals, under --traffic.
Arrivals are pooled over the roads. Writes DIR/calibration.json and DIR/manifest.json;
`lanegame evaluate --calibrated DIR/calibration.json` then runs the grid with that traffic,
so that grid and simulator are compared on equal traffic (docs/model.md section 8.6).
"""

EPILOG = """\
examples:
  lanegame calibrate --backend sumo road6 --out runs/cal
  lanegame calibrate --backend highway --traffic idm thesis --out runs/cal-idm
  lanegame calibrate my.sumocfg --out runs/cal-my
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate", help="estimate the grid's traffic parameters from a simulator",
        description=DESCRIPTION, epilog=EPILOG)
    p.add_argument("roads", nargs="*", metavar="ROAD",
                   help="built-in road or suite name, .toml, .net.xml or .sumocfg file "
                        "(arrivals are pooled)")
    p.add_argument("--backend", choices=BACKENDS,
                   help="the simulator observed (required, except that a .sumocfg scenario "
                        "alone implies sumo)")
    add_traffic_options(p)
    p.add_argument("--steps", type=int, default=2000, help="steps observed per episode")
    p.add_argument("--episodes", type=int, default=1, help="episodes per road")
    p.add_argument("--seed", type=seed, default=0, help="random seed of the simulator")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output directory (calibration.json, manifest.json)")
    add_out_options(p)
    p.set_defaults(func=_run)


def _run(args) -> int:
    started = time.time()
    if args.steps < 1:
        raise UserError(f"--steps: {args.steps}: must be at least 1")
    if args.episodes < 1:
        raise UserError(f"--episodes: {args.episodes}: must be at least 1")
    items = scenario_roads(args, default=())
    if not items:
        raise UserError("ROAD: no road given (name roads, or a SUMO scenario with --scenario)")
    if args.backend is None:
        if not all(is_scenario(i) for i in items):
            raise UserError("--backend: required (sumo or highway); only a SUMO scenario "
                            "implies --backend sumo")
        args.backend = "sumo"
    try:  # pooled arrivals: each road once
        roads = check_distinct(resolve_roads(items))
    except SettingError as exc:  # the roads are this command's positional ROAD
        raise UserError(f"ROAD: {exc.problem}") from None
    config = CalibrateConfig(args.backend, tuple(r.name for r in roads), args.steps,
                             args.episodes, args.seed, traffic_from_args(args, args.backend))
    for road in roads:
        road_traffic(config, road)  # a mode on a scenario fails before anything runs
    pipeline.arrivals_observer(args.backend)  # fail before creating anything
    with run_directory(args.out, "calibrate", overwrite=args.overwrite) as rd:
        announce(drive_budget(args.backend, args.steps, args.episodes, len(roads),
                              f"{len(roads)} road(s) x {args.episodes} episode(s)"))
        result = pipeline.calibrate(roads, config)
        from ..evaluation.basis_runs import write_calibration

        write_calibration(result, rd.staging / "calibration.json", started)
        print(_table(result))
    print(f"wrote {rd.path / 'calibration.json'}")
    return 0

