"""Shared by the batch tests: suite files, the small grid-expert batch, the ledger's rows."""

from __future__ import annotations

import sqlite3
import sys
import textwrap
from pathlib import Path

PY = sys.executable


def write_suite(tmp_path: Path, batch: str, roads: str = '["R1", "R2"]',
                name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'name = "t"\nbasis = ["R1", "R2"]\nroads = {roads}\n'
                    + textwrap.dedent(batch))
    return path


EXPERT = """
[batch]
kind = "grid-expert"
backends = ["grid"]
seeds = [0, 1]
[batch.settings]
steps = 120
replicates = 3
[batch.quick]
steps = 20
replicates = 2
"""


def ledger_rows(out: Path) -> list[tuple]:
    db = sqlite3.connect(out / "ledger.sqlite")
    try:
        return db.execute("SELECT id, state, attempts, error FROM tasks ORDER BY position"
                          ).fetchall()
    finally:
        db.close()
