"""One writer: every file lanegame writes (run files, manifests, CSV, Parquet, NPZ, figures,
reports) is written by ``lanegame.evaluation`` through ``lanegame.runio``'s atomic helpers;
``grid``, ``adapters``, ``demos``, ``batch``, ``cli`` and the rest produce values
(docs/architecture.md, "Pipeline computes, evaluation writes").

An AST scan of ``src/lanegame`` outside ``evaluation/`` and ``runio.py`` for every call that
writes a file (the scan of ``tests/pipeline/test_no_writes.py``: an open for writing, pandas'
and numpy's writers, savefig, mkdir, shutil's copies, os.replace, the atomic writers,
manifests, ``.save``) finds only the stated exceptions below, each where it is said to be.
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import numpy as np
import pytest

import lanegame

SRC = Path(lanegame.__file__).resolve().parent
_NO_WRITES = Path(__file__).resolve().parent / "pipeline" / "test_no_writes.py"


def _scan():
    """``writing_calls`` of ``tests/pipeline/test_no_writes.py`` (one scan for both tests)."""
    spec = importlib.util.spec_from_file_location("_no_writes_scan", _NO_WRITES)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.writing_calls


writing_calls = _scan()

#: The run-directory rule (lanegame.runio.run_directory, prepare_output_dir): a command opens
#: its run directory (staging, marker, the move into place), and the files in it are written
#: by the evaluation layer. Directories, not files; called by the CLI and the batch runner.
DIRECTORY_RULE = ("run_directory(", "prepare_output_dir(")

#: The stated exceptions, by module: the lines that write, by their call's start.
EXCEPTIONS = {
    # SUMO's own network files, which the simulator itself needs: netconvert reads the node
    # and edge XML from disk and writes the .net.xml itself (lanegame.adapters.sumo_common)
    "adapters/sumo_common.py": ["atomic_write_bytes(path, ET.tostring(",
                                "os.replace(tmp_net, net)"],
    # a broken pipe: stdout pointed at os.devnull (Python's documented recipe), no file
    "cli/__init__.py": ["os.open(os.devnull, os.O_WRONLY)"],
}


def _outside() -> list[Path]:
    """Every module of the package but the evaluation layer's and ``runio``."""
    return sorted(p for p in SRC.rglob("*.py")
                  if p.relative_to(SRC).parts[0] not in ("evaluation", "runio.py"))


def _calls(path: Path) -> list[str]:
    """The writing calls of ``path`` (``line: call``) less the directory rule."""
    return [w for w in writing_calls(path.read_text())
            if not w.split(": ", 1)[1].startswith(DIRECTORY_RULE)]


def test_the_scan_covers_the_package():
    names = {p.relative_to(SRC).as_posix() for p in _outside()}
    assert {"grid/space.py", "adapters/highway.py", "demos/store.py", "batch/tasks.py",
            "batch/runner.py", "cli/__init__.py", "pipeline/compose.py"} <= names
    assert not any(n.startswith("evaluation/") or n == "runio.py" for n in names)


@pytest.mark.parametrize("rel", sorted(p.relative_to(SRC).as_posix() for p in _outside()))
def test_only_the_evaluation_layer_writes(rel):
    allowed = EXCEPTIONS.get(rel, [])
    found = [w for w in _calls(SRC / rel)
             if not any(w.split(": ", 1)[1].startswith(a) for a in allowed)]
    assert found == [], f"{rel} writes a file itself: {found}"


@pytest.mark.parametrize("rel", sorted(EXCEPTIONS))
def test_each_exception_is_where_it_is_stated(rel):
    # not stale: every stated exception is one call of its module, and nothing else there
    calls = [w.split(": ", 1)[1] for w in _calls(SRC / rel)]
    assert sorted(next(a for a in EXCEPTIONS[rel] if c.startswith(a)) for c in calls) \
        == sorted(EXCEPTIONS[rel])


_WRITERS = {"atomic_write_bytes", "atomic_write_text", "write_manifest", "npz_bytes"}
# the modules that may import runio's writers: the stated exceptions' own
_MAY_IMPORT_WRITERS = {"adapters/sumo_common.py"}


@pytest.mark.parametrize("rel", sorted(p.relative_to(SRC).as_posix() for p in _outside()))
def test_no_other_layer_imports_a_writer(rel):
    # a writer imported under another name would pass the call scan; none is imported
    tree = ast.parse((SRC / rel).read_text())
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
                and (n.module or "").endswith("runio") for a in n.names}
    if rel not in _MAY_IMPORT_WRITERS:
        assert not imported & _WRITERS, f"{rel} imports {sorted(imported & _WRITERS)}"


def test_the_grid_gives_arrays_and_evaluation_writes_the_policy(tmp_path):
    from lanegame.evaluation.files import write_policy
    from lanegame.grid import expert_policy
    from lanegame.grid.space import Policy
    from lanegame.runio import npz_bytes
    from lanegame.scenarios import load_road

    assert not hasattr(Policy, "save")
    road = load_road("R3")
    pol = expert_policy(road.terrain, road.region_length, name="R3")
    arrays = pol.arrays(note="x")
    assert list(arrays) == ["table", "name", "meta"]  # the file's order
    write_policy(pol, tmp_path / "p.npz", note="x")
    assert (tmp_path / "p.npz").read_bytes() == npz_bytes(**arrays)
    back = Policy.load(tmp_path / "p.npz")
    np.testing.assert_array_equal(back.table, pol.table)
    assert back.name == "R3" and back.meta == {**pol.meta, "note": "x"}
    # the mode open() would give (0666 less the umask), not a temporary file's 0600
    import os

    mask = os.umask(0)
    os.umask(mask)
    assert (tmp_path / "p.npz").stat().st_mode & 0o777 == 0o666 & ~mask
