"""The one seed scheme of lanegame's drives (docs/model.md section 9): common random numbers.

Everything that is seeded derives from a master seed here, and nowhere else. The streams:

========================= ================================================================
stream                    derivation
========================= ================================================================
replicate ``j``           :func:`replicate_seed` ``(seed, road, traffic, j)`` (below)
road ``i`` of ``n``       :func:`child_seeds` ``(seed, n)[i]``: a basis road (in a batch task
                          :func:`road_seed` ``(seed, roads, road)``), a generated road
                          (:func:`lanegame.scenarios.generate.random_roads`), a demonstration
                          set's road
calibration episode ``m`` :func:`calibration_seeds` ``(seed, n)[m]``: episode ``j`` of road
                          ``i`` of a calibration is ``m = i * episodes + j``
one stream                :func:`generator` ``(seed)`` = ``default_rng(seed)``: a drive's
                          actions (:func:`lanegame.adapters.base.drive`), the grid's batched
                          episodes (:meth:`lanegame.adapters.registry.Backend.drive`), a
                          bootstrap's resamples, a basis road's learning (from its child
                          seed), the Monte Carlo region values' grid episodes
demonstrations' seed      :func:`demo_seed` ``(rng)``: one draw of the road's generator, the
                          seed a simulator's expert demonstrations start from
episode ``e`` of ``n``    :func:`episode_seeds` ``(seed, n)[e]``: the episodes of a
                          simulator's demonstrations (:func:`lanegame.adapters.base.
                          episode_features`, ``lanegame demos``, ``lanegame record``)
a simulator's own stream  :func:`env_seed` ``(seed)``: the session's reset seed of a drive
                          seeded ``seed`` (start lane, arrivals), independent of its actions
the traffic's speeds      :func:`speed_generator` ``(seed)``: the traffic cars' desired speeds
                          of an episode (a stream of its own, so a speed spread leaves the
                          arrivals' stream unchanged)
the simulator's seed      :func:`draw_seed` ``(rng)``: SUMO's ``--seed`` of an episode, one
                          draw of the session's stream
========================= ================================================================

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

__all__ = ["calibration_seeds", "child_seeds", "demo_seed", "draw_seed", "env_seed",
           "episode_seeds", "generator", "replicate_seed", "replicate_seeds", "road_seed",
           "speed_generator", "word"]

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


def road_seed(seed: int, roads: list[str], road: str) -> np.random.SeedSequence:
    """The child stream of ``road`` among the basis roads ``roads`` (names, in the basis's
    order) of master ``seed``: ``child_seeds(seed, len(roads))[roads.index(road)]``, so one
    road learned alone (a batch task) is seeded as in the whole basis."""
    return child_seeds(seed, len(roads))[list(roads).index(road)]


def calibration_seeds(seed: int, n: int) -> np.ndarray:
    """(n,) the seeds of a calibration's ``n`` episodes (episode ``j`` of road ``i`` is
    ``i * episodes + j``): the first ``n`` 32-bit state words of ``SeedSequence(seed)``, mod
    2**31 - 1."""
    return np.random.SeedSequence(int(seed)).generate_state(int(n)) % _TOP


def generator(seed: int | np.random.SeedSequence | None) -> np.random.Generator:
    """The generator of one stream: ``numpy.random.default_rng(seed)``. Functions take a
    generator, never a global state; this is where an integer seed becomes one."""
    return np.random.default_rng(seed)


def draw_seed(rng: np.random.Generator) -> int:
    """One seed in [0, 2**31 - 1) drawn from ``rng`` (SUMO's ``--seed`` of an episode)."""
    return int(rng.integers(_TOP))


def demo_seed(rng: np.random.Generator) -> int:
    """The seed of a simulator's expert demonstrations of a road: one draw in [0, 2**31) of
    the road's generator (``rng``)."""
    return int(rng.integers(2**31))


def episode_seeds(seed: int, n: int) -> np.ndarray:
    """(n,) int64 the seeds of episodes ``0..n-1`` of demonstrations seeded ``seed``: ``n``
    draws in [0, 2**31 - 1) of ``generator(seed)``."""
    return np.random.default_rng(seed).integers(0, _TOP, size=int(n))


def env_seed(seed: int) -> int:
    """The simulator's own reset seed of a drive seeded ``seed`` (its start lane and
    arrivals): one draw of the stream ``[seed, 1]``, independent of ``generator(seed)``, which
    draws the drive's actions."""
    return int(np.random.default_rng([int(seed), 1]).integers(_TOP))


def speed_generator(seed: int) -> np.random.Generator:
    """The generator of the traffic cars' desired speeds in an episode reset with ``seed``
    (the stream ``[seed, 17]``; :func:`lanegame.traffic.car_speed`)."""
    return np.random.default_rng([int(seed), 17])
