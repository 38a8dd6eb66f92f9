"""``lanegame reproduce``: the thesis's Chapter 4 end to end: the basis
(:func:`lanegame.evaluation.runs.run_basis_step`, unless ``--basis``), the compositions and
the evaluation (:func:`lanegame.pipeline.reproduce.reproduce`, computed), written into a run
directory with the report (:func:`lanegame.evaluation.runs.write_reproduction`), then the
report's statements."""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from ..evaluation.runs import ReproductionWriter, run_basis_step, write_reproduction
from ..pipeline.compose import load_basis
from ..pipeline.reproduce import ReproduceConfig, quick_config, reproduce, say
from ..runio import run_directory
from .compose import (
    add_collision_weight_option,
    collision_budget_from_args,
    collision_weight_from_args,
)
from .evaluate import add_yardstick_options, tolerances_from_args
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
4. the report, the same as `lanegame report DIR` builds from those outputs:
   DIR/report.md (figures in DIR/report/) and the self-contained DIR/report.html. It opens
   with a verdict (did the thesis reproduce: Tables C.1/C.2, where ours differ and why, the
   composites beyond the thesis), then thesis Figures 4.24 and 4.25, the computed
   statements of where the two agree and differ, the settings, Tables C.1 and C.2 beside
   ours, the section 4.4 experiments and the detail tables (long ones folded).

It prints the verdict and the statements when it is done.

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
    add_collision_weight_option(p)
    add_yardstick_options(p)
    add_out_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    started = time.time()
    cfg = quick_config() if args.quick else ReproduceConfig()
    ev = cfg.evaluate
    cfg = replace(cfg, evaluate=replace(ev, composition=replace(
        ev.composition, collision_weight=collision_weight_from_args(args),
        collision_budget=collision_budget_from_args(args))))
    tol = tolerances_from_args(args)
    if tol:
        cfg = replace(cfg, evaluate=replace(cfg.evaluate, **tol))
    basis = Path(args.basis) if args.basis else None
    if basis is not None:
        load_basis(basis)
    with run_directory(args.out, "reproduce", overwrite=args.overwrite) as rd:
        out = rd.staging
        if basis is None:
            say("step 1/4: basis (Phase 1, MWAL on R1..R8)")
            basis_dir = run_basis_step(out, cfg, args.workers)
        else:
            say(f"step 1/4: reusing the basis in {basis}")
            basis_dir = basis
        basis_seconds = time.time() - started
        # each composition written as it arrives, while the workers compute the rest
        writer = ReproductionWriter(out)
        res = reproduce(cfg, basis_dir, args.workers, on_composition=writer)
        # the basis step ran before reproduce: its time is the basis's
        res = replace(res, started=started, times={**res.times,
                                                   "basis": basis_seconds + res.times["basis"]})
        say("step 4/4: report")
        report = write_reproduction(res, out, args.workers, writer)
        from ..evaluation.reproduction import STATEMENTS

        # what the report answers first: its verdict, then its statements
        for sec in report.sections:
            for line in sec.verdict + (sec.text if sec.title == STATEMENTS else []):
                print(line)
        print(f"total {res.times['total']:.0f} s")
    print(f"report: {rd.path / 'report.md'} and {rd.path / 'report.html'}")
    return 0
