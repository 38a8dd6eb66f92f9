"""What a report is made of: :class:`Section` and :class:`Report`, plain data that the report
engine (:func:`lanegame.evaluation.report.write_report`) lays out and that every report
builder fills (the run report :mod:`lanegame.evaluation.run_report`, the reproduction
:mod:`lanegame.evaluation.reproduction`, the robustness sections
:mod:`lanegame.evaluation.robustness`). A module of its own so that the builders and the
engine import it and never each other.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import pandas as pd

__all__ = ["MAX_VERDICT_LINES", "Report", "Section", "verdict_problems"]

#: A verdict is read at a glance: at most this many lines.
MAX_VERDICT_LINES = 5

# "N of": a count, which must name its total ("N of M"); not the tail of a decimal or
# an exponent ("8.95e-03 of the linear programme's")
_COUNT_OF = re.compile(r"(?<![\d.eE+\-])\b(\d(?:[\d,]*\d)?) of (?!(?:all |the )?\d)")
# a count of equivalence verdicts: "N equivalent", "equivalent N", or a line on equivalence
# that states "N of M"
_EQUIVALENT = re.compile(r"\b\d(?:[\d,]*\d)? (?:rows? )?equivalent\b|\bequivalent \d")
_EQUIVALENCE = re.compile(r"\bequivalen(?:t|ce)\b")
_OF_TOTAL = re.compile(r"\bof \d")
# the share that is not decided: TOST's inconclusive rows; a paired verdict's tied and
# undecided cells (docs/model.md section 9)
_UNDECIDED = re.compile(r"\b(?:\d(?:[\d,]*\d)? (?:inconclusive|undecided)|"
                        r"(?:inconclusive|tied|undecided) \d)")


def verdict_problems(line: str) -> list[str]:
    """Why a verdict line could mislead, or ``[]``: a count stated without its total ("75 of"
    not followed by a number); or a count of equivalence verdicts ("75 equivalent", or a line
    on equivalence stating "75 of 462") without the share left undecided beside it (the
    inconclusive rows of an equivalence test, the tied or undecided cells of a paired
    verdict) and without its total. Every :class:`Section` refuses such a verdict line, so
    that no report kind states a share as a bare count."""
    out = []
    for m in _COUNT_OF.finditer(line):
        out.append(f"the count {m.group(0).strip()!r} names no total")
    counts = _EQUIVALENT.search(line) or (_EQUIVALENCE.search(line) and _OF_TOTAL.search(line))
    if counts:
        if not _UNDECIDED.search(line):
            out.append("an equivalence count without the inconclusive (undecided) count")
        if not _OF_TOTAL.search(line):
            out.append("an equivalence count without its total")
    return out


#: A figure: (name, PNG bytes) or (name, PNG bytes, caption).
FigureItem = tuple[str, bytes] | tuple[str, bytes, str]
#: A table: (name, frame) or (name, frame, {column: kind}) where a column's name does not tell
#: the kind of its numbers (lanegame.fmt.column_kind).
TableItem = tuple[str, pd.DataFrame] | tuple[str, pd.DataFrame, Mapping[str, str]]


def table_parts(item: TableItem) -> tuple[str, pd.DataFrame, Mapping[str, str] | None]:
    """(name, frame, kinds or None) of a :data:`TableItem` of either length."""
    if len(item) == 3:
        return item[0], item[1], item[2]
    return item[0], item[1], None


@dataclass
class Section:
    """One section of a report, shown in this order: ``verdict`` (at most
    :data:`MAX_VERDICT_LINES` lines, highlighted), ``text`` (paragraphs, or a bulleted list
    with ``bullets``), ``figures`` (name, PNG[, caption]), ``beside`` (figure name, PNG, table
    name, frame: the figure's numbers next to it), then ``tables`` (name, frame[, kinds]; a
    table of more than 20 rows is folded) and ``details`` (the same; always folded)."""

    title: str
    text: list[str]
    tables: Sequence[TableItem] = field(default_factory=list)
    figures: Sequence[FigureItem] = field(default_factory=list)
    beside: list[tuple[str, bytes, str, pd.DataFrame]] = field(default_factory=list)
    details: Sequence[TableItem] = field(default_factory=list)
    verdict: list[str] = field(default_factory=list)
    bullets: bool = False

    def __post_init__(self) -> None:
        if len(self.verdict) > MAX_VERDICT_LINES:
            raise ValueError(f"section {self.title!r}: a verdict of {len(self.verdict)} lines "
                             f"(at most {MAX_VERDICT_LINES})")
        for line in self.verdict:
            problems = verdict_problems(line)
            if problems:
                raise ValueError(f"section {self.title!r}: verdict line {line!r}: "
                                 + "; ".join(problems))


@dataclass
class Report:
    """A title, an optional line under it (``subtitle``) and the sections in reading order."""

    title: str
    sections: Sequence[Section]
    subtitle: str = ""
