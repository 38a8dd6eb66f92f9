"""``lanegame reproduce``: the thesis's Chapter 4 end to end
(:func:`lanegame.pipeline.reproduce.reproduce`) into a run directory, then its statements."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd

from ..pipeline.compose import load_basis
from ..pipeline.reproduce import ReproduceConfig, quick_config, reproduce, statements
from ..runio import run_directory, write_manifest
from .options import add_out_options, workers

# --help: what the command does and writes, then examples (docs/cli.md is built from these)
DESCRIPTION = """\
Reproduces the thesis's Chapter 4 in one run directory:

1. Phase 1, the basis: MWAL on R1..R8 (thesis 4.3) into DIR/basis, as `lanegame basis`
   writes it (--basis DIR reuses one instead);
2. Phase 2, the section 4.4 experiments, each into DIR/experiments/<id>/ as
   `lanegame compose --experiment <id>` writes it;
3. the section 4.5 evaluation on road1..road11 into DIR/evaluation/, as
   `lanegame evaluate` writes it;
4. the report, built from those outputs only: DIR/report.md (figures in DIR/report/) and
   the self-contained DIR/report.html. It opens with the thesis-vs-lanegame tables and the
   computed statements of where the two agree and where they differ.

--quick runs the same chain on tiny budgets: a check that everything works, not a
reproduction.
"""

EPILOG = """\
examples:
  lanegame reproduce --out runs/reproduce
  lanegame reproduce --quick --out runs/quick
  lanegame reproduce --basis runs/reproduce/basis --out runs/again
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "reproduce", help="basis -> 4.4 experiments -> evaluation -> report (thesis Ch. 4)",
        description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="lanegame-reproduction", metavar="DIR",
                   help="output directory (default ./lanegame-reproduction)")
    p.add_argument("--quick", action="store_true", help="tiny budgets (smoke test)")
    p.add_argument("--basis", metavar="DIR", help="reuse this basis (skip step 1)")
    p.add_argument("--workers", type=workers, default=2, metavar="N",
                   help="processes for the basis, the compositions and the drives (default 2)")
    add_out_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    started = time.time()
    cfg = quick_config() if args.quick else ReproduceConfig()
    basis = Path(args.basis) if args.basis else None
    if basis is not None:
        load_basis(basis)
    with run_directory(args.out, "reproduce", overwrite=args.overwrite) as rd:
        out = rd.staging
        res = reproduce(out, cfg, basis, args.workers)
        write_manifest(out, "reproduce", cfg, cfg.evaluate.seed, started,
                       {"times": res["times"], "basis_hash": res["basis_hash"],
                        "basis_dir": str(basis or rd.path / "basis")})
        metrics = pd.read_csv(out / "evaluation" / "metrics.csv")
        gaps_path = out / "evaluation" / "gaps.csv"
        gaps = pd.read_csv(gaps_path) if gaps_path.exists() else None
        comp_path = out / "evaluation" / "comparisons.csv"
        comparisons = pd.read_csv(comp_path) if comp_path.exists() else None
        for s in statements(metrics, None, gaps, comparisons):
            print(s)
        print(f"total {res['times']['total']:.0f} s")
    md, html = (rd.path / Path(res[k]).relative_to(out) for k in ("report_md", "report_html"))
    print(f"report: {md} and {html}")
    return 0

