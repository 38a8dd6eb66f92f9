"""Option types shared by the sub-commands (argparse ``type=`` callables and helpers).

A bad value ends as argparse's one-line error (``lanegame CMD: error: argument --seed: ...``).
"""

from __future__ import annotations

import argparse
import re

_UNITS = {"": 1, "b": 1, "k": 2**10, "kb": 10**3, "kib": 2**10, "m": 2**20, "mb": 10**6,
          "mib": 2**20, "g": 2**30, "gb": 10**9, "gib": 2**30, "t": 2**40, "tb": 10**12,
          "tib": 2**40}


def seed(text: str) -> int:
    """A random seed: an integer >= 0 (``numpy.random.SeedSequence`` rejects negatives)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value}: a seed is an integer >= 0")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1 (``--workers``, counts of steps, episodes, iterations)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: need at least 1")
    return value


workers = positive_int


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
    """``--max-memory``: the size guard's limit (:mod:`lanegame.grid.size`)."""
    p.add_argument("--max-memory", type=memory, default=None, metavar="SIZE",
                   help="refuse roads whose exact model needs more (e.g. 800M, 4G; default: "
                        "half the machine's memory)")
