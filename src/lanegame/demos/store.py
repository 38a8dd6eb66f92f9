"""Demonstration sets on disk: a Minari dataset and a Parquet table of the same steps.

Layout of a set written into a directory ``DIR`` (``lanegame demos``, ``lanegame record``)::

    DIR/minari/<dataset_id>/data/     the Minari dataset (arrow storage): metadata.json and
                                      one directory per episode
    DIR/steps.parquet                 one row per step (Demonstrations.to_frame)
    DIR/manifest.json                 the run's configuration, versions and seed

``DIR/minari`` is a Minari datasets root: ``MINARI_DATASETS_PATH=DIR/minari`` makes
``minari.load_dataset(dataset_id)`` find the set, and copying ``DIR/minari/<dataset_id>``
into ``~/.minari/datasets`` installs it for every Minari user.

**The Minari dataset.** Observations and actions are those of ``lanegame/GridRoad-v0`` on the
set's road (``MultiDiscrete([L, N/D, D, D+1, ...])``, ``Discrete(3)``); the env spec names the
road (``gymnasium.make`` of it recovers the environment). Rewards are the thesis's evaluation
reward (the step's features summed, docs/model.md section 5). Every episode ends truncated (a
drive has no terminal state). ``infos`` follow Minari's convention, one entry per observation
(``T + 1``: entry 0 belongs to the reset, entry ``t + 1`` to step ``t``): ``features``, an
array ``(T + 1, k)`` in ``feature_names(L)`` order (the values of ``lanegame/GridRoad-v0``'s
``info["features"]`` dict; Minari 0.5's arrow storage does not read nested dicts back), zeros
for the reset. The step's lane is the next observation's, its terrain the feature of that lane,
its collision ``no_collision == -1``. The dataset's metadata holds, under ``lanegame``, the
road (name, source, lanes, rows, region length, terrain), the source of the set (policy,
backend, traffic, human, trajectory file, ego) and the seed.

**Writing** (:func:`lanegame.evaluation.files.write_demonstrations`; this module gives
the values: :func:`spaces`, :func:`env_spec`, :func:`minari_metadata`, :func:`episode_buffer`)
goes through Minari's storage API (``MinariStorage.new`` and
``update_episodes`` with whole-episode ``EpisodeBuffer`` objects). ``minari[create]``'s jax
is needed only by Minari's ``DataCollector``, which appends one step at a time; lanegame has
whole episodes as arrays, so reading and writing need ``minari`` and pyarrow only
(``pip install 'lanegame[demos]'``; docs/demonstrations.md has the measurements).
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UserError
from ..grid.space import COLLISION_VALUE, N_ACTIONS
from .format import FORMAT_VERSION, Demonstrations, observation_nvec

__all__ = ["MINARI_DIR", "NAMESPACE_FILE", "PARQUET", "dataset_id_for", "env_spec",
           "episode_buffer", "find_dataset", "load", "minari_metadata", "require_minari",
           "source_kind", "spaces"]

MINARI_DIR = "minari"
PARQUET = "steps.parquet"
DATA_FORMAT = "arrow"
NAMESPACE_FILE = "namespace_metadata.json"  # Minari's marker of a namespace directory


def require_minari(what: str):
    """The minari module, or a one-line :class:`UserError` naming ``what`` and the extra."""
    try:
        import minari
    except ImportError:
        raise UserError(f"{what}: demonstration sets need Minari (pip install "
                        f"'lanegame[demos]')") from None
    return minari


def _slug(text: str) -> str:
    """A Minari-safe name part (letters, digits, ``_`` and ``-``)."""
    s = re.sub(r"[^-\w]+", "_", str(text)).strip("_")
    return s or "road"


def dataset_id_for(road_name: str, kind: str) -> str:
    """The dataset id of a set: ``lanegame/<road>/<kind>-v0`` (Minari's
    ``namespace/name-vN``)."""
    return f"lanegame/{_slug(road_name)}/{_slug(kind)}-v0"


def spaces(lanes: int, rows: int, region_length: int):
    from gymnasium import spaces

    return (spaces.MultiDiscrete(observation_nvec(lanes, rows, region_length), dtype=np.int64),
            spaces.Discrete(N_ACTIONS))


def env_spec(demos: Demonstrations):
    """``lanegame/GridRoad-v0``'s spec with the set's road (its file, or the built-in's name)
    as ``road``, so that ``MinariDataset.recover_environment()`` drives the same road."""
    from dataclasses import replace

    import gymnasium as gym

    from ..envs import GRID_ROAD_ID, register_envs

    register_envs()
    spec = gym.spec(GRID_ROAD_ID)
    road = _road_source(demos) if os.path.isfile(demos.road_source) else demos.road
    return replace(spec, kwargs={**spec.kwargs, "road": road})


def episode_buffer(demos: Demonstrations, e: int):
    from minari.data_collector.episode_buffer import EpisodeBuffer

    sl = demos.episode_slice(e)
    T = sl.stop - sl.start
    obs = demos.episode_observations(e)
    feats = demos.features[sl]
    # only the features: Minari 0.5's arrow reader stacks every info value one by one (half a
    # minute per million scalars), and the lane, terrain and collision of a step follow from
    # the observations and the features; nested dicts do not read back, hence one array
    infos = {"features": np.vstack([np.zeros((1, demos.lanes + 1)), feats])}
    rewards = feats.sum(axis=1)
    trunc = np.zeros(T, dtype=bool)
    trunc[-1:] = True
    return EpisodeBuffer(id=e, seed=None, observations=obs, actions=demos.action[sl].copy(),
                         rewards=rewards.tolist(), terminations=[False] * T,
                         truncations=trunc.tolist(), infos=infos)


def _road_source(demos: Demonstrations) -> str:
    """The road's file as an absolute path (a set is read from anywhere), else its name."""
    src = demos.road_source
    return os.path.abspath(src) if os.path.isfile(src) else src


def _lanegame_meta(demos: Demonstrations) -> dict:
    return {"format_version": FORMAT_VERSION, "road": demos.road,
            "road_source": _road_source(demos), "lanes": demos.lanes, "rows": demos.rows,
            "region_length": demos.region_length, "terrain": demos.terrain.tolist(),
            "features": list(demos.feature_names), "source": demos.source, "seed": demos.seed,
            "meta": demos.meta}


def source_kind(demos: Demonstrations) -> str:
    """The kind of the set's source (its policy, else its kind), which names the dataset."""
    return str(demos.source.get("policy") or demos.source.get("kind") or "demos")


def minari_metadata(demos: Demonstrations, dataset_id: str, kind: str,
                    description: str | None, minari_version: str) -> dict:
    """The Minari dataset's metadata (the module docstring): its id, the source's kind, the
    description (default :meth:`Demonstrations.describe`) and, under ``lanegame``, the road
    and the source."""
    return {
        "dataset_id": dataset_id,
        "algorithm_name": kind,
        "author": {"lanegame"},
        "code_permalink": "https://github.com/lanegame/lanegame",
        "description": description or demos.describe(),
        "minari_version": minari_version,
        "lanegame": _lanegame_meta(demos),
    }


# -- reading -------------------------------------------------------------------------------------
def find_dataset(path: str | os.PathLike) -> Path:
    """The Minari ``data`` directory of a set named by ``path``: a directory written by
    ``lanegame demos`` / ``record`` (its ``minari/`` root must hold exactly one dataset), a
    dataset directory or its ``data`` directory, or a Minari dataset id in Minari's local
    root (``MINARI_DATASETS_PATH``, default ``~/.minari/datasets``). A :class:`UserError`
    naming ``path`` otherwise."""
    p = Path(path)
    if p.is_dir():
        for cand in (p, p / "data"):
            if (cand / "metadata.json").is_file():
                return cand
        root = p / MINARI_DIR
        found = sorted(m.parent for m in root.glob("**/data/metadata.json")) \
            if root.is_dir() else []
        if len(found) == 1:
            return found[0]
        if len(found) > 1:
            names = ", ".join(str(f.parent.relative_to(root)) for f in found)
            raise UserError(f"{path}: holds {len(found)} datasets ({names}); name one")
        raise UserError(f"{path}: not a demonstration set (no Minari dataset in it)")
    if not re.fullmatch(r"[-\w/]+-v\d+", str(path)):
        raise UserError(f"{path}: no such directory, and not a Minari dataset id "
                        f"(namespace/name-vN)")
    minari = require_minari(str(path))
    from minari.storage.datasets_root_dir import get_dataset_path

    data = Path(get_dataset_path(str(path))) / "data"
    if not (data / "metadata.json").is_file():
        local = minari.storage.datasets_root_dir.get_dataset_path()
        raise UserError(f"{path}: no such directory, and no Minari dataset of that id in "
                        f"{local}")
    return data


def _minari_episodes(ds, data: Path):
    """``(id, observations, actions, features)`` of every episode, by Minari's reader (an
    episode it cannot read: a :class:`UserError` naming the set)."""
    episodes = iter(ds.iterate_episodes())
    for e in range(ds.total_episodes):
        try:
            ep = next(episodes)
        except StopIteration:
            return
        except PermissionError:
            raise
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise UserError(f"{data}: episode {e}: unreadable ({_first_line(exc)}); the set "
                            f"is damaged") from None
        feats = (ep.infos or {}).get("features")
        yield (ep.id, ep.observations, np.asarray(ep.actions, dtype=np.int64).reshape(-1),
               None if feats is None else np.asarray(feats, dtype=np.float64))


def _fixed_list(column, width: int, dtype) -> np.ndarray:
    """A pyarrow ``FixedSizeList`` column -> (rows, width) array, without a copy per row."""
    import pyarrow as pa

    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    return np.asarray(arr.flatten().to_numpy(zero_copy_only=False), dtype=dtype).reshape(
        -1, width)


def _arrow_episodes(data: Path, raw: dict, total: int):
    """:func:`_minari_episodes` for Minari's arrow storage, column by column: Minari 0.5's own
    reader stacks the observations and infos row by row (a minute and a half for 500
    episodes of 2,500 steps); this reads the same files (one directory per episode id, the
    last row of the actions padding, ``infos`` a struct) as whole columns. Minari's reader is
    the reference: ``tests/demos`` checks both give the same arrays."""
    import pyarrow as pa
    import pyarrow.dataset as pds
    from minari.serialization import deserialize_space

    obs_space = deserialize_space(raw["observation_space"])
    width = int(np.prod(obs_space.shape))
    for ep_id in range(total):
        folder = data / str(ep_id)
        if not folder.is_dir():
            raise UserError(f"{folder}: missing: the set's metadata.json lists {total} "
                            f"episodes, and episode {ep_id}'s directory is not there (a "
                            f"damaged or partly copied set)")
        try:
            table = pds.dataset(str(folder), format="arrow",
                                ignore_prefixes=["_", ".", "metadata.json"]).to_table()
            obs = _fixed_list(table.column("observations"), width, np.int64)
            actions = np.asarray(table.column("actions").to_numpy(), dtype=np.int64)[:-1]
            feats = None
            if "infos" in table.column_names:
                infos = table.column("infos").combine_chunks()
                names = [f.name for f in infos.type]
                if "features" in names:
                    col = infos.field(names.index("features"))
                    feats = _fixed_list(col, col.type.list_size, np.float64)
        except PermissionError:
            raise
        except (pa.ArrowException, OSError, KeyError, ValueError, TypeError) as exc:
            raise UserError(f"{_episode_file(folder)}: episode {ep_id}: unreadable "
                            f"({_first_line(exc)}); the set is damaged (a file truncated or "
                            f"overwritten)") from None
        yield ep_id, obs, actions, feats


def _episode_file(folder: Path) -> Path:
    """The arrow file of an episode directory (``part-0.arrow``), else the directory."""
    files = sorted(folder.glob("*.arrow"))
    return files[0] if len(files) == 1 else folder


def _first_line(exc: BaseException) -> str:
    """An exception's message in one line: pyarrow's reason without its preamble and its
    repetitions of the path (``Error creating dataset. Could not read schema from '...':
    ... '...': Not an Arrow file`` -> ``Not an Arrow file``)."""
    text = (str(exc).splitlines() or [""])[0].strip()
    text = re.split(r"'[^']*': ", text)[-1].strip()
    return text or type(exc).__name__


def load(path: str | os.PathLike) -> Demonstrations:
    """Read a demonstration set (:func:`find_dataset` names what ``path`` may be) into
    :class:`Demonstrations`. Needs ``minari``; a set written by another tool is read when its
    observations are ``lanegame/GridRoad-v0``'s and its metadata names the road
    (``lanegame`` key). Problems are one :class:`UserError` line naming the set."""
    require_minari(str(path))
    from minari import MinariDataset

    data = find_dataset(path)
    try:
        ds = MinariDataset(data)
    except (ValueError, OSError, KeyError, json.JSONDecodeError) as exc:
        raise UserError(f"{data}: not a readable Minari dataset ({exc})") from None
    raw = json.loads((data / "metadata.json").read_text())
    meta = raw.get("lanegame")
    if not isinstance(meta, dict):
        raise UserError(f"{data}: metadata.json: no 'lanegame' entry naming the road (not a "
                        f"lanegame demonstration set)")
    try:
        L, N, D = int(meta["lanes"]), int(meta["rows"]), int(meta["region_length"])
        terrain = np.asarray(meta["terrain"], dtype=np.float64).reshape(N, L)
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{data}: metadata.json: lanegame: incomplete road description "
                        f"({exc})") from None
    nvec = getattr(ds.observation_space, "nvec", None)
    want = observation_nvec(L, N, D)
    if nvec is None or np.asarray(nvec).shape != want.shape or np.any(nvec != want):
        raise UserError(f"{data}: observation space {ds.observation_space} is not "
                        f"lanegame/GridRoad-v0's for {L} lanes, {N} rows and region length "
                        f"{D} (MultiDiscrete({want.tolist()}))")
    parts: dict[str, list] = {k: [] for k in ("episode", "step", "lane", "row", "cars",
                                              "action", "features", "collision")}
    finals: dict[str, list] = {"lane": [], "row": [], "cars": []}
    episodes = _arrow_episodes(data, raw, ds.total_episodes) \
        if raw.get("data_format") == DATA_FORMAT else _minari_episodes(ds, data)
    for e, (ep_id, obs, actions, feats) in enumerate(episodes):
        obs = np.asarray(obs, dtype=np.int64).reshape(-1, 3 + L)
        T = actions.shape[0]
        if obs.shape[0] != T + 1:
            raise UserError(f"{data}: episode {ep_id}: {obs.shape[0]} observations for {T} "
                            f"actions (expected {T + 1})")
        if feats is None or feats.shape != (T + 1, L + 1):
            raise UserError(f"{data}: episode {ep_id}: infos: no 'features' array of shape "
                            f"{(T + 1, L + 1)} (the per-step features)")
        rows = obs[:, 1] * D + obs[:, 2]
        parts["episode"].append(np.full(T, e, dtype=np.int64))
        parts["step"].append(np.arange(T, dtype=np.int64))
        parts["lane"].append(obs[:T, 0])
        parts["row"].append(rows[:T])
        parts["cars"].append(obs[:T, 3:])
        parts["action"].append(actions)
        parts["features"].append(feats[1:])
        parts["collision"].append(feats[1:, L] == COLLISION_VALUE)
        finals["lane"].append(int(obs[T, 0]))
        finals["row"].append(int(rows[T]))
        finals["cars"].append(obs[T, 3:])
    empty: dict[str, Any] = {"cars": np.zeros((0, L), dtype=np.int64),
                             "features": np.zeros((0, L + 1)),
                             "collision": np.zeros(0, dtype=bool)}
    cat = {k: np.concatenate(v) if v else empty.get(k, np.zeros(0, dtype=np.int64))
           for k, v in parts.items()}
    return Demonstrations(
        road=str(meta.get("road", "")), road_source=str(meta.get("road_source", "")),
        lanes=L, rows=N, region_length=D, terrain=terrain,
        final_lane=np.asarray(finals["lane"], dtype=np.int64),
        final_row=np.asarray(finals["row"], dtype=np.int64),
        final_cars=np.asarray(finals["cars"], dtype=np.int64).reshape(-1, L),
        source=dict(meta.get("source") or {}), seed=meta.get("seed"),
        meta={"dataset_id": raw.get("dataset_id"), "path": str(data),
              **(meta.get("meta") or {})}, **cat)
