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

__all__ = ["PAGE_PX", "header_words", "html_table", "md_table", "reference_tables",
           "split_wide", "table_cells"]

#: The width a report's table may take, in CSS pixels: the page is at most 1,200 px wide with
#: 1 em of padding each side (lanegame.evaluation.report.CSS), less a margin for the estimate
#: (measured in Chromium: up to 6% under the rendered width).
PAGE_PX = 1120

# a column name's words: the parts of a name that are not English words, matched as whole
# parts between underscores (so that "step_" is not read as a "p" part)
_WORDS = {"lp": "LP", "mw": "MW", "p": "P", "ci95": "± 95%"}


def header_words(name: object) -> str:
    """A column's name as a table's header shows it, in words: ``off_paved_ci95`` ->
    ``off-paved ± 95%``, ``exact_collision_rate`` -> ``exact collision rate``, ``lp_value``
    -> ``LP value``; a name without an underscore as it is."""
    text = str(name)
    if "_" not in text:
        return text
    parts = text.replace("off_paved", "off-paved").split("_")
    return " ".join(_WORDS.get(w, w) for w in parts if w).strip()


def table_cells(df: pd.DataFrame, index: bool = False,
                kinds: Mapping[str, str] | None = None) -> tuple[list[str], list[list[str]]]:
    """The header (in words, :func:`header_words`) and the formatted cells of ``df``;
    ``kinds`` overrides the kind of a column (by its name) where the name does not tell it."""
    d = df.reset_index() if index else df
    cols = [str(c) for c in d.columns]
    kind = [(kinds or {}).get(c, column_kind(c)) for c in cols]
    rows = [[cell(v, k) for v, k in zip(row, kind, strict=True)]
            for row in d.itertuples(index=False)]
    return [header_words(c) for c in cols], rows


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


def _width_px(header: str, cells: list[str], first: bool) -> int:
    """A column's estimated rendered width in CSS pixels (0.85 em sans-serif: 9 px a
    character, bold headers and wide digits included, and 14 px of padding and border): a
    header wraps at its spaces and hyphens; a cell does too, but for the first column's (never
    wrapped) and a number's."""
    def longest(text: str, wrap: bool) -> int:
        # a browser breaks a line at a space and after a hyphen
        words = text.replace("-", "- ").split()
        return max((len(w) for w in words), default=0) if wrap else len(text)

    chars = max([longest(header, True)]
                + [longest(c, not first and not _number(c)) for c in cells])
    return 9 * chars + 14


def _number(text: str) -> bool:
    return text.replace(".", "", 1).replace("-", "", 1).replace("%", "").replace(
        " s", "").replace(",", "").isdigit()


def split_wide(df: pd.DataFrame, kinds: Mapping[str, str] | None = None,
               width: int = PAGE_PX) -> list[pd.DataFrame]:
    """``df`` as tables that each fit ``width`` CSS pixels (estimated, :func:`_width_px`):
    ``[df]`` when it fits, else its columns in consecutive parts (each part's
    ``attrs["columns"]`` says which: ``"columns road1 to road6 thesis"``), each part led by the key
    columns (the leading columns of text: ``road``, ``policy``), and a column whose name
    extends the one before it (``road1 thesis`` after ``road1``) kept beside it. So that
    nothing of a wide table hides beyond a 1,280 px screen (thesis Tables C.1 and C.2 have
    23 columns)."""
    cols, rows = table_cells(df, kinds=kinds)
    widths = [_width_px(h, [r[i] for r in rows], i == 0) for i, h in enumerate(cols)]
    if sum(widths) <= width or df.shape[1] < 3:
        return [df]
    names = [str(c) for c in df.columns]
    keys = 0
    while keys < min(2, len(names) - 1) and not pd.api.types.is_numeric_dtype(
            df.iloc[:, keys]):
        keys += 1
    keys = max(keys, 1)
    # the other columns in groups that stay together
    groups: list[list[int]] = []
    for i in range(keys, len(names)):
        if groups and names[i].startswith(names[groups[-1][0]] + " "):
            groups[-1].append(i)
        else:
            groups.append([i])
    base = sum(widths[:keys])
    parts: list[list[int]] = [[]]
    used = base
    for g in groups:
        w = sum(widths[i] for i in g)
        if parts[-1] and used + w > width:
            parts.append([])
            used = base
        parts[-1] += g
        used += w
    # as many parts as the greedy fill needs, the groups shared out evenly between them
    k = len(parts)
    even = [[i for g in groups[j * len(groups) // k:(j + 1) * len(groups) // k] for i in g]
            for j in range(k)]
    if all(base + sum(widths[i] for i in p) <= width for p in even):
        parts = even
    out = []
    for p in parts:
        part = df.iloc[:, list(range(keys)) + p].copy()
        # what the part holds, for its name: "columns road1 to road6 thesis"
        part.attrs["columns"] = (f"columns {cols[p[0]]} to {cols[p[-1]]}" if len(p) > 1
                                 else f"column {cols[p[0]]}")
        out.append(part)
    return out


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
