"""``lanegame report DIR``: build the report of a run directory
(:func:`lanegame.evaluation.report.build_report`), write it beside the run's outputs
(:func:`lanegame.evaluation.report.write_report`) and print its summary."""

from __future__ import annotations

import argparse
from pathlib import Path

# --help: what the command does and writes, then examples (docs/cli.md is built from these)
DESCRIPTION = """\
Builds the report of a run directory of `lanegame evaluate`, `lanegame batch` or
`lanegame reproduce` from its files only (metrics.parquet or metrics.csv, every
calibration.json and manifest.json), and writes DIR/report.md with its figures in
DIR/report/, and DIR/report.html, one self-contained file.

Its sections: a computed summary (each composite against the best primitive per road and
backend, within the 95% interval of the difference; the headline composite and why; the
oracle as a reference row; how each backend agrees with the grid); the settings; the
composites against the primitives; the grid against the simulators (one scatter per rate
with 95% bars, bias, Pearson r, Spearman's rho and the share within the interval); the
roads' terrain; per road the three rates; the rank correlations between backends; the
calibrated traffic; and the thesis's Appendix C beside ours. A run with several learners,
seeds or settings shows each combination as its own variant; a run with traffic modes adds
the robustness sections.
"""

EPILOG = """\
examples:
  lanegame report runs/eval
  lanegame report runs/compare
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report", help="Markdown + self-contained HTML report of a run directory",
        description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", metavar="DIR", help="a lanegame batch or evaluate run directory")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # imported here: the report engine brings matplotlib, which no other command's start-up
    # (--help, a refusal, an estimate) needs
    from ..evaluation.report import build_report, write_report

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

