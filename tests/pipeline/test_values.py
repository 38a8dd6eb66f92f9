"""Values in, values out: Phase 2 takes a :class:`~lanegame.pipeline.values.Basis` and a
:class:`~lanegame.pipeline.values.Calibration` and reads no file; the evaluation layer reads a
run directory into them (:func:`lanegame.evaluation.basis_runs.load_basis`, ``load_calibration``)
and a basis learned in memory is the same value as the one read back from its run directory.

The spy of "reads no file" records every path opened through ``open`` (builtin and ``io``,
which ``pathlib``, numpy's ``load`` and pandas' readers go through), ``os.open`` and pandas'
Parquet reader, and refuses any outside the package's own built-in roads and suites and the
Python installation's libraries (a font, a compiled module).
"""

from __future__ import annotations

import builtins
import dataclasses
import io
import json
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import lanegame
from lanegame import cli
from lanegame.errors import SettingError, UserError
from lanegame.evaluation import basis_runs
from lanegame.evaluation.basis_runs import basis_of, load_basis, load_calibration, write_basis
from lanegame.evaluation.files import write_policy
from lanegame.grid.space import Policy
from lanegame.learning.composition import CompositionConfig
from lanegame.pipeline.basis import BasisConfig, basis_roads, run_basis
from lanegame.pipeline.compose import run_composition
from lanegame.pipeline.evaluate import EvaluateConfig, evaluate_roads
from lanegame.pipeline.values import Basis, Calibration
from lanegame.scenarios import load_road

TINY = CompositionConfig(iterations=4, refresh_every=2)
PACKAGE = Path(lanegame.__file__).resolve().parent
LIBRARIES = {Path(p).resolve() for p in (sys.prefix, sys.base_prefix, sys.exec_prefix)}


def _allowed(path: str) -> bool:
    """The package's built-in roads and suites, its own source and compiled kernels' cache
    (numba checks a kernel's source against its cache), the Python installation's own files
    and the machine's state in ``/proc`` (the BLAS thread limiter and numba read it): what a
    computation may open that no user named."""
    if path.startswith("/proc/"):
        return True
    p = Path(path).resolve()
    if p.is_relative_to(PACKAGE / "scenarios") or "__pycache__" in p.parts or (
            p.is_relative_to(PACKAGE) and p.suffix == ".py"):
        return True
    return any(p.is_relative_to(lib) for lib in LIBRARIES)


@pytest.fixture
def spy(monkeypatch):
    """The list of paths opened while the fixture is active (module docstring)."""
    opened: list[str] = []
    real_open, real_os_open, real_parquet = builtins.open, os.open, pd.read_parquet

    def _open(file, *a, **k):
        if isinstance(file, (str, bytes, os.PathLike)):
            opened.append(os.fsdecode(file))
        return real_open(file, *a, **k)

    def _os_open(path, *a, **k):
        opened.append(os.fsdecode(path))
        return real_os_open(path, *a, **k)

    def _parquet(path, *a, **k):
        opened.append(str(path))
        return real_parquet(path, *a, **k)

    monkeypatch.setattr(builtins, "open", _open)
    monkeypatch.setattr(io, "open", _open)
    monkeypatch.setattr(os, "open", _os_open)
    monkeypatch.setattr(pd, "read_parquet", _parquet)
    return opened


def test_the_spy_sees_what_the_loaders_read(basis_dir, tmp_path, spy):
    # the spy itself: the evaluation layer's loaders open the basis files and a calibration
    load_basis(basis_dir)
    cal = tmp_path / "calibration.json"
    cal.write_text(json.dumps({"spawn_probability": 0.2, "lane_weights": [1, 1, 1, 1, 1]}))
    load_calibration(cal)
    pd.read_csv(io.StringIO("a\n1\n"))
    seen = {Path(p).resolve() for p in spy}
    assert {(Path(basis_dir) / "policies" / f"R{i}.npz").resolve() for i in range(1, 9)} <= seen
    assert cal.resolve() in seen
    assert not all(_allowed(p) for p in spy)
    assert _allowed(str(PACKAGE / "scenarios" / "roads" / "x.toml")) and not _allowed("/tmp/x")


def test_compose_evaluate_and_reproduce_open_no_file(basis_dir, tmp_path, monkeypatch, spy):
    """The pipeline reads no run directory, calibration or cache: only the values it is
    handed (the one file it reads itself, a demonstration set the user names, is Phase 1's)."""
    from lanegame.pipeline.reproduce import _preload, quick_config, reproduce

    _preload()  # the libraries' own files (matplotlib's settings) are read on import
    basis = load_basis(basis_dir)
    calibration = Calibration(0.25, (1.0, 2.0, 1.0, 1.0, 1.0), "idm", str(tmp_path / "c.json"))
    road = load_road("road1")
    cfg = EvaluateConfig(steps=30, replicates=2, composition=TINY)
    rcfg = dataclasses.replace(quick_config(), experiments=("road1-R7R8",), roads=("road1",))
    monkeypatch.chdir(tmp_path)
    spy.clear()  # from here on, the pipeline alone
    rc = run_composition(road, basis, TINY, progress=False)
    ev = evaluate_roads([road], basis, cfg, calibration, progress=False)
    res = reproduce(rcfg, basis, workers=1)
    opened = list(spy)
    assert [p for p in opened if not _allowed(p)] == []
    assert rc.basis_hash == basis.digest == ev.basis_hash == res.basis_hash
    # the calibration was driven: its traffic label, its source recorded with the settings
    assert set(ev.metrics.traffic) == {"idm"} and ev.config.calibrated == calibration.source
    assert ev.metrics.horizon_reward_per_step.notna().all()
    assert list(tmp_path.iterdir()) == []


def _count_basis_reads(monkeypatch, basis_dir) -> list[str]:
    """Every read of one of ``basis_dir``'s policy files through :meth:`Policy.load`."""
    reads: list[str] = []
    real = Policy.load.__func__

    def load(cls, path):
        if Path(path).resolve().is_relative_to(Path(basis_dir).resolve()):
            reads.append(Path(path).name)
        return real(cls, path)

    monkeypatch.setattr(Policy, "load", classmethod(load))
    return reads


def test_one_evaluate_over_n_roads_parses_the_basis_once(basis_dir, tmp_path, monkeypatch,
                                                         capsys):
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.evaluate",))
    reads = _count_basis_reads(monkeypatch, basis_dir)
    loads = []
    real_load = basis_runs.load_basis
    monkeypatch.setattr("lanegame.cli.evaluate.load_basis",
                        lambda *a, **k: (loads.append(a), real_load(*a, **k))[1])
    code = cli.main(["evaluate", "--basis", str(basis_dir), "--roads", "road1", "road6",
                     "--steps", "20", "--replicates", "2", "--iterations", "2",
                     "--refresh-every", "1", "--no-nature-table", "--out", str(tmp_path / "e")])
    capsys.readouterr()
    assert code == 0
    assert len(loads) == 1  # one parse of the basis for 2 roads (it was 2 + 3 per road)
    assert sorted(reads) == sorted(f"R{i}.npz" for i in range(1, 9))  # each file read once


@pytest.fixture(scope="module")
def learned():
    """A small basis learned in memory (Phase 1 on R7 and R8)."""
    roads = basis_roads(["R7", "R8"])
    return run_basis(roads, BasisConfig(iterations=2, demos=4, demo_steps=40, figures=False),
                     progress=False)


def test_a_saved_and_reloaded_basis_gives_identical_results(learned, tmp_path):
    """The basis handed on in memory (as ``lanegame reproduce`` hands Phase 1 to Phase 2)
    and the one read back from its run directory are the same value, to the bit, and give
    the same composition and evaluation numbers."""
    write_basis(learned, tmp_path / "b")
    mem, disk = basis_of(learned, tmp_path / "b"), load_basis(tmp_path / "b")
    assert mem.names == disk.names == ("R7", "R8")
    assert mem.digest == disk.digest
    for a, b in zip(mem.policies, disk.policies, strict=True):
        assert a.name == b.name
        np.testing.assert_array_equal(a.table, b.table)
    road = load_road("road1")
    cfg = EvaluateConfig(steps=40, replicates=2, composition=TINY, front=False)
    ra, rb = (evaluate_roads([road], basis, cfg, progress=False) for basis in (mem, disk))
    for name in ("metrics", "replicates", "gaps"):
        pd.testing.assert_frame_equal(getattr(ra, name), getattr(rb, name), check_exact=True,
                                      obj=name)
    pd.testing.assert_frame_equal(ra.search.drop(columns="seconds"),  # timing aside
                                  rb.search.drop(columns="seconds"), check_exact=True)
    ca, cb = ra.compositions["road1"], rb.compositions["road1"]
    for name in ("weights", "game_values", "games", "assignment", "gate", "nature"):
        pd.testing.assert_frame_equal(getattr(ca, name), getattr(cb, name), check_exact=True,
                                      obj=name)
    for n in ca.composites:
        np.testing.assert_array_equal(ca.composites[n].table, cb.composites[n].table)
    assert ca.basis_hash == cb.basis_hash == mem.digest


def test_a_policy_rebuilt_or_read_back_is_the_same_to_the_bit(tmp_path):
    rng = np.random.default_rng(3)
    raw = rng.dirichlet(np.ones(3), size=(7, 3, 4)) * (1 + 1e-10)  # rows a little off 1
    p = Policy(raw, "p", {"k": 1})
    assert not np.array_equal(p.table, raw)  # normalised when made
    assert raw.flags.writeable  # the caller's array is left alone
    write_policy(p, tmp_path / "p.npz")
    back = Policy.load(tmp_path / "p.npz")
    np.testing.assert_array_equal(back.table, p.table)
    again = dataclasses.replace(p, name="q", normalise=False)
    np.testing.assert_array_equal(again.table, p.table)
    np.testing.assert_allclose(Policy(p.table).table.sum(axis=-1), 1.0, atol=1e-15)
    # a table a little off is normalised even so; one that is not a policy's is refused
    np.testing.assert_array_equal(Policy(raw, normalise=False).table, p.table)
    with pytest.raises(ValueError):
        Policy(raw * 1.5, normalise=False)


def test_basis_value_subset_and_digest(basis_dir):
    basis = load_basis(basis_dir)
    assert basis.names == tuple(f"R{i}" for i in range(1, 9)) and len(basis) == 8
    assert [p.name for p in basis.policies] == list(basis.names)
    sub = basis.subset(["R8", "R1"])
    assert sub.names == ("R8", "R1") and sub.digest != basis.digest
    assert sub.digest == load_basis(basis_dir, ["R8", "R1"]).digest
    assert basis.subset(None) is basis and load_basis(basis_dir).digest == basis.digest
    # the digest is of the tables: a changed probability changes it
    t = basis.policies[0].table.copy()
    t[0, 0, 0] = (0.5, 0.25, 0.25)
    other = Basis(basis.names, (Policy(t, "R1"), *basis.policies[1:]))
    assert other.digest != basis.digest
    with pytest.raises(SettingError, match="R9"):
        basis.subset(["R9"])
    with pytest.raises(dataclasses.FrozenInstanceError):
        basis.digest = "x"  # type: ignore[misc]


def test_calibration_value_of_a_result_and_of_its_file(tmp_path):
    from lanegame.evaluation.basis_runs import write_calibration
    from lanegame.pipeline.calibrate import (
        CalibrateConfig,
        CalibrationResult,
        calibrated_road,
        estimate,
    )

    est = estimate(np.array([1, 0, 1, 1]), np.array([0, 1, 1]), 2)
    res = CalibrationResult.from_dict(
        {"backend": "sumo", "road": "x", "roads": ["x"], **est, "episodes": 1,
         "observed_steps": 4, "seed": 0, "traffic": "krauss", "method": "m",
         "configured": {"spawn_probability": 0.1, "lane_weights": [0.5, 0.5]}},
        CalibrateConfig("sumo", ("x",)))
    path = write_calibration(res, tmp_path / "calibration.json", 0.0)
    back = load_calibration(path)
    assert back == res.calibration(str(path))
    assert (back.spawn_probability, back.lane_weights, back.traffic) == (0.75, (1 / 3, 2 / 3),
                                                                         "krauss")
    with pytest.raises(UserError, match="2 weights for road road1 with 5 lanes"):
        calibrated_road(load_road("road1"), back)


def _pipeline_imports() -> dict[str, set[str]]:
    """pipeline module -> the pipeline modules it imports, type-only and lazy imports
    included (every ``from .x import`` and ``from lanegame.pipeline.x import`` anywhere)."""
    import ast

    root = PACKAGE / "pipeline"
    names = {p.stem for p in root.glob("*.py")}
    graph = {}
    for p in root.glob("*.py"):
        deps = set()
        for n in ast.walk(ast.parse(p.read_text())):
            if isinstance(n, ast.ImportFrom) and n.level == 1:
                deps |= {n.module.split(".")[0]} if n.module else {a.name for a in n.names}
            elif isinstance(n, ast.ImportFrom) and (n.module or "").startswith(
                    "lanegame.pipeline."):
                deps.add(n.module.split(".")[2])
        graph[p.stem] = deps & names
    return graph


def test_no_import_circle_in_the_pipeline_even_through_type_only_imports():
    graph = _pipeline_imports()
    # the settings and results live where the steps import them from
    assert {"compose", "evaluate", "reproduce"} <= {m for m, d in graph.items() if "results" in d}
    assert graph["results"] & {"compose", "evaluate", "reproduce"} == set()
    seen: dict[str, int] = {}

    def visit(m: str, path: tuple[str, ...]) -> None:
        assert m not in path, " -> ".join((*path, m))
        if seen.get(m) == 2:
            return
        for d in sorted(graph[m]):
            visit(d, (*path, m))
        seen[m] = 2

    for m in sorted(graph):
        visit(m, ())
