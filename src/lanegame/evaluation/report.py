"""The report engine: :func:`write_report` lays a :class:`Report` out as ``report.md`` (figures in
``report/*.png`` beside it) and one self-contained ``report.html`` (the same figures embedded
as base64 PNG, one style sheet). The only Markdown/HTML writer of lanegame's reports: the run
report of ``lanegame evaluate`` and ``lanegame batch`` (:mod:`lanegame.evaluation.run_report`)
and the reproduction of the thesis's Chapter 4 (:mod:`lanegame.evaluation.reproduction`) build
their sections (:mod:`lanegame.evaluation.sections`) and hand them here.

How a section reads (answers first): its verdict (at most five lines), its words, its figures,
then its tables (a column blank in every row left out; a table wider than the page in parts,
each led by its key columns, :func:`lanegame.evaluation.tables.split_wide`; headers in words,
:func:`lanegame.evaluation.tables.header_words`), numbers formatted by kind
(:mod:`lanegame.fmt`: seconds ``66.3 s``, rates 4 decimals, shares as percentages, counts as
integers); a table of more than
:data:`FOLD_ROWS` rows is folded (``<details>``) so that it never pushes the next figure down.
"""

from __future__ import annotations

import base64
import html
import time
from pathlib import Path

import pandas as pd

from ..runio import atomic_write_bytes, atomic_write_text
from .sections import Report, Section, table_parts
from .tables import html_table, md_table, split_wide

__all__ = ["FOLD_ROWS", "Report", "Section", "write_report"]

#: Tables with more rows than this are folded under a summary line.
FOLD_ROWS = 20

CSS = """body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222;
line-height:1.35}
h1{margin-bottom:0.2em}.subtitle{color:#555;margin-top:0}
h2{border-bottom:1px solid #ccc;margin-top:1.6em}
.verdict{background:#f2f6fb;border-left:4px solid #3b6ea8;padding:0.5em 1em;margin:0.8em 0}
.verdict p{margin:0.25em 0}
table{border-collapse:collapse;margin:0.6em 0 1.2em;font-size:0.85em}
th,td{border:1px solid #bbb;padding:2px 6px;text-align:right}th{background:#eee}
td.t{text-align:left}td.t:first-child{white-space:nowrap}th{text-align:center}
figure{margin:0.6em 0}img{max-width:100%;display:block;margin:0.5em 0}
figcaption{font-style:italic;color:#444}
.beside{display:flex;gap:1.2em;align-items:flex-start}.beside img{max-width:60%}
.scroll{overflow-x:auto;max-width:100%}summary{cursor:pointer;margin:0.4em 0}"""


def _slug(s: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in s)


def _figure(item) -> tuple[str, bytes, str]:
    name, png, *caption = item
    return name, png, (caption[0] if caption else "")


def _img(name: str, png: bytes, caption: str = "") -> str:
    data = base64.b64encode(png).decode("ascii")
    img = f'<img alt="{html.escape(name)}" src="data:image/png;base64,{data}">'
    if not caption:
        return img
    return f"<figure>{img}<figcaption>{html.escape(caption)}</figcaption></figure>"


def _table_html(name: str, df: pd.DataFrame, fold: bool, kinds=None) -> str:
    inner = f'<div class="scroll">{html_table(df, kinds=kinds)}</div>'
    if not fold:
        return f"<p><em>{html.escape(name)}</em></p>{inner}"
    return (f"<details><summary><em>{html.escape(name)}</em> ({len(df)} rows)</summary>"
            f"{inner}</details>")


def _section(sec: Section, out_dir: Path) -> tuple[list[str], list[str]]:
    """The Markdown lines and HTML fragments of one section (its figures written to
    ``out_dir/report/``)."""
    md = [f"## {sec.title}", ""]
    body = [f"<h2>{html.escape(sec.title)}</h2>"]
    if sec.verdict:
        md += [f"> {x}  " for x in sec.verdict] + [""]
        body.append('<div class="verdict">' + "".join(
            f"<p>{html.escape(x)}</p>" for x in sec.verdict) + "</div>")
    if sec.bullets:
        md += [f"- {x}" for x in sec.text] + ([""] if sec.text else [])
        if sec.text:
            body.append("<ul>" + "".join(f"<li>{html.escape(x)}</li>" for x in sec.text)
                        + "</ul>")
    else:
        md += [*sec.text, ""] if sec.text else []
        body += [f"<p>{html.escape(x)}</p>" for x in sec.text]
    for item in sec.figures:
        name, png, caption = _figure(item)
        fname = f"report/{_slug(name)}.png"
        atomic_write_bytes(out_dir / fname, png)
        md += [f"![{name}]({fname})", ""] + ([f"*{caption}*", ""] if caption else [])
        body.append(_img(name, png, caption))
    for name, png, tname, df in sec.beside:
        fname = f"report/{_slug(name)}.png"
        atomic_write_bytes(out_dir / fname, png)
        md += [f"![{name}]({fname})", "", f"*{tname}*", "", md_table(df), ""]
        body.append(f'<div class="beside">{_img(name, png)}<div><p><em>'
                    f"{html.escape(tname)}</em></p>{html_table(df)}</div></div>")
    # short tables as they are, then the long ones and the details folded: below the figures
    items = [table_parts(t) for t in sec.tables]
    tables = [(n, df, k, False) for n, df, k in items if len(df) <= FOLD_ROWS]
    tables += [(n, df, k, True) for n, df, k in items if len(df) > FOLD_ROWS]
    tables += [(*table_parts(t), True) for t in sec.details]
    # a table wider than the page in parts, each led by its key columns: nothing hides
    wide = []
    for name, df, kinds, fold in tables:
        # a column blank in every row says nothing (the horizon rates of a run without a
        # calibrated grid)
        df = df.dropna(axis=1, how="all") if len(df) else df
        parts = split_wide(df, kinds)
        wide += [(name if len(parts) == 1 else f"{name}, {part.attrs['columns']}", part,
                  kinds, fold) for part in parts]
    for name, df, kinds, fold in wide:
        md += [f"*{name}*" + (f" ({len(df)} rows)" if fold else ""), "",
               md_table(df, kinds=kinds), ""]
        body.append(_table_html(name, df, fold, kinds))
    return md, body


def write_report(report: Report, out_dir: Path, footer: str = "from the run's files only",
                 by: str = "lanegame report") -> tuple[Path, Path]:
    """Write ``out_dir/report.md`` (+ ``out_dir/report/*.png``) and the self-contained
    ``out_dir/report.html``; nothing else in ``out_dir`` is touched. The last line says which
    command built it (``by``), when, and from what (``footer``). Returns both paths."""
    out_dir = Path(out_dir)
    md = [f"# {report.title}", ""] + ([report.subtitle, ""] if report.subtitle else [])
    body = [f"<h1>{html.escape(report.title)}</h1>"]
    if report.subtitle:
        body.append(f'<p class="subtitle">{html.escape(report.subtitle)}</p>')
    for sec in report.sections:
        m, b = _section(sec, out_dir)
        md += m
        body += b
    stamp = time.strftime("%Y-%m-%d %H:%M:%S")
    md += [f"Built by `{by}` on {stamp} {footer}.", ""]
    body.append(f"<p><small>Built by {html.escape(by)} on {stamp} {html.escape(footer)}."
                f"</small></p>")
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(report.title)}</title><style>{CSS}</style></head>"
            "<body>\n" + "\n".join(body) + "\n</body></html>\n")
    md_path, html_path = out_dir / "report.md", out_dir / "report.html"
    atomic_write_text(md_path, "\n".join(md))
    atomic_write_text(html_path, page)
    return md_path, html_path
