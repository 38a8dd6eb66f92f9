"""The machine's cache of the drive speeds the budget estimates time from
(:mod:`lanegame.pipeline.budget`): ``$XDG_CACHE_HOME/lanegame/speed.json`` (default
``~/.cache/lanegame``), keyed by backend, host, lanegame version and measuring method; delete
the file to measure again. It is not a run's output: the one file lanegame keeps outside the
run directories. The pipeline measures (:func:`lanegame.pipeline.budget.measure_speed`) and
reads and writes no file; this module reads the cache and writes it.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import time
from pathlib import Path

from ..errors import UserError
from ..pipeline import budget
from ..pipeline.budget import REPLICATE_ROW_BYTES, SPEED_ROAD, DriveBudget, Speed
from ..runio import atomic_write_text, versions

__all__ = ["SPEED_MAX_AGE", "SPEED_METHOD", "drive_budget", "machine_speed", "speed_cache_path"]

#: a cached speed older than this is measured again [s]
SPEED_MAX_AGE = 30 * 86400
#: the measuring method's version, part of the cache key: a figure measured by an older
#: method is measured again rather than trusted (2: simulators warmed up before timing)
SPEED_METHOD = 2


def speed_cache_path() -> Path:
    """``$XDG_CACHE_HOME/lanegame/speed.json`` (default ``~/.cache/lanegame/speed.json``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")
    return Path(base) / "lanegame" / "speed.json"


def _key(backend: str) -> str:
    return (f"{backend}@{platform.node()}@{versions().get('lanegame', '?')}"
            f"@m{SPEED_METHOD}")


def _read_cache(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def machine_speed(backend: str, measure: bool = True) -> Speed | None:
    """The speed of ``backend`` on this machine: cached (:func:`speed_cache_path`), else
    measured now (:func:`lanegame.pipeline.budget.measure_speed`) and cached (``measure``);
    None when it cannot be measured (a simulator that is not installed: the command reports
    that itself). A cache that cannot be written is left alone: the figure is used once."""
    path = speed_cache_path()
    cache = _read_cache(path)
    entry = cache.get(_key(backend))
    try:
        if isinstance(entry, dict) and time.time() - float(entry["time"]) < SPEED_MAX_AGE:
            return Speed(backend, float(entry["per_step"]), float(entry["per_episode_step"]),
                         str(entry["measured"]), cached=True, source=str(path),
                         measured_at=float(entry["time"]))
    except (KeyError, TypeError, ValueError):
        pass
    if not measure:
        return None
    try:
        sp = budget.measure_speed(backend)
    except Exception:  # the estimate is advice: a backend that cannot drive here is reported
        return None    # by the command itself, with its own line, not by the estimate
    cache[_key(backend)] = {"per_step": sp.per_step, "per_episode_step": sp.per_episode_step,
                            "measured": sp.measured, "time": sp.measured_at,
                            "road": SPEED_ROAD}
    # an unwritable cache directory: the figure is used once and measured again next time
    with contextlib.suppress(UserError, OSError):
        atomic_write_text(path, json.dumps(cache, indent=2, sort_keys=True) + "\n")
    return Speed(backend, sp.per_step, sp.per_episode_step, sp.measured, source=str(path),
                 measured_at=sp.measured_at)


def drive_budget(backend: str, steps: int, replicates: int, drives: int, what: str,
                 workers: int = 1, held: int | None = None, measure: bool = True,
                 rows: int = 0, row_bytes: int = REPLICATE_ROW_BYTES) -> DriveBudget:
    """:func:`lanegame.pipeline.budget.drive_budget` with this machine's speed
    (:func:`machine_speed`): what the commands announce."""
    return budget.drive_budget(backend, steps, replicates, drives, what, workers, held,
                               measure, rows, row_bytes, speed_of=machine_speed)
