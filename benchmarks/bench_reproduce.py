"""Wall time of ``lanegame reproduce`` in exact mode (target: under 5 minutes on the 2-core
machine), and of one default composition per road length. Prints one JSON object.

    python benchmarks/bench_reproduce.py [--basis DIR] [--quick] [--out DIR]

``--basis`` reuses a basis (then the basis step is not timed); without it the basis step runs
as ``lanegame reproduce`` runs it.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--basis")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out")
    args = ap.parse_args()
    from lanegame import cli

    out = Path(args.out or tempfile.mkdtemp(prefix="bench-reproduce-"))
    argv = ["reproduce", "--out", str(out)]
    if args.basis:
        argv += ["--basis", args.basis]
    if args.quick:
        argv.append("--quick")
    t0 = time.time()
    code = cli.main(argv)
    wall = time.time() - t0
    man = json.loads((out / "manifest.json").read_text()) if code == 0 else {}
    import pandas as pd

    from lanegame.evaluation.evaluate import targets

    result = {"benchmark": "reproduce", "exit": code, "wall_seconds": round(wall, 1),
              "target_seconds": 300, "quick": args.quick, "basis_reused": bool(args.basis),
              "steps": {k: round(v, 1) for k, v in man.get("times", {}).items()}, "out": str(out)}
    if code == 0:
        t = targets(pd.read_csv(out / "evaluation" / "metrics.csv"))
        tab = t["table"].set_index("road")
        result.update(reward_ok_roads=t["reward_ok"], roads=t["roads"],
                      off_paved_best_roads=t["off_paved_best"],
                      thesis_off_paved_best_roads=t["thesis_off_paved_best"],
                      long_roads_off_paved_best={r: bool(tab.at[r, "off_paved_best"])
                                                 for r in ("road10", "road11") if r in tab.index})
    print(json.dumps(result))
    return code


if __name__ == "__main__":
    sys.exit(main())
