"""Every benchmark script runs: ``benchmarks/bench_*.py --smoke`` (a tiny budget, seconds) in
a subprocess must exit 0 and print exactly one JSON object on stdout.

Benchmarks are never asserted on speed (their figures are for people); this only keeps the
scripts from rotting as the library changes under them. New ``bench_*.py`` files are picked up
by the discovery below and must accept ``--smoke`` too.

The scripts that ``benchmarks/results.py --smoke`` already runs with ``--smoke`` (its sections,
``tests/test_docs_results.py``) are not run a second time here: :data:`IN_RESULTS` names them,
and a test checks that the results page still runs each of them so.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(BENCHMARKS.glob("bench_*.py"))

# which simulator (or how long) a benchmark needs, read from its name
_MARKS = {"highway": (pytest.mark.highway,), "sumo": (pytest.mark.sumo,),
          "reproduce": (pytest.mark.slow,),
          # bench_env times TerrainHighway-v0 beside the grid environments
          "bench_env": (pytest.mark.highway,),
          # bench_traffic drives every traffic mode on both simulators
          "bench_traffic": (pytest.mark.highway, pytest.mark.sumo)}


def _marks(stem: str) -> list:
    return [m for key, marks in _MARKS.items() if key in stem for m in marks]


# run with a plain --smoke by a section of benchmarks/results.py (see the module docstring)
IN_RESULTS = {"bench_simulator", "bench_model", "bench_env", "bench_sizes", "bench_kernels",
              "bench_sumo"}


def _params():
    for script in SCRIPTS:
        if script.stem in IN_RESULTS:
            continue
        yield pytest.param(script, id=script.stem, marks=_marks(script.stem))


def test_benchmarks_are_discovered():
    # the discovery must see the scripts it is meant to smoke-run (a moved folder or a renamed
    # convention would otherwise pass silently with nothing run)
    names = {s.stem for s in SCRIPTS}
    assert {"bench_simulator", "bench_model", "bench_learning", "bench_reproduce",
            "bench_batch", "bench_highway", "bench_sumo", "bench_env",
            "bench_traffic"} <= names


def test_a_benchmark_that_names_a_simulator_backend_carries_its_marker():
    # a script that drives highway-env or SUMO (a backend named as a string) needs the
    # simulator: without the marker the grid tier (-m "not highway and not sumo") would run it
    # on an install without that simulator
    for script in SCRIPTS:
        text = script.read_text(encoding="utf-8")
        names = {m.name for m in _marks(script.stem)}
        for backend in ("highway", "sumo"):
            if f'"{backend}"' in text:
                assert backend in names, f"{script.name} drives {backend} but has no marker"


def test_the_results_page_smoke_runs_the_scripts_left_out_here():
    # each left-out script is a results.py section `_bench("<script>.py", [...])` with no
    # smoke arguments of its own, so `results.py --smoke` runs it with a plain --smoke
    text = (BENCHMARKS / "results.py").read_text(encoding="utf-8")
    plain = set(re.findall(r'_bench\("(bench_\w+)\.py", \[[^\]]*\]\)', text))
    assert plain >= IN_RESULTS, sorted(IN_RESULTS - plain)


@pytest.mark.parametrize("script", list(_params()))
def test_benchmark_smoke(script, tmp_path):
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, str(script), "--smoke"], capture_output=True, text=True,
                       cwd=tmp_path, env=env, timeout=600, check=False)
    assert r.returncode == 0, f"{script.name} --smoke exited {r.returncode}:\n{r.stderr[-3000:]}"
    try:
        result = json.loads(r.stdout)
    except json.JSONDecodeError as e:
        pytest.fail(f"{script.name} --smoke did not print one JSON object ({e}):\n"
                    f"{r.stdout[:2000]}")
    assert isinstance(result, dict), f"{script.name} printed {type(result).__name__}, not an object"
    assert result, f"{script.name} printed an empty object"
