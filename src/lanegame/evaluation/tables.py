"""Tables as text: Markdown and HTML of a data frame (each number in the format of its column's
kind, :func:`lanegame.fmt.column_kind`: rates to 4 decimals, seconds ``66.3 s``, shares as
percentages, counts as integers; NaN blank), shared by the report, ``lanegame reproduce`` and
``lanegame evaluate``'s ``tables.md``; and the thesis's Appendix C tables (Tables C.1 and C.2,
shipped in ``lanegame.evaluation.reference``, docs/model.md section 5.4).
"""

from __future__ import annotations

import html
from collections.abc import Mapping
from numbers import Number

import pandas as pd

from ..fmt import cell, column_kind

__all__ = ["html_table", "md_table", "reference_tables", "table_cells"]


def table_cells(df: pd.DataFrame, index: bool = False,
                kinds: Mapping[str, str] | None = None) -> tuple[list[str], list[list[str]]]:
    """The header and the formatted cells of ``df``; ``kinds`` overrides the kind of a column
    (by its name) where the name does not tell it."""
    d = df.reset_index() if index else df
    cols = [str(c) for c in d.columns]
    kind = [(kinds or {}).get(c, column_kind(c)) for c in cols]
    rows = [[cell(v, k) for v, k in zip(row, kind, strict=True)]
            for row in d.itertuples(index=False)]
    return cols, rows


def md_table(df: pd.DataFrame, index: bool = False,
             kinds: Mapping[str, str] | None = None) -> str:
    """A Markdown table of ``df`` (:func:`table_cells`, ``|`` escaped); with ``index`` the
    (named) index is the first column. Shared by report, reproduce and evaluate's
    ``tables.md``."""
    cols, rows = table_cells(df, index, kinds)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(v.replace("|", "\\|") for v in row) + " |")
    return "\n".join(lines)


def html_table(df: pd.DataFrame, index: bool = False,
               kinds: Mapping[str, str] | None = None) -> str:
    """The HTML table of :func:`md_table`'s cells."""
    cols, rows = table_cells(df, index, kinds)
    d = df.reset_index() if index else df
    # words left-aligned, numbers right-aligned (class "t": a cell of text)
    text = [[not isinstance(v, Number) or isinstance(v, bool) for v in row]
            for row in d.itertuples(index=False)]
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join("<tr>" + "".join(
        ('<td class="t">' if t else "<td>") + f"{html.escape(v)}</td>"
        for v, t in zip(row, flags, strict=True)) + "</tr>"
        for row, flags in zip(rows, text, strict=True))
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def reference_tables() -> dict[str, pd.DataFrame]:
    """Thesis Tables C.1 (``off_paved_rate``) and C.2 (``collision_rate``): policy x road."""
    from importlib import resources

    folder = resources.files("lanegame.evaluation").joinpath("reference")
    out = {}
    for key, name in (("off_paved_rate", "thesis_table_c1_offpaved.csv"),
                      ("collision_rate", "thesis_table_c2_collisions.csv")):
        with folder.joinpath(name).open("r") as fh:
            out[key] = pd.read_csv(fh, comment="#").set_index("policy")
    return out
