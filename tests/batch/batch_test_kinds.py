"""Two task kinds that test the batch runner itself (registered by ``conftest.py``, never
shipped): ``flaky`` fails its first attempt, then runs as ``grid-expert``; ``fail`` always
fails on the road named by setting ``fail_road`` (default ``"*"``: every road) and runs as
``grid-expert`` on the others.

This file is imported by its plain module name (``conftest.py`` puts its directory on
``sys.path``), so worker processes, which inherit ``sys.path``, unpickle the functions below
by name.
"""

from __future__ import annotations

from pathlib import Path

from lanegame.batch import TaskKind, TaskSpec
from lanegame.batch.tasks import run_grid_expert
from lanegame.runio import atomic_write_text


def run_flaky(spec: TaskSpec, out_dir: Path) -> Path:
    """Fails its first attempt (a marker file remembers it), then runs as ``grid-expert``."""
    marker = out_dir / "tasks" / f"{spec.id}.first-attempt"
    if not marker.exists():
        atomic_write_text(marker, "failed once\n")
        raise RuntimeError("flaky task: first attempt fails on purpose")
    return run_grid_expert(spec, out_dir)


def run_fail(spec: TaskSpec, out_dir: Path) -> Path:
    """Always fails on the road named by setting ``fail_road``; ``grid-expert`` elsewhere."""
    target = spec.setting("fail_road", "*")
    if target in ("*", spec.road, Path(spec.road).stem):
        raise RuntimeError("fail task: always fails on purpose")
    return run_grid_expert(spec, out_dir)


KINDS = (
    TaskKind("flaky", run_flaky, grid_only=True),
    TaskKind("fail", run_fail, frozenset({"steps", "replicates", "fail_road"}), grid_only=True),
)
