"""``docs/model.md`` keeps the section numbering the code cites, and every citation of it in
the README, the package and the tests points at a section (and item) that exists."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "docs" / "model.md"
CITING = ("README.md", "src", "tests", "benchmarks")
SUFFIXES = {".py", ".md", ".toml", ".csv", ".txt"}

# "docs/model.md section 4", "docs/model.md section 1.6", "docs/model.md section 6, item 4",
# "docs/model.md section 6, items 1-3"
CITATION = re.compile(
    r"docs/model\.md,? sections? (\d+)(?:\.(\d+))?(?:,? items? (\d+)(?:-(\d+))?)?")
LINK = re.compile(r"docs/model\.md#([A-Za-z0-9_-]+)")


def _headings() -> tuple[list[str], set[tuple[int, int]], list[str]]:
    """Main section numbers in order, (section, subsection) pairs and GitHub anchors."""
    main, sub, anchors = [], set(), []
    for line in MODEL.read_text(encoding="utf-8").splitlines():
        m = re.match(r"(#{2,3}) (.*)", line)
        if not m:
            continue
        title = m.group(2).strip()
        anchors.append(_slug(title))
        if m.group(1) == "##" and (n := re.match(r"(\d+)\. ", title)):
            main.append(n.group(1))
        elif m.group(1) == "###" and (n := re.match(r"(\d+)\.(\d+) ", title)):
            sub.add((int(n.group(1)), int(n.group(2))))
    return main, sub, anchors


def _slug(title: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", title.lower()).replace(" ", "-")


def _section_6_items() -> list[int]:
    text = MODEL.read_text(encoding="utf-8")
    body = text.split("\n## 6. ", 1)[1].split("\n## 7. ", 1)[0]
    return [int(m.group(1)) for m in re.finditer(r"^(\d+)\. \*\*", body, re.MULTILINE)]


def test_section_numbering_is_the_one_the_code_cites():
    main, sub, _ = _headings()
    assert main == [str(i) for i in range(1, 10)]
    text = MODEL.read_text(encoding="utf-8")
    assert re.search(r"^### 1\.\d+ The exact model$", text, re.MULTILINE)
    assert re.search(r"^### 4\.\d+ Region assignment and the optimum$", text, re.MULTILINE)
    # the departures from the appendix code are numbered 1-7, in the order the code cites them
    assert _section_6_items() == list(range(1, 8))
    assert (1, 1) in sub


def _citations():
    for name in CITING:
        top = ROOT / name
        for path in [top] if top.is_file() else sorted(top.rglob("*")):
            if path.is_file() and path.suffix in SUFFIXES and "egg-info" not in str(path):
                text = path.read_text(encoding="utf-8", errors="replace")
                for number, line in enumerate(text.splitlines(), start=1):
                    yield path.relative_to(ROOT), number, line


def test_citations_point_at_existing_sections():
    main, sub, anchors = _headings()
    items = _section_6_items()
    bad, seen = [], 0
    for rel, number, line in _citations():
        for m in CITATION.finditer(line):
            seen += 1
            sec, subsec, first, last = m.groups()
            ok = sec in main and (subsec is None or (int(sec), int(subsec)) in sub)
            if first is not None:
                wanted = range(int(first), int(last or first) + 1)
                ok = ok and sec == "6" and all(i in items for i in wanted)
            if not ok:
                bad.append(f"{rel}:{number}: {m.group(0)}")
        for m in LINK.finditer(line):
            seen += 1
            if m.group(1) not in anchors:
                bad.append(f"{rel}:{number}: #{m.group(1)} is no heading of docs/model.md")
    assert seen > 0, "no citation of docs/model.md found: the scan is looking in the wrong place"
    assert not bad, "citations of docs/model.md that point nowhere:\n" + "\n".join(bad)


def test_the_citation_pattern_reads_the_forms_in_use():
    m = CITATION.search("see docs/model.md section 6, items 1-3 for why")
    assert m is not None and m.groups() == ("6", None, "1", "3")
    m = CITATION.search("(docs/model.md section 1.6)")
    assert m is not None and m.groups() == ("1", "6", None, None)
    assert _slug("6. Departures from the thesis's appendix code") == (
        "6-departures-from-the-thesiss-appendix-code")
