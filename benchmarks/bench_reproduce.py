"""Wall time of ``lanegame reproduce`` in exact mode (target: under 5 minutes on the 2-core
machine), and of one default composition per road length. Prints one JSON object.

    python benchmarks/bench_reproduce.py [--basis DIR] [--quick] [--out DIR] [--smoke]

``--basis`` reuses a basis (then the basis step is not timed); without it the basis step runs
as ``lanegame reproduce`` runs it (the pipeline's :func:`lanegame.pipeline.reproduce.reproduce`,
called here directly). ``--smoke`` checks that the script works: ``--quick`` on a
stand-in basis (each basis road's expert as its primitive), so no learning is timed.
The command's own progress output goes to stderr; stdout carries only the JSON object.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--basis")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out")
    ap.add_argument("--smoke", action="store_true",
                    help="--quick on a stand-in basis: check the script runs")
    args = ap.parse_args()
    from lanegame import cli
    from lanegame.errors import UserError
    from lanegame.evaluation.basis_runs import load_basis

    out = Path(args.out or tempfile.mkdtemp(prefix="bench-reproduce-"))
    if args.smoke:
        args.quick = True
        args.basis = args.basis or str(standin_basis(
            Path(tempfile.mkdtemp(prefix="bench-reproduce-basis-"))))
    basis = Path(args.basis) if args.basis else None
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    times: dict = {}
    try:
        if basis is not None:
            load_basis(basis)
        # the command itself: the basis step, the compositions and drives, the writing
        argv = ["reproduce", "--out", str(out), "--overwrite", "--workers", "2",
                *(["--quick"] if args.quick else []),
                *(["--basis", str(basis)] if basis is not None else [])]
        with contextlib.redirect_stdout(sys.stderr):
            code = cli.main(argv)
        if code == 0:
            times = json.loads((out / "manifest.json").read_text())["times"]
    except UserError as exc:
        print(f"bench_reproduce: {exc}", file=sys.stderr)
        code = 2
    wall = time.time() - t0
    import pandas as pd

    from lanegame.evaluation.thesis_targets import targets

    result = {"benchmark": "reproduce", "smoke": args.smoke, "exit": code,
              "wall_seconds": round(wall, 1),
              "target_seconds": 300, "quick": args.quick, "basis_reused": bool(args.basis),
              "steps": {k: round(v, 1) for k, v in times.items()}, "out": str(out)}
    if code == 0:
        t = targets(pd.read_csv(out / "evaluation" / "metrics.csv"))
        tab = t["table"].set_index("road")
        result.update(reward_ok_roads=t["reward_ok"], roads=t["roads"],
                      off_paved_best_roads=t["off_paved_best"],
                      thesis_off_paved_best_roads=t["thesis_off_paved_best"],
                      long_roads_off_paved_best={r: bool(tab.at[r, "off_paved_best"])
                                                 for r in ("road10", "road11") if r in tab.index})
    if args.smoke and not args.out:  # nothing to inspect: remove the temporary run
        shutil.rmtree(out, ignore_errors=True)
        shutil.rmtree(args.basis, ignore_errors=True)
        result["out"] = None
    print(json.dumps(result))
    return code


def standin_basis(d: Path) -> Path:
    """The expert of each basis road as its primitive, in ``d/policies/<road>.npz`` as
    ``lanegame basis`` writes them."""
    from lanegame.evaluation.files import write_policy
    from lanegame.grid import expert_policy
    from lanegame.scenarios import load_road, load_suite

    (d / "policies").mkdir(parents=True, exist_ok=True)
    for name in load_suite("thesis").basis:
        road = load_road(name)
        write_policy(expert_policy(road.terrain, road.region_length, name=name),
                     d / "policies" / f"{name}.npz")
    return d


if __name__ == "__main__":
    sys.exit(main())
