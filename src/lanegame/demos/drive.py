"""Drive a policy on a backend into a demonstration set (``lanegame demos ROAD``).

The defaults and the seeding are ``lanegame basis``'s own demonstrations
(:func:`lanegame.pipeline.basis.demonstrations`): 500 episodes of 2,500 steps, and for road
``i`` of a run with master seed ``s`` the generator ``default_rng(SeedSequence(s).spawn(n)[i])``
(a child's stream depends only on its index, so a one-road run uses child 0). On the grid the
set's episodes are then exactly the ones ``lanegame basis ROAD --seed s`` drives, and
``lanegame basis ROAD --demos SET`` sees the same ``mu_E`` bit for bit.

Each episode is driven for ``steps + 1`` decisions and the last decision's state is kept as
the episode's final observation (Minari stores ``T + 1`` observations): the simulator's draws
of the first ``steps`` steps do not depend on the extra one, so the demonstrations are
unchanged by it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import seeds as seedlib
from ..adapters.registry import backend_names, get_backend
from ..errors import SettingError, UserError
from ..grid.model import GAMMA
from ..grid.simulator import Records, expert_policy, simulate_road
from ..grid.space import Policy, car_space, uniform_policy
from ..road import Road
from ..traffic import DEFAULT_TRAFFIC, Traffic
from .format import Demonstrations

__all__ = ["DEMO_BACKENDS", "DriveConfig", "drive_demos", "episode_seeds", "resolve_policy"]

DEMO_BACKENDS = backend_names("drive")
BUILTIN_POLICIES = ("expert", "random")


@dataclass(frozen=True)
class DriveConfig:
    """Settings of ``lanegame demos ROAD``.

    policy: "expert" (thesis 4.3.1), "random" (4.3.2) or a policy file (.npz, as ``lanegame
        basis`` writes)
    backend: grid, highway or sumo
    traffic: the simulator's traffic mode (lanegame.traffic; grid: its own)
    episodes: episodes [1] (basis: 500)
    steps: decisions per episode [steps] (basis: 2,500)
    seed: master seed (the road is child 0 of ``SeedSequence(seed)``, as in a one-road
        ``lanegame basis``)
    """

    policy: str = "expert"
    backend: str = "grid"
    traffic: Traffic = DEFAULT_TRAFFIC
    episodes: int = 500
    steps: int = 2500
    seed: int = 0


def resolve_policy(road: Road, name: str) -> Policy:
    """The policy ``name`` on ``road``: the expert, the random policy, or a policy file whose
    table fits the road (one-line :class:`SettingError` of ``policy`` otherwise)."""
    if name == "expert":
        return expert_policy(road.terrain, road.region_length)
    if name == "random":
        return uniform_policy(road.lanes, 1, car_space(road.lanes, road.region_length).size)
    path = Path(name)
    if not path.is_file():
        raise SettingError("policy", f"{name}: not expert, random or an existing policy file")
    try:
        policy = Policy.load(path)
    except (ValueError, OSError) as exc:
        raise SettingError("policy", f"{name}: {exc}") from None
    from ..adapters.base import check_policy

    try:
        check_policy(road, policy)
    except UserError as exc:
        raise SettingError("policy", f"{name}: {exc}") from None
    return policy


def episode_seeds(seed: int, episodes: int) -> np.ndarray:
    """(episodes,) the per-episode seeds of a simulator's demonstrations with master seed
    ``seed``: the seed ``lanegame basis`` hands a simulator's adapter (one draw of the
    road's generator, child 0 of ``SeedSequence(seed)``), expanded as
    :func:`lanegame.adapters.base.episode_features` expands it."""
    return seedlib.episode_seeds(seedlib.demo_seed(_road_generator(seed)), episodes)


def _road_generator(seed: int) -> np.random.Generator:
    """The generator of the set's road: child 0 of master ``seed`` (a one-road basis run)."""
    return seedlib.generator(seedlib.child_seeds(seed, 1)[0])


def _policy_kind(name: str) -> str:
    return name if name in BUILTIN_POLICIES else Path(name).stem


def drive_demos(road: Road, cfg: DriveConfig, progress: bool = False) -> Demonstrations:
    """Drive ``cfg.policy`` on ``road`` with ``cfg.backend`` for ``cfg.episodes`` episodes of
    ``cfg.steps`` steps; returns the set (seeding: module docstring)."""
    for setting in ("episodes", "steps"):
        if getattr(cfg, setting) < 1:
            raise SettingError(setting, f"{getattr(cfg, setting)}: must be at least 1")
    backend = get_backend(cfg.backend, "backend", "drive")
    policy = resolve_policy(road, cfg.policy)
    rng = _road_generator(cfg.seed)
    source = {"kind": "policy", "policy": _policy_kind(cfg.policy),
              "policy_file": None if cfg.policy in BUILTIN_POLICIES else str(cfg.policy),
              "backend": cfg.backend, "traffic": cfg.traffic.spec() if cfg.backend != "grid"
              else "grid", "human": False, "trajectory": None}
    T = int(cfg.steps)
    if backend.module is None:  # the grid: one batch, as basis drives it
        drive = simulate_road(road, policy, cfg.episodes, T + 1, rng, GAMMA, record=True,
                              progress=progress)
        assert drive.records is not None
        return Demonstrations.from_records(road, drive.records, T, source, cfg.seed)
    # a simulator: the seeds basis's --demos-from draws (Adapter.demo_features), one session
    options = None if cfg.traffic == DEFAULT_TRAFFIC else backend.options(cfg.traffic)
    adapter = backend.load().ADAPTER
    seeds = episode_seeds(cfg.seed, cfg.episodes)
    session = adapter.session(road, options)
    parts: list[Records] = []
    try:
        iterator: Iterable[int] = range(int(cfg.episodes))
        if progress:
            from tqdm import tqdm

            iterator = tqdm(iterator, desc=f"{cfg.backend} demos", unit="episode", leave=False)
        for e in iterator:
            parts.append(adapter.drive_records(road, policy, T + 1, int(seeds[e]), options,
                                               session=session))
    finally:
        adapter.close_session(session)
    records = Records(**{f: np.concatenate([getattr(r, f) for r in parts], axis=1)
                         for f in Records.__dataclass_fields__})
    return Demonstrations.from_records(road, records, T, source, cfg.seed,
                                       {"episode_seeds": seeds.tolist()})
