"""Option types shared by the sub-commands (argparse ``type=`` callables and helpers).

A bad value ends as argparse's one-line error (``lanegame CMD: error: argument --seed: ...``).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from ..errors import SettingError, UserError
from ..traffic import MODES, Traffic, parse_traffic
from ..workers import check_workers

_UNITS = {"": 1, "b": 1, "k": 2**10, "kb": 10**3, "kib": 2**10, "m": 2**20, "mb": 10**6,
          "mib": 2**20, "g": 2**30, "gb": 10**9, "gib": 2**30, "t": 2**40, "tb": 10**12,
          "tib": 2**40}


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: not an integer") from None


def seed(text: str) -> int:
    """A random seed: an integer >= 0 (``numpy.random.SeedSequence`` rejects negatives)."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value}: a seed is an integer >= 0")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1 (counts of steps, episodes, iterations)."""
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: need at least 1")
    return value


def workers(text: str) -> int:
    """``--workers``: 1 .. :data:`lanegame.workers.PER_CORE` processes per core
    (:func:`lanegame.workers.check_workers`); a pool never gets more processes than tasks."""
    value = _integer(text)
    try:
        return check_workers(value)
    except SettingError as exc:
        raise argparse.ArgumentTypeError(exc.problem) from None


def memory(text: str) -> int:
    """A memory size in bytes: ``800M``, ``4G``, ``2GiB``, ``1.5GB`` or a plain byte count
    (K, M, G, T without "B" are binary, 2^10...; KB, MB, GB, TB decimal)."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([a-zA-Z]*)\s*", text)
    unit = m.group(2).lower() if m else None
    if m is None or unit not in _UNITS:
        raise argparse.ArgumentTypeError(f"{text!r}: not a memory size (e.g. 800M, 4G, 2GiB)")
    value = int(float(m.group(1)) * _UNITS[unit])
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be more than 0")
    return value


def add_out_options(p: argparse.ArgumentParser, resume: bool = False) -> None:
    """``--overwrite`` (and ``--resume`` for commands that can continue a run): the run
    directory rule of :mod:`lanegame.runio`."""
    p.add_argument("--overwrite", action="store_true",
                   help="replace a previous run in the output directory as a whole (when the "
                        "new run completes)")
    if resume:
        p.add_argument("--resume", action="store_true",
                       help="finish an interrupted run in the output directory")


def add_memory_option(p: argparse.ArgumentParser) -> None:
    """``--max-memory``: the limit of the size guard (:mod:`lanegame.grid.size`) and of the
    drive budget (:mod:`lanegame.pipeline.budget`)."""
    p.add_argument("--max-memory", type=memory, default=None, metavar="SIZE",
                   help="refuse roads whose exact model, or drives whose records, need more "
                        "(e.g. 800M, 4G; default: half the machine's memory)")


def traffic_help() -> str:
    """The ``--help`` paragraph of ``--traffic``: the modes of :mod:`lanegame.traffic`."""
    modes = "; ".join(f"{m} ({'/'.join(s for s in v[0] if s != 'grid') or 'grid'}): {v[3]}"
                      for m, v in MODES.items())
    return (f"traffic mode MODE[:sigma=S,spread=F] (default thesis). {modes}. spread: "
            f"relative std of the cars' speeds (default 0.2 for the richer modes)")


def add_traffic_options(p, scenario: bool = True) -> None:
    """Add ``--traffic`` (and ``--scenario``) to an argparse parser."""
    p.add_argument("--traffic", default="thesis", metavar="MODE", help=traffic_help())
    if scenario:
        p.add_argument("--scenario", metavar="FILE.sumocfg",
                       help="a SUMO scenario (network + routes/flows) driven as it is with "
                            "--backend sumo; its road is added to the roads (it is the only "
                            "road unless more are named)")


def traffic_from_args(args, backend: str) -> Traffic:
    """``args.traffic`` parsed (the one place a command's ``--traffic`` text becomes a
    :class:`Traffic`) and checked for ``backend`` (one-line errors)."""
    return parse_traffic(getattr(args, "traffic", "thesis") or "thesis").check(backend)


def scenario_roads(args, default: tuple[str, ...] = ("thesis",), key: str = "roads") -> list:
    """The road items of a command: ``args.<key>`` (default ``default``, or nothing when a
    scenario is given) followed by ``--scenario``."""
    items = list(getattr(args, key, None) or [])
    sc = getattr(args, "scenario", None)
    if sc:
        if not str(sc).endswith(".sumocfg"):
            raise UserError(f"--scenario: {sc}: expected a SUMO configuration (.sumocfg)")
        if not Path(sc).is_file():
            raise UserError(f"--scenario: {sc}: no such file")
        return [*items, str(sc)]
    return items or list(default)
