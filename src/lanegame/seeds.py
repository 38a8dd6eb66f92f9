"""The one seed scheme of lanegame's drives (docs/model.md section 9): common random numbers.

Everything else that is seeded derives from a master seed here too: the ``i``-th of ``n``
independent streams (a basis road, a generated road, a calibration road) is
:func:`child_seeds` ``(seed, n)[i]``, and a single stream is :func:`generator` ``(seed)``.

Replicate ``j`` of the drives of a road under a traffic mode, from master seed ``seed``, is
seeded by :func:`replicate_seed` ``(seed, road, traffic, j)`` and by nothing else: never by the
policy driven, the backend or the order of the work. Every policy driven on a road therefore
meets the same traffic stream in replicate ``j``, and the difference of two policies' rates is
paired (:func:`lanegame.stats.paired`). The seed of replicate ``j`` does not depend on how many
replicates are drawn, so 20 drives extend 4.

The grid's batched simulator drives all replicates as one batch of episodes from the first
replicate's seed (:meth:`lanegame.adapters.registry.Backend.drive`); its draws per step are
fixed in number whatever the policy, so episode ``j`` of two policies meets the same arrivals
there too.
"""

from __future__ import annotations

import zlib

import numpy as np

__all__ = ["child_seeds", "generator", "replicate_seed", "replicate_seeds", "word"]

#: Seeds are drawn in [0, 2**31 - 1): every simulator (SUMO's --seed included) takes them.
_TOP = 2**31 - 1


def word(text: str) -> int:
    """A stable 32-bit word of a name (CRC-32: the same in every process and Python)."""
    return zlib.crc32(str(text).encode())


def replicate_seed(seed: int, road: str, traffic: str, replicate: int) -> int:
    """The seed of replicate ``replicate`` (0-based) of ``road`` (its name) under ``traffic``
    (the mode's spec, ``thesis`` for the grid's own process) from master ``seed``."""
    ss = np.random.SeedSequence([int(seed), word(road), word(traffic), int(replicate)])
    return int(ss.generate_state(1, np.uint64)[0] % _TOP)


def replicate_seeds(seed: int, road: str, traffic: str, n: int) -> list[int]:
    """The seeds of replicates ``0..n-1`` (:func:`replicate_seed`)."""
    return [replicate_seed(seed, road, traffic, j) for j in range(int(n))]


def child_seeds(seed: int | np.random.SeedSequence, n: int) -> list[np.random.SeedSequence]:
    """``n`` independent child streams of master ``seed`` (``SeedSequence(seed).spawn(n)``):
    child ``i`` is the ``i``-th road of a basis, of generated roads, of a calibration."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    return ss.spawn(int(n))


def generator(seed: int | np.random.SeedSequence | None) -> np.random.Generator:
    """The generator of one stream: ``numpy.random.default_rng(seed)``. Functions take a
    generator, never a global state; this is where an integer seed becomes one."""
    return np.random.default_rng(seed)
