"""What a report is made of: :class:`Section` and :class:`Report`, plain data that the report
engine (:func:`lanegame.evaluation.report.write_report`) lays out and that every report
builder fills (the run report :mod:`lanegame.evaluation.run_report`, the reproduction
:mod:`lanegame.evaluation.reproduction`, the robustness sections
:mod:`lanegame.evaluation.robustness`). A module of its own so that the builders and the
engine import it and never each other.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import pandas as pd

__all__ = ["MAX_VERDICT_LINES", "Report", "Section"]

#: A verdict is read at a glance: at most this many lines.
MAX_VERDICT_LINES = 5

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


@dataclass
class Report:
    """A title, an optional line under it (``subtitle``) and the sections in reading order."""

    title: str
    sections: Sequence[Section]
    subtitle: str = ""
