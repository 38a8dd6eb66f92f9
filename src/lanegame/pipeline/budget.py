"""The budget of a drive, estimated before driving: memory of the records, and time.

Every command that drives (``demo``, ``evaluate``, ``calibrate``, ``batch``) asks this module
first. Two estimates, from arithmetic and one measured figure:

* **memory.** A drive keeps per-step records (:class:`lanegame.grid.Records`: eight arrays
  of shape (steps, replicates), 18 bytes per step and replicate); reading the metrics from
  them doubles that for a moment, and the previous policy's records are still held while the
  next policy drives. :data:`RECORD_BYTES` per step and replicate is that peak (measured:
  35 bytes with :mod:`tracemalloc` for ``evaluate`` on the grid). The records are held for one
  policy at a time, so the peak is ``steps x replicates x RECORD_BYTES`` whatever the number
  of policies. Past the limit (``--max-memory``; default half the machine's memory, as the
  size guard of :mod:`lanegame.grid.size`) the command is refused before anything runs, naming
  ``--steps`` and ``--replicates`` (the budget, not the road). The records are not reduced to
  running sums: the simulator and the adapters return full records by contract
  (:mod:`lanegame.adapters.registry`) and the statistics read them, so streaming would change
  every backend's drive loop; refusing early keeps the results as they are.
  Beside the records, each drive's result is kept until the run is written: a row of
  ``replicates.csv`` per policy, road and replicate (:data:`REPLICATE_ROW_BYTES`, with the
  statistics and the files made from it), an episode's statistics for ``demo``
  (:func:`demo_episode_bytes`); :func:`run_bytes` adds both, so that many short drives
  (``--steps 1 --episodes 10^9``) are refused as many long ones are.
* **time.** ``seconds = steps x (per_step + per_episode_step x episodes)`` for the grid (one
  batch of ``replicates`` episodes per policy: a per-step overhead plus a per-episode cost),
  and ``steps x replicates x per_episode_step / workers`` for a simulator (one episode at a
  time). The two figures of a backend are measured on this machine the first time they are
  needed (:func:`measure_speed`: a few short drives of ``road6``, a fraction of a second on
  the grid, a few seconds for a simulator) and cached by the evaluation layer in
  ``$XDG_CACHE_HOME/lanegame/speed.json`` (:mod:`lanegame.evaluation.speed`; this module
  reads and writes no file). The estimate is printed on stderr when the drives will take longer than
  :data:`ANNOUNCE_SECONDS`.

Composition and model building are not in the time estimate (the size guard announces a long
model build itself).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from ..adapters.registry import get_backend
from ..errors import UserError
from ..grid.size import human_bytes, human_seconds, memory_limit
from ..grid.space import car_space, uniform_policy

__all__ = ["ANNOUNCE_SECONDS", "DEMO_STEP_BYTES", "RECORD_BYTES", "REPLICATE_ROW_BYTES",
           "REPLICATE_ROW_SECONDS",
           "DriveBudget", "Speed", "announce", "check_budget", "demo_episode_bytes",
           "drive_budget", "measure_speed", "run_bytes"]

#: peak bytes per step and replicate while one policy's drive is recorded and read (18 bytes
#: of records, the previous policy's still held, the metrics' temporaries; measured 35)
RECORD_BYTES = 40
#: bytes per row of ``replicates.csv`` (one drive of one policy) held until the run is
#: written: the row itself, the combined table, the statistics computed from it (paired
#: comparisons, bootstrap aggregates) and the CSV and Parquet it is written as. Measured
#: (``ru_maxrss`` of ``evaluate`` on road1, 14 policies, 2 steps, 20,000 and 80,000
#: replicates): 2,540 bytes per row; ``tests/pipeline/test_memory_estimate.py`` checks it
REPLICATE_ROW_BYTES = 2600
#: seconds per row of ``replicates.csv`` (the same work, in Python per row; measured 0.32 ms
#: on a shared 2-core machine: ``evaluate`` on road1 at 5,000 and 25,000 replicates)
REPLICATE_ROW_SECONDS = 3e-4
#: bytes per recorded step of a demonstration set (``demos``) beside its drive records: the
#: observations, actions and features of the set and the Parquet and Minari copies written
#: (measured: 337 bytes per step in all, ``ru_maxrss`` of ``demos R3`` at 100 and 500
#: episodes of 200 steps)
DEMO_STEP_BYTES = 300
#: drives estimated to take longer than this are announced on stderr before they start [s]
ANNOUNCE_SECONDS = 60.0
#: the road the speeds are measured on (five lanes, as the thesis's evaluation roads)
SPEED_ROAD = "road6"


@dataclass(frozen=True)
class Speed:
    """A backend's measured speed: ``per_step`` seconds of overhead per step of a batch,
    ``per_episode_step`` seconds per step of each episode; ``measured`` a UTC timestamp
    (``measured_at`` the same as a ``time.time()``); ``cached`` whether it came from a cache
    and ``source`` where that cache is (the machine's: :mod:`lanegame.evaluation.speed`)."""

    backend: str
    per_step: float
    per_episode_step: float
    measured: str
    cached: bool = False
    source: str = ""
    measured_at: float = 0.0

    def seconds(self, steps: int, replicates: int, workers: int = 1, batched: bool = True
                ) -> float:
        """Seconds to drive one policy ``replicates`` times for ``steps`` steps."""
        if batched:
            return steps * (self.per_step + self.per_episode_step * replicates)
        return steps * replicates * (self.per_step + self.per_episode_step) / max(
            1, min(workers, replicates))


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def _measure(backend: str) -> tuple[float, float]:
    """(per_step, per_episode_step) seconds, from short drives of :data:`SPEED_ROAD` under the
    uniform policy: the grid at 1 and 257 episodes (the slope is the per-episode cost), a
    simulator at 40 and 160 steps of one episode after a warm-up drive (the difference leaves
    out the episode's start)."""
    from ..scenarios import load_road

    road = load_road(SPEED_ROAD)
    b = get_backend(backend)
    policy = uniform_policy(road.lanes, road.region_length,
                            car_space(road.lanes, road.region_length).size)
    if b.module is None:
        steps, wide = 300, 257
        b.drive(road, policy, 20, [0])  # warm-up: first-call costs are not the speed
        t1 = min(_timed(lambda: b.drive(road, policy, steps, [0])) for _ in range(2))
        tw = _timed(lambda: b.drive(road, policy, steps, list(range(wide))))
        per_episode = max(tw - t1, 0.0) / ((wide - 1) * steps)
        return max(t1 / steps - per_episode, 1e-9), per_episode
    short, long = 40, 160
    # warm-up: the first drive builds the simulator (imports, the first environment or SUMO
    # start), about a second on highway-env; left in t_short, it made t_long - t_short
    # negative and the old fallback read a third of the real per-step cost
    b.drive(road, policy, 20, [0])
    t_short = _timed(lambda: b.drive(road, policy, short, [0]))
    t_long = _timed(lambda: b.drive(road, policy, long, [0]))
    per = (t_long - t_short) / (long - short) if t_long > t_short else t_long / long
    return 0.0, per


def measure_speed(backend: str) -> Speed:
    """The speed of ``backend`` measured now (:func:`_measure`; a few short drives of
    :data:`SPEED_ROAD`), stamped with the time (UTC). Nothing is read or written: the
    machine's cache of these figures is :func:`lanegame.evaluation.speed.machine_speed`'s."""
    per_step, per_episode = _measure(backend)
    now = time.time()
    return Speed(backend, per_step, per_episode,
                 time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(now)), measured_at=now)


@dataclass(frozen=True)
class DriveBudget:
    """The estimated cost of a command's drives.

    ``what`` names them (``12 policies x 1 road x 20 replicates``); ``steps`` and
    ``replicates`` per drive;
    ``bytes`` the peak memory of the records (one policy at a time); ``seconds`` the total
    drive time (None when the backend's speed is unknown); ``speed`` the figure used."""

    what: str
    backend: str
    steps: int
    replicates: int
    bytes: int
    seconds: float | None
    speed: Speed | None

    def describe(self) -> str:
        t = "time unknown" if self.seconds is None else f"~{human_seconds(self.seconds)}"
        out = (f"driving {self.what} x {self.steps:,} steps on {self.backend}: {t}, records "
               f"~{human_bytes(self.bytes)} at a time")
        if self.speed is not None:
            how = "cached" if self.speed.cached else "measured now"
            where = f", {self.speed.source}" if self.speed.source else ""
            out += (f" (speed {how} {self.speed.measured}{where}; "
                    f"Ctrl-C keeps finished work for --resume where the command has it)")
        return out


def demo_episode_bytes(lanes: int) -> int:
    """Bytes ``demo`` holds per episode until its table is made: four arrays of per-episode
    statistics (share, off-paved, collisions: (E, L); features: (E, L + 1); float64), twice
    while the chunks are joined, and one (E, L) temporary of the intervals; 376 bytes for
    five lanes (measured 348: ``ru_maxrss`` of ``demo R3`` at 1 and 3 million episodes)."""
    return 2 * 8 * (4 * int(lanes) + 1) + 8 * int(lanes)


def run_bytes(steps: int, held: int, rows: int = 0, row_bytes: int = REPLICATE_ROW_BYTES
              ) -> int:
    """The peak a drive command holds: the records of ``held`` replicates (or episodes) of
    ``steps`` steps at a time (:data:`RECORD_BYTES` per step and replicate), and ``rows``
    per-drive results kept until the run is written, ``row_bytes`` each (a row of
    ``replicates.csv``: :data:`REPLICATE_ROW_BYTES`; an episode of ``demo``:
    :func:`demo_episode_bytes`)."""
    return int(steps) * int(held) * RECORD_BYTES + int(rows) * int(row_bytes)


def drive_budget(backend: str, steps: int, replicates: int, drives: int, what: str,
                 workers: int = 1, held: int | None = None, measure: bool = True,
                 rows: int = 0, row_bytes: int = REPLICATE_ROW_BYTES,
                 speed_of: Callable[[str, bool], Speed | None] | None = None) -> DriveBudget:
    """The budget of ``drives`` drives of ``replicates`` x ``steps`` steps each on ``backend``
    (``what`` describes the drives, e.g. ``"12 policies x 1 road x 20 replicates"``).
    ``held``: replicates whose records are held at once (default ``replicates``; ``demo``
    drives in chunks); ``rows``: per-drive results kept until the run is written
    (:func:`run_bytes`), each also costing :data:`REPLICATE_ROW_SECONDS`. ``speed_of(backend,
    measure)``: the backend's speed (:func:`lanegame.evaluation.speed.machine_speed`, the
    machine's cached figure; ``lanegame.evaluation.speed.drive_budget`` passes it); without
    it the time is unknown."""
    held = replicates if held is None else held
    nbytes = run_bytes(steps, held, rows, row_bytes)
    sp = (speed_of(backend, measure) if speed_of is not None and steps * replicates * drives > 0
          else None)
    batched = get_backend(backend).module is None
    seconds = None if sp is None else (drives * sp.seconds(steps, replicates, workers, batched)
                                       + rows * REPLICATE_ROW_SECONDS)
    return DriveBudget(what, backend, int(steps), int(replicates), nbytes, seconds, sp)


def check_memory(steps: int, replicates: int, limit: int | None,
                 place: str = "`steps` {steps:,} x `replicates` {replicates:,}",
                 advice: str = "lower `steps` or `replicates`", held: int | None = None,
                 rows: int = 0, row_bytes: int = REPLICATE_ROW_BYTES,
                 row_what: str = "drive results") -> int:
    """Refuse (one-line :class:`UserError` naming ``place``, the estimate, the limit and its
    setting ``max_memory``, and ``advice``; settings are named in backquotes, which the
    command line words as its options) a run past ``limit`` bytes (None: half the machine's
    memory): records of ``steps x held`` and ``rows`` per-drive results (``row_what``, plural)
    held until the run is written (:func:`run_bytes`). Pure arithmetic: call it before
    measuring or driving anything. Returns the estimated bytes."""
    held = replicates if held is None else held
    nbytes = run_bytes(steps, held, rows, row_bytes)
    limit, source = memory_limit(limit)
    if limit is not None and nbytes > limit:
        where = place.format(steps=steps, replicates=replicates)
        over = f"over the limit of {human_bytes(limit)} ({source}); {advice}"
        if not rows:
            raise UserError(f"{where}: the drive records need about {human_bytes(nbytes)} at "
                            f"a time ({RECORD_BYTES} bytes per step and replicate), {over}")
        records = run_bytes(steps, held)
        raise UserError(f"{where}: the run needs about {human_bytes(nbytes)} (drive records "
                        f"{human_bytes(records)} at a time, {RECORD_BYTES} bytes per step and "
                        f"replicate; {rows:,} {row_what} kept until the run is written "
                        f"{human_bytes(nbytes - records)}, {row_bytes:,} bytes each), {over}")
    return nbytes


def check_budget(budget: DriveBudget, limit: int | None, **kw) -> None:
    """:func:`check_memory` for an estimated budget (its records; pass ``rows`` in ``kw``)."""
    check_memory(budget.steps, budget.replicates, limit, **kw)


def announce(budget: DriveBudget, force: bool = False) -> bool:
    """Print the budget on stderr (one line) when the drives will take longer than
    :data:`ANNOUNCE_SECONDS` (or ``force``); returns whether it printed."""
    if force or (budget.seconds is not None and budget.seconds > ANNOUNCE_SECONDS):
        print(f"lanegame: estimate: {budget.describe()}", file=sys.stderr, flush=True)
        return True
    return False
