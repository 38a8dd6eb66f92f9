"""The repository stands alone: a user has only its files, so the README, ``docs/``, the
package and the tests cite the thesis and ``docs/model.md`` by section, never a document
outside the repository or the number of a work item.

Checked: every text file under ``README.md``, ``docs/``, ``src/`` and ``tests/`` (this file
excepted, since it has to spell the patterns). A hit names the file, the line and the text.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("README.md", "docs", "src", "tests")
TEXT_SUFFIXES = {".py", ".md", ".toml", ".csv", ".txt", ".cfg", ".ini", ".json", ".xml",
                 ".html", ".yaml", ".yml", ".rst", ".sh"}
# generated or cached files that are not part of the sources
SKIPPED_PARTS = {"__pycache__", ".pytest_cache", ".mypy_cache", ".ruff_cache", ".hypothesis"}

FORBIDDEN = {
    "a design file outside the repository": re.compile(r"\b(?:MODEL|DESIGN)\.md\b"),
    "a path outside the repository": re.compile(r"\.\./shared\b"),
    # "issue 3", "issues 2/3/5", "issue #12", "work item 4": numbers of a tracker a user has
    # not got
    "a work-item number": re.compile(r"\b(?:issues?|work[- ]items?)\s*#?\d+", re.IGNORECASE),
    # "erratum 6", "errata 1-3": an outside list's numbering; cite docs/model.md section 6,
    # item N instead
    "an outside erratum number": re.compile(r"\berrat(?:um|a)\s+\d", re.IGNORECASE),
}


def _files():
    me = Path(__file__).resolve()
    for name in SCANNED:
        top = ROOT / name
        paths = [top] if top.is_file() else sorted(top.rglob("*"))
        for path in paths:
            rel = path.relative_to(ROOT)
            if (not path.is_file() or path.resolve() == me
                    or path.suffix.lower() not in TEXT_SUFFIXES
                    or SKIPPED_PARTS.intersection(rel.parts)
                    or any(part.endswith(".egg-info") for part in rel.parts)):
                continue
            yield path, rel


def find_hits() -> list[str]:
    """``path:line: [what] text`` for every forbidden reference."""
    hits = []
    for path, rel in _files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for number, line in enumerate(text.splitlines(), start=1):
            what = [w for w, pattern in FORBIDDEN.items() if pattern.search(line)]
            if what:
                hits.append(f"{rel}:{number}: [{'; '.join(what)}] {line.strip()}")
    return hits


def test_patterns_catch_what_they_are_meant_to():
    # the scan is only as good as its patterns: each must fire on a typical citation and stay
    # quiet on the citations the repository is meant to use
    meant = ["see MODEL.md section 4", "DESIGN.md", "../shared/MODEL.md", "(issue 3)",
             "issues 2/3/5", "Issue #12", "work item 7", "erratum 6", "MODEL.md errata 1-3"]
    fine = ["docs/model.md section 6, item 4", "thesis Algorithm 3", "Errata followed",
            "the issue is silent", "tissue 3", "model.md"]
    for text in meant:
        assert any(p.search(text) for p in FORBIDDEN.values()), text
    for text in fine:
        assert not any(p.search(text) for p in FORBIDDEN.values()), text


def test_scan_covers_the_repository():
    # an empty scan (a moved folder, a wrong root) would pass without checking anything
    scanned = {rel.as_posix() for _, rel in _files()}
    assert "README.md" in scanned
    assert "docs/model.md" in scanned
    assert "src/lanegame/grid/model.py" in scanned
    assert any(s.startswith("tests/") for s in scanned)


def test_no_reference_outside_the_repository():
    hits = find_hits()
    assert not hits, ("cite the thesis or docs/model.md by section instead of:\n"
                      + "\n".join(hits))
