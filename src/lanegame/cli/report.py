"""``lanegame report DIR``: build the report of a run directory and write it beside the run's
outputs (:func:`lanegame.evaluation.report.write_report`, ``DIR/report.md``, ``DIR/report/``
and ``DIR/report.html``; nothing else in DIR is touched), then print its verdict. A
``lanegame reproduce`` run (:func:`lanegame.evaluation.reproduction.is_reproduction_run`) gets
the reproduction report (:mod:`lanegame.evaluation.reproduction`), an evaluate or batch run
the run report (:mod:`lanegame.evaluation.run_report`), a compose run the composition's
(:mod:`lanegame.evaluation.compose_report`)."""

from __future__ import annotations

import argparse
from pathlib import Path

# --help: what the command does and writes, then examples (docs/cli.md is built from these)
DESCRIPTION = """\
Builds the report of a run directory of `lanegame evaluate`, `lanegame batch`,
`lanegame reproduce` or `lanegame compose` from its files only (metrics.parquet or
metrics.csv, every calibration.json and manifest.json; for a reproduce run its evaluation/,
experiments/ and basis/; for a compose run its tables, figure and manifest), and writes
DIR/report.md with its figures in DIR/report/, and DIR/report.html, one self-contained
file.

It opens with a verdict (at most five sentences) and its headline figure; long tables are
folded below their figures. For an evaluate or batch run: the verdict (each composite
against the best primitive per road and backend, within the 95% interval of the difference;
the headline composite and why; the oracle as a reference row; how each backend agrees with
the grid); the summary; the settings (per task where a batch sweeps seeds or settings); the
composites against the primitives; the grid against the simulators (one scatter per rate
with 95% bars, bias, Pearson r, Spearman's rho and the share within the interval); the
roads' terrain; per road the three rates; the rank correlations between backends; the
calibrated traffic; and the thesis's Appendix C beside ours. A run with several learners,
seeds or settings shows each combination as its own variant; a run with traffic modes adds
the robustness sections. For a reproduce run: the verdict (did the thesis reproduce), thesis
Figures 4.24 and 4.25, the statements of where ours agree and differ, the settings, Tables
C.1 and C.2 beside ours, the section 4.4 experiments and the detail tables. For a compose
run: the dominant primitive per region, the final games, the worst case over nature's
traffic processes, the assignment and the state-level gate, under its figure. A basis run
directory has no report (no metrics: it is refused).
"""

EPILOG = """\
examples:
  lanegame report runs/eval
  lanegame report runs/compare
  lanegame report runs/reproduce
  lanegame report runs/compose-road6
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report", help="Markdown + self-contained HTML report of a run directory",
        description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", metavar="DIR",
                   help="a lanegame evaluate, batch, reproduce or compose run directory")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # imported here: the report engine brings matplotlib, which no other command's start-up
    # (--help, a refusal, an estimate) needs
    from ..evaluation.compose_report import is_composition_run
    from ..evaluation.report import write_report
    from ..evaluation.reproduction import is_reproduction_run
    from ..runio import check_writable

    run_dir = Path(args.run_dir)
    if run_dir.is_dir():  # a read-only run fails now, not after the report is built
        for d in (run_dir, run_dir / "report"):
            if d.is_dir():
                check_writable(d, "the report (report.md, report/, report.html)")
    if is_composition_run(run_dir):
        from ..evaluation.compose_report import load_composition_report

        report = load_composition_report(run_dir)
    elif is_reproduction_run(run_dir):
        from ..evaluation.reproduction import load_reproduction_data, reproduction_report

        report = reproduction_report(load_reproduction_data(run_dir))
    else:
        from ..evaluation.run_report import build_report

        report = build_report(run_dir)
    md, page = write_report(report, run_dir)
    verdict = next((s.verdict for s in report.sections if s.verdict), [])
    for line in verdict:
        print(f"- {line}")
    glance = next((df for s in report.sections if s.title.startswith("Composites against")
                   for n, df, *_k in s.tables if n.startswith("at a glance")), None)
    if glance is not None and not glance.empty:
        print(glance.to_string(index=False))
    print(f"wrote {md} and {page}")
    return 0
