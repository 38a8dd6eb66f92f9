"""``benchmarks/results.py --smoke`` writes a results page whose every section carries the
provenance table (date, commit, machine, load, command) and the data table of its kind, and
the figure; the committed page and figure are the script's (every section is there, and no
page of the docs or the README quotes a measured time that the page does not hold)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import results  # noqa: E402

EXPECTED = {  # section title -> the header of its data table
    "reproduce": ["road", "composite reward per step", "best primitive", "its reward",
                  "optimal", "gap closed", "off-paved: composite / best primitive",
                  "collisions per step"],
    "agreement": ["suite, steps x drives", "simulator", "traffic", "rows", "equivalent",
                  "different", "of them collision rates", "inconclusive", "share inconclusive",
                  "median drives to decide"],
    "learning": ["learner", "seconds", "game value"],
    "simulator": ["quantity", "value"],
    "model": ["quantity", "value"],
    "env": ["environment", "steps/s"],
    "kernels": ["road", "layer", "operator", "numpy µs", "numba µs", "numba speed-up",
                "scipy.sparse µs (prebuilt)", "scipy.sparse µs (with build)"],
    "sumo": ["quantity", "value"],
    "sizes": ["lanes x D", "configurations", "states", "guard's estimate", "peak memory",
              "build", "learn", "learn (CPU)"],
}


def _tables(section: str) -> list[list[str]]:
    """The header rows of the Markdown tables in ``section``."""
    heads, lines = [], section.splitlines()
    for a, b in zip(lines, lines[1:], strict=False):
        if a.startswith("| ") and re.fullmatch(r"\|(---\|)+", b):
            heads.append([c.strip() for c in a.strip("|").split("|")])
    return heads


def _sections(text: str) -> dict[str, str]:
    titles = {s.title: s.name for s in results.SECTIONS}
    parts = re.split(r"^## (.*)$", text, flags=re.M)
    return {titles[parts[i]]: parts[i + 1] for i in range(1, len(parts), 2)
            if parts[i] in titles}


def check_page(text: str) -> None:
    sections = _sections(text)
    assert set(sections) == set(EXPECTED), sorted(sections)
    for name, body in sections.items():
        heads = _tables(body)
        assert heads[0] == list(results.META_COLUMNS), (name, heads[0])
        assert EXPECTED[name] in heads, (name, heads)


# the page's agreement section runs a batch on highway-env and SUMO beside the grid
@pytest.mark.highway
@pytest.mark.sumo
@pytest.mark.slow
def test_smoke_writes_every_table(tmp_path):
    out = tmp_path / "results.md"
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "results.py"), "--smoke",
                        "--out", str(out)], capture_output=True, text=True, timeout=900,
                       env=dict(os.environ, MPLBACKEND="Agg"), check=False)
    assert r.returncode == 0, r.stderr[-3000:]
    text = out.read_text(encoding="utf-8")
    check_page(text)
    assert "--smoke" in text
    png = tmp_path / "figures" / "drive.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(list((tmp_path / "results-data").glob("*.json"))) == len(EXPECTED)


def test_the_committed_page_is_the_scripts():
    page = ROOT / "docs" / "results.md"
    text = page.read_text(encoding="utf-8")
    check_page(text)
    assert "--smoke" not in text, "docs/results.md holds a smoke run"
    data = {p.stem: results.json.loads(p.read_text()) for p in results.DATA.glob("*.json")}
    assert text == results.render_page(data), "docs/results.md differs from its stored data"
    assert (ROOT / "docs" / "figures" / "drive.png").is_file()


# a measurement's units (a geometry's "1 s" step or a formula's "1.96 s" are no measurement)
MEASURED = re.compile(
    r"\b\d[\d,.]* ?(?:steps/s|decisions/s|MiB|GiB|min\b|ms\b)|\d+(?:\.\d+)?x faster")


def test_no_measured_time_outside_the_results_page():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    skip = {"results.md", "cli.md", "model.md", "traffic.md"}  # generated, or cited by section
    found = [f"{p.relative_to(ROOT)}: {m.group(0)}" for p in pages if p.name not in skip
             for m in MEASURED.finditer(p.read_text(encoding="utf-8"))]
    assert not found, "measured times typed into the docs:\n" + "\n".join(found)


def test_unknown_section_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        results.main(["--only", "nope"])
    assert e.value.code == 2


def test_the_collision_finding_is_said_only_when_a_run_has_one():
    """The agreement section says in words how much more the simulator collides where the
    grid's collision rate is different, and says nothing when no run has such a row."""
    quiet = {"runs": {"quick": {"collision_ratio": {}}}}
    assert results._collision_finding(quiet) == ""
    found = {"runs": {"quick": {"collision_ratio": {}},
                      "robustness": {"collision_ratio": {"highway idm": 234.4,
                                                         "sumo krauss": 27.6}}}}
    line = results._collision_finding(found)
    assert "234 times as often (highway idm)" in line
    assert "28 times as often (sumo krauss)" in line
    assert "finding" in line
