"""The tutorials' code blocks run: each ``docs/tutorials/*.md`` page's ``sh`` and ``python``
blocks are executed in order in one fresh directory, at the small budgets the page shows, and
every one must succeed (a ``python`` block's asserts check what the commands wrote). A block
preceded by a ``% not run`` comment line (a full-budget command) is skipped, and the test
checks that there are few of those. ``docs/demonstrations.md`` is run the same way."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIALS = ROOT / "docs" / "tutorials"
BLOCK = re.compile(r"(?:^(% not run[^\n]*)\n)?^```(sh|python)\n(.*?)^```", re.S | re.M)


def blocks(page: Path) -> list[tuple[str, str, bool]]:
    """``(language, code, run)`` of every sh/python block of ``page``, in order."""
    text = page.read_text(encoding="utf-8")
    return [(m.group(2), m.group(3), m.group(1) is None) for m in BLOCK.finditer(text)]


def _env(tmp: Path) -> dict[str, str]:
    # `lanegame` on PATH is this interpreter's lanegame, whatever the caller's PATH holds
    bin_dir = tmp / ".bin"
    bin_dir.mkdir()
    shim = bin_dir / "lanegame"
    shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m lanegame.cli "$@"\n')
    shim.chmod(0o755)
    src = str(ROOT / "src")
    path = os.pathsep.join([src, os.environ["PYTHONPATH"]]) if os.environ.get(
        "PYTHONPATH") else src
    # then this interpreter's scripts (SUMO's `sumo` of the eclipse-sumo package lives there)
    scripts = Path(sys.executable).parent
    return dict(os.environ,
                PATH=os.pathsep.join([str(bin_dir), str(scripts), os.environ.get("PATH", "")]),
                PYTHONPATH=path, MPLBACKEND="Agg", SDL_VIDEODRIVER="dummy")


def run_page(page: Path, cwd: Path) -> int:
    env = _env(cwd)
    work = cwd / "work"
    work.mkdir()
    ran = 0
    for k, (lang, code, run) in enumerate(blocks(page)):
        if not run:
            continue
        argv = (["bash", "-euo", "pipefail", "-c", code] if lang == "sh"
                else [sys.executable, "-c", code])
        r = subprocess.run(argv, cwd=work, env=env, capture_output=True, text=True,
                           timeout=900, check=False)
        assert r.returncode == 0, (f"{page.name}, block {k + 1} ({lang}) exited "
                                   f"{r.returncode}:\n{code}\n--- stderr:\n{r.stderr[-3000:]}")
        ran += 1
    return ran


def test_the_three_tutorials_exist_and_have_runnable_blocks():
    pages = {p.stem for p in TUTORIALS.glob("*.md")} - {"index"}
    assert pages == {"reproduce", "own-road", "own-sumo"}
    for p in TUTORIALS.glob("*.md"):
        if p.stem == "index":
            continue
        bl = blocks(p)
        assert sum(run for *_, run in bl) >= 3, f"{p.name}: fewer than three blocks that run"
        assert sum(not run for *_, run in bl) <= 1, f"{p.name}: more than one block skipped"


def test_block_reader_sees_skips_and_languages():
    text = "a\n% not run: long\n```sh\nx\n```\n```python\ny\n```\n```text\nz\n```\n"
    found = [(m.group(2), m.group(3), m.group(1) is None) for m in BLOCK.finditer(text)]
    assert found == [("sh", "x\n", False), ("python", "y\n", True)]


@pytest.mark.slow
def test_tutorial_reproduce(tmp_path):
    assert run_page(TUTORIALS / "reproduce.md", tmp_path) >= 3


@pytest.mark.slow
def test_tutorial_own_road(tmp_path):
    assert run_page(TUTORIALS / "own-road.md", tmp_path) >= 5


@pytest.mark.sumo
@pytest.mark.slow
def test_tutorial_own_sumo(tmp_path):
    assert run_page(TUTORIALS / "own-sumo.md", tmp_path) >= 6


def test_the_demonstrations_page_has_runnable_blocks():
    bl = blocks(ROOT / "docs" / "demonstrations.md")
    assert sum(run for *_, run in bl) >= 12
    assert [code.split()[0] for lang, code, run in bl if not run] == ["import"]  # imitation's


@pytest.mark.highway
@pytest.mark.sumo
@pytest.mark.slow
def test_demonstrations_page(tmp_path):
    """docs/demonstrations.md as written: the sets, the bit-for-bit mu_E, a key file that
    records two episodes, the replay, the FCD sets of the example scenario and of a basis
    road, and basis learning from them."""
    pytest.importorskip("minari")  # the demos extra; the simulators are the markers'
    assert run_page(ROOT / "docs" / "demonstrations.md", tmp_path) >= 12
