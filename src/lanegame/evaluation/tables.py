"""Tables as text: Markdown and HTML of a data frame (floats to 4 decimals, NaN blank), shared
by the report, ``lanegame reproduce`` and ``lanegame evaluate``'s ``tables.md``; and the
thesis's Appendix C tables (Tables C.1 and C.2, shipped in ``lanegame.evaluation.reference``,
docs/model.md section 5.4).
"""

from __future__ import annotations

import html
import math

import pandas as pd

__all__ = ["html_table", "md_table", "reference_tables"]


def _fmt_cell(v) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.4f}"
    return str(v)


def md_table(df: pd.DataFrame, index: bool = False) -> str:
    """A Markdown table of ``df`` (floats to 4 decimals, NaN blank, ``|`` escaped); with
    ``index`` the (named) index is the first column. Shared by report, reproduce and evaluate's
    ``tables.md``."""
    d = df.reset_index() if index else df
    cols = [str(c) for c in d.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in d.itertuples(index=False):
        lines.append("| " + " | ".join(_fmt_cell(v).replace("|", "\\|") for v in row) + " |")
    return "\n".join(lines)


def html_table(df: pd.DataFrame, index: bool = False) -> str:
    """The HTML table of :func:`md_table`'s cells."""
    d = df.reset_index() if index else df
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in d.columns)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt_cell(v))}</td>" for v in row)
                   + "</tr>" for row in d.itertuples(index=False))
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
