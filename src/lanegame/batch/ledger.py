"""``DIR/ledger.sqlite``: the state of every task of a batch run (lanegame batch)."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from .tasks import TaskSpec

__all__ = ["LEDGER", "STATES", "Ledger"]

LEDGER = "ledger.sqlite"
STATES = ("pending", "running", "done", "failed")


class Ledger:
    """``DIR/ledger.sqlite``: the state of every task. Only the coordinating process writes
    it (workers never touch it), each change committed at once, so a killed run leaves a
    consistent ledger behind."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.db = sqlite3.connect(str(self.path), isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
        self.db.execute(
            "CREATE TABLE IF NOT EXISTS tasks (id TEXT PRIMARY KEY, position INTEGER, "
            "spec TEXT NOT NULL, state TEXT NOT NULL, attempts INTEGER NOT NULL DEFAULT 0, "
            "seconds REAL, error TEXT, result TEXT)")

    def close(self) -> None:
        self.db.close()

    def get_meta(self, key: str) -> str | None:
        row = self.db.execute("SELECT value FROM meta WHERE key=?", (key,)).fetchone()
        return None if row is None else row[0]

    def set_meta(self, key: str, value: str) -> None:
        self.db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))

    def add_tasks(self, specs: list[TaskSpec]) -> None:
        with self.db:
            self.db.execute("BEGIN")
            for k, spec in enumerate(specs):
                self.db.execute("INSERT OR IGNORE INTO tasks (id, position, spec, state) "
                                "VALUES (?, ?, ?, 'pending')", (spec.id, k, spec.to_json()))

    def rows(self) -> list[dict]:
        cur = self.db.execute("SELECT id, position, spec, state, attempts, seconds, error, "
                              "result FROM tasks ORDER BY position")
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r, strict=True)) for r in cur.fetchall()]

    def state(self, task_id: str) -> str:
        return self.db.execute("SELECT state FROM tasks WHERE id=?", (task_id,)).fetchone()[0]

    def mark(self, task_id: str, state: str, **fields) -> None:
        assert state in STATES
        sets = ", ".join(["state=?"] + [f"{k}=?" for k in fields])
        self.db.execute(f"UPDATE tasks SET {sets} WHERE id=?",
                        (state, *fields.values(), task_id))

    def start_attempt(self, task_id: str) -> int:
        self.db.execute("UPDATE tasks SET state='running', attempts=attempts+1 WHERE id=?",
                        (task_id,))
        return self.db.execute("SELECT attempts FROM tasks WHERE id=?",
                               (task_id,)).fetchone()[0]
