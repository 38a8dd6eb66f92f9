"""``lanegame report DIR``: build the report of a run directory
(:func:`lanegame.evaluation.report.build_report`), write it beside the run's outputs
(:func:`lanegame.evaluation.report.write_report`) and print its summary."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..evaluation import report
from ..evaluation.report import build_report, write_report


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report", help="Markdown + self-contained HTML report of a run directory",
        description=report.__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", metavar="DIR", help="a lanegame batch or evaluate run directory")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    report = build_report(Path(args.run_dir))
    md, page = write_report(report, Path(args.run_dir))
    summary = next((s.text for s in report.sections if s.title == "Summary"), [])
    for line in summary:
        print(f"- {line}")
    glance = next((df for s in report.sections if s.title.startswith("Composites against")
                   for _n, df in s.tables), None)
    if glance is not None and not glance.empty:
        print(glance.to_string(index=False))
    print(f"wrote {md} and {page}")
    return 0

