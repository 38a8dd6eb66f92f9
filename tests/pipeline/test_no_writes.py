"""The pipeline computes and writes nothing; the evaluation layer writes its results and reads
them back (:mod:`lanegame.evaluation.runs`).

Two checks of "writes nothing": a scan of the pipeline's source for every call that writes a
file (an open for writing, pandas' and numpy's writers, savefig, mkdir, shutil's copies, the
package's own atomic writers, manifests and run directories, a ``.save``), and a run of
Phase 2 and the evaluation on a small road in an empty working directory that must stay empty.
Then the loaders' round trips: written, then read back, the tables and arrays are equal.
"""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import lanegame.pipeline
from lanegame.evaluation import runs
from lanegame.evaluation.basis_runs import load_basis
from lanegame.evaluation.runs import COMPOSITION_FILES
from lanegame.learning.composition import CompositionConfig
from lanegame.pipeline.compose import run_composition
from lanegame.pipeline.evaluate import EvaluateConfig, evaluate_roads
from lanegame.pipeline.results import EvaluationResult, RoadComposition
from lanegame.scenarios import load_road

PIPELINE = Path(lanegame.pipeline.__file__).resolve().parent


#: Method names that write whatever object they are called on.
WRITING_METHODS = frozenset({"write_text", "write_bytes", "to_csv", "to_parquet", "savefig",
                             "mkdir", "save", "touch"})
#: The package's writers (lanegame.runio), called bare or as an attribute of their module.
WRITING_FUNCTIONS = frozenset({"atomic_write_text", "atomic_write_bytes", "write_manifest",
                               "run_directory", "prepare_output_dir"})
#: Writers of the standard library and numpy, as attributes of their module (``np.save`` and
#: a policy's ``.save`` are both caught: ``save`` is a writing method)
MODULES_THAT_WRITE = {"np": {"save", "savez", "savez_compressed"},
                      "shutil": {"copy", "copy2", "copyfile", "copytree", "move", "rmtree"},
                      "os": {"makedirs", "mkdir", "rename", "replace", "remove", "unlink"}}


def _open_mode(call: ast.Call) -> str:
    mode = call.args[1] if len(call.args) > 1 else next(
        (k.value for k in call.keywords if k.arg == "mode"), None)
    if mode is None:
        return "r"
    return mode.value if isinstance(mode, ast.Constant) and isinstance(mode.value, str) else "?"


def writing_calls(source: str) -> list[str]:
    """``line: call`` for every call in ``source`` that writes a file (module docstring)."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
        owner = f.value.id if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) \
            else None
        writes = False
        if name == "open":
            mode = _open_mode(node)
            writes = mode == "?" or any(c in mode for c in "wax+")
        elif isinstance(f, ast.Attribute) and owner in MODULES_THAT_WRITE:
            writes = name in MODULES_THAT_WRITE[owner]
        elif isinstance(f, ast.Attribute):
            writes = name in WRITING_METHODS or name in WRITING_FUNCTIONS
        else:
            writes = name in WRITING_FUNCTIONS
        if writes:
            found.append(f"{node.lineno}: {ast.unparse(node)[:70]}")
    return found


def test_the_scan_finds_every_kind_of_write():
    # the scan itself: each writer it must catch, and reads and string methods it must not
    src = "\n".join([
        "open(p, 'w')", "open(p, mode='ab')", "open(p, m)", "p.write_text(s)",
        "p.write_bytes(b)", "df.to_csv(p)", "df.to_parquet(p)", "np.save(p, a)",
        "np.savez_compressed(p, a=a)", "fig.savefig(p)", "p.mkdir()", "shutil.copyfile(a, b)",
        "shutil.copytree(a, b)", "shutil.move(a, b)", "atomic_write_text(p, s)",
        "write_manifest(p, 'c', {}, 0, 0.0)", "run_directory(p, 'c')",
        "prepare_output_dir(p)", "policy.save(p)", "os.makedirs(p)"])
    assert len(writing_calls(src)) == len(src.splitlines())
    assert writing_calls("open(p)\nopen(p, 'rb')\ns.replace('a', 'b')\nnp.load(p)\n"
                         "pd.read_csv(p)\nPolicy.load(p)\nx.copy()\n") == []


@pytest.mark.parametrize("path", sorted(p.name for p in PIPELINE.glob("*.py")))
def test_pipeline_module_writes_nothing(path):
    # the drive-speed cache of the budget included: lanegame.evaluation.speed keeps it
    assert writing_calls((PIPELINE / path).read_text()) == [], path


def _imports_evaluation(path: Path) -> list[str]:
    """The lanegame.evaluation modules ``path`` imports, lazy imports included."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            mod = ("." * node.level) + (node.module or "")
            sep = "" if mod.endswith(".") else "."  # `from .. import evaluation` too
            names = [mod + sep + a.name for a in node.names]
            out += [m for m in [mod, *names]
                    if m.startswith(("..evaluation", "lanegame.evaluation"))][:1]
        elif isinstance(node, ast.Import):
            out += [a.name for a in node.names if a.name.startswith("lanegame.evaluation")]
    return out


@pytest.mark.parametrize("path", sorted(p.name for p in PIPELINE.glob("*.py")))
def test_pipeline_module_imports_no_evaluation(path):
    # the evaluation layer writes the pipeline's results: it sits above, never below
    assert _imports_evaluation(PIPELINE / path) == [], path


TINY = CompositionConfig(iterations=4, refresh_every=2)


@pytest.fixture(scope="module")
def computed(basis_dir, tmp_path_factory):
    """Phase 2 and the evaluation on road1 in an empty working directory: (composition,
    evaluation, the directory's files afterwards, the basis's files before and after)."""
    import os

    cwd = tmp_path_factory.mktemp("cwd")
    before = {p: p.stat().st_mtime_ns for p in Path(basis_dir).rglob("*")}
    old = os.getcwd()
    os.chdir(cwd)
    try:
        road = load_road("road1")
        basis = load_basis(basis_dir)
        rc = run_composition(road, basis, TINY, progress=False)
        cfg = EvaluateConfig(steps=30, replicates=2, composition=TINY)
        ev = evaluate_roads([road], basis, cfg, progress=False)
    finally:
        os.chdir(old)
    after = {p: p.stat().st_mtime_ns for p in Path(basis_dir).rglob("*")}
    return rc, ev, sorted(cwd.rglob("*")), before, after


def test_compose_and_evaluate_write_nothing(computed):
    rc, ev, files, before, after = computed
    assert files == []
    assert before == after  # the basis is read, not touched
    assert isinstance(rc, RoadComposition) and isinstance(ev, EvaluationResult)
    # the result holds what lanegame compose writes: every composite, the tables, the gate
    assert list(rc.composites) == [n for n in COMPOSITION_FILES if n != "composite-assigned-rows"]
    R, L = rc.road.n_regions, rc.road.lanes
    assert rc.usage.shape == (R, L) and rc.collisions.shape == (R,)
    np.testing.assert_allclose(rc.usage.sum(axis=1), 1.0)
    np.testing.assert_allclose(rc.final_weights.sum(axis=1), 1.0)
    assert len(rc.weights) == (TINY.iterations + 1) * R * len(rc.names)
    assert len(rc.worst_case) == len(rc.composites) + len(rc.names)
    assert set(ev.metrics.road) == {"road1"} and len(ev.replicates) == 2 * len(ev.metrics)
    assert list(ev.gaps.policy) == list(ev.metrics.policy)
    # the equal-weights optimum is the ceiling of every policy's equal-weights reward, the
    # collision-aware oracle's included
    assert ev.exact["road1"]["ceiling"] >= max(ev.exact["road1"].values()) - 1e-12


def test_a_handed_in_composition_is_driven_as_composed(basis_dir, computed):
    # the evaluation of the composition handed in equals the one that composed its own
    rc, ev, *_ = computed
    again = evaluate_roads([rc.road], load_basis(basis_dir), ev.config,
                           given={"road1": ev.compositions["road1"]}, progress=False)
    assert again.reused == ("road1",)
    pd.testing.assert_frame_equal(again.metrics, ev.metrics)
    pd.testing.assert_frame_equal(again.replicates, ev.replicates)


def _same_composition(a: RoadComposition, b: RoadComposition) -> None:
    for name in ("weights", "game_values", "games", "assignment", "gate", "nature",
                 "worst_case"):
        if getattr(a, name) is None:  # the nature table is optional
            assert getattr(b, name) is None, name
            continue
        pd.testing.assert_frame_equal(getattr(a, name).reset_index(drop=True),
                                      getattr(b, name).reset_index(drop=True),
                                      check_dtype=False, obj=name)
    assert list(a.composites) == list(b.composites)
    for name in a.composites:
        np.testing.assert_array_equal(a.composites[name].table, b.composites[name].table)
        assert a.composites[name].name == b.composites[name].name
    assert a.gate_arrays.keys() == b.gate_arrays.keys()
    for k in a.gate_arrays:
        np.testing.assert_array_equal(a.gate_arrays[k], b.gate_arrays[k])
    np.testing.assert_array_equal(a.final_weights.round(12), b.final_weights.round(12))
    assert (a.names, a.basis_hash, a.config) == (b.names, b.basis_hash, b.config)
    assert a.search == b.search


def test_composition_round_trip(computed, tmp_path):
    rc = computed[0]
    runs.write_composition(rc, tmp_path / "c")
    assert {p.name for p in (tmp_path / "c").iterdir()} == {
        "weights.csv", "game_values.csv", "games.csv", "nature.csv", "worst_case.csv",
        "assignment.csv", "gate.csv", "gate.npz", "figure.png", "manifest.json",
        *(COMPOSITION_FILES[n] for n in rc.composites)}
    back = runs.load_composition(tmp_path / "c")
    assert back.result is None and back.road == rc.road
    _same_composition(rc, back)


def test_evaluation_round_trip_and_reuse(basis_dir, computed, tmp_path):
    ev = computed[1]
    runs.write_evaluation(ev, tmp_path / "e")
    back = runs.load_evaluation(tmp_path / "e")
    assert back.config == ev.config and back.roads == ev.roads
    for name in ("metrics", "replicates", "gaps", "search"):
        pd.testing.assert_frame_equal(getattr(back, name), getattr(ev, name), check_dtype=False,
                                      obj=name)
    assert back.exact.keys() == ev.exact.keys()
    assert back.exact["road1"] == pytest.approx(ev.exact["road1"], rel=0, abs=1e-15)
    for n, pol in ev.composites["road1"].items():
        np.testing.assert_array_equal(back.composites["road1"][n].table, pol.table)
    _same_composition(ev.compositions["road1"], back.compositions["road1"])
    # the reuse: the composition in the directory, from the same basis and settings
    road = load_road("road1")
    basis = load_basis(basis_dir)
    again = runs.reusable_composition(tmp_path / "e", road, basis, ev.config)
    assert again is not None
    for n, pol in ev.composites["road1"].items():
        np.testing.assert_array_equal(again.composites[n].table, pol.table)
    other = dataclasses.replace(ev.config, composition=dataclasses.replace(TINY, iterations=5))
    assert runs.reusable_composition(tmp_path / "e", road, basis, other) is None
    # nor from other primitives (the digest of the basis's tables differs)
    assert runs.reusable_composition(tmp_path / "e", road, basis.subset(
        list(reversed(basis.names))), ev.config) is None


def test_reproduction_writes_nothing_then_round_trips(basis_dir, tmp_path, monkeypatch):
    from lanegame.evaluation.reproduction import load_reproduction_data, reproduction_report
    from lanegame.pipeline.reproduce import quick_config, reproduce

    cfg = dataclasses.replace(quick_config(), experiments=("road1-R7R8", "road1"),
                              roads=("road1",))
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    res = reproduce(cfg, load_basis(basis_dir), workers=1)
    assert list(cwd.rglob("*")) == []
    # the experiment on the full basis is the composition its road's evaluation drove
    assert res.evaluation.compositions["road1"] is res.compositions["road1"]
    assert list(res.compositions) == ["road1-R7R8", "road1"]
    assert res.compositions["road1-R7R8"].names == ("R7", "R8")
    report = runs.write_reproduction(res, tmp_path / "out")
    assert (tmp_path / "out" / "report.md").is_file()
    back = runs.load_reproduction(tmp_path / "out")
    assert back.config == res.config and back.basis_hash == res.basis_hash
    assert [e.id for e in back.experiments] == [e.id for e in res.experiments]
    for k, rc in res.compositions.items():
        _same_composition(rc, back.compositions[k])
    for name in ("metrics", "replicates", "gaps", "search"):
        pd.testing.assert_frame_equal(getattr(back.evaluation, name),
                                      getattr(res.evaluation, name), check_dtype=False,
                                      obj=name)
    # the report built from the result in memory is the one `lanegame report` builds from
    # the files: the same sections, sentences and tables (but the timings, which gain the
    # report's own time and the total once the report is written)
    again = reproduction_report(load_reproduction_data(tmp_path / "out"))
    assert [s.title for s in again.sections] == [s.title for s in report.sections]
    for a, b in zip(report.sections, again.sections, strict=True):
        if a.title == "Timings":
            continue
        assert (a.verdict, a.text) == (b.verdict, b.text), a.title
        assert [n for n, *_ in a.tables] == [n for n, *_ in b.tables], a.title
        for (name, ta, *_), (_, tb, *_) in zip(a.tables, b.tables, strict=True):
            pd.testing.assert_frame_equal(ta.reset_index(drop=True), tb.reset_index(drop=True),
                                          check_dtype=False, obj=f"{a.title}: {name}")


def test_writing_as_results_arrive_writes_the_same_run(basis_dir, tmp_path):
    """``lanegame reproduce`` writes each composition as it arrives (a ReproductionWriter as
    reproduce's on_composition) and the rest after: the same files, with the same contents, as
    writing the whole result after the compute."""
    from lanegame.pipeline.reproduce import quick_config, reproduce

    cfg = dataclasses.replace(quick_config(), experiments=("road1-R7R8", "road1"),
                              roads=("road1", "road6"))
    seen = []
    writer = runs.ReproductionWriter(tmp_path / "live")

    def arrived(exp_id, road, rc):
        seen.append((exp_id, road))
        writer(exp_id, road, rc)

    res = reproduce(cfg, load_basis(basis_dir), workers=1, on_composition=arrived)
    # every composition once: the experiments, and road6's (no experiment covers it)
    assert sorted(seen, key=str) == sorted([("road1-R7R8", None), ("road1", "road1"),
                                            (None, "road6")], key=str)
    assert (tmp_path / "live" / "experiments" / "road1" / "figure.png").is_file()
    runs.write_reproduction(res, tmp_path / "live", written=writer)
    runs.write_reproduction(res, tmp_path / "after")
    files = sorted(p.relative_to(tmp_path / "after") for p in (tmp_path / "after").rglob("*")
                   if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "live")
                           for p in (tmp_path / "live").rglob("*") if p.is_file())
    for f in files:
        a, b = tmp_path / "after" / f, tmp_path / "live" / f
        if f.suffix in (".png", ".npz"):
            assert a.read_bytes() == b.read_bytes(), f
