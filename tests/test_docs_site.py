"""The docs site's structure, checked without Sphinx: every page under ``docs/`` is reachable
from ``docs/index.md`` through the toctrees, and every page a toctree names exists. (The build
itself, with warnings as errors, runs in ``.ci/run``.)"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
TOCTREE = re.compile(r"^```\{toctree\}\n(.*?)^```", re.S | re.M)


def _entries(page: Path) -> list[Path]:
    out = []
    for body in TOCTREE.findall(page.read_text(encoding="utf-8")):
        for line in body.splitlines():
            line = line.strip()
            if line and not line.startswith(":"):
                out.append((page.parent / f"{line}.md").resolve())
    return out


def test_every_page_is_reachable_from_the_index():
    seen, todo, missing = set(), [(DOCS / "index.md").resolve()], []
    while todo:
        page = todo.pop()
        if page in seen:
            continue
        seen.add(page)
        for child in _entries(page):
            if not child.exists():
                missing.append(f"{page.relative_to(DOCS)} -> {child.relative_to(DOCS)}")
            else:
                todo.append(child)
    assert not missing, "toctree entries without a page:\n" + "\n".join(missing)
    pages = {p.resolve() for p in DOCS.rglob("*.md") if "_build" not in p.parts}
    unreachable = sorted(str(p.relative_to(DOCS)) for p in pages - seen)
    assert not unreachable, f"pages no toctree reaches: {unreachable}"
    assert len(seen) >= 20


def test_the_pages_the_issue_asks_for_are_there():
    for name in ("getting-started", "roads", "pipeline", "backends", "environments", "batches",
                 "rundirs", "model", "traffic", "results", "architecture", "development",
                 "cli", "api/index", "tutorials/reproduce", "tutorials/own-road",
                 "tutorials/own-sumo"):
        assert (DOCS / f"{name}.md").is_file(), name
