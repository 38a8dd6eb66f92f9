"""The batch tests register two runner-testing task kinds (``batch_test_kinds``)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

# imported by plain name so that spawned workers (which inherit sys.path) find the kinds
sys.path.insert(0, str(Path(__file__).resolve().parent))

import batch_test_kinds

from lanegame.batch import register_task_kind, unregister_task_kind


@pytest.fixture(autouse=True)
def runner_test_kinds():
    for kind in batch_test_kinds.KINDS:
        register_task_kind(kind)
    yield
    for kind in batch_test_kinds.KINDS:
        unregister_task_kind(kind.name)
