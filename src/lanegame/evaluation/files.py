"""The writer of the files beside the steps' run directories (those are
:mod:`lanegame.evaluation.runs`, :mod:`lanegame.evaluation.basis_runs` and
:mod:`lanegame.evaluation.batch_runs`, which write their policies here): policy files,
demonstration sets, rendered frames, the manifests of ``lanegame demos``, ``record`` and
``sumo-net``, copied example files and the crash log.

The layers below produce values (a policy's arrays, a task's rows, a set's steps, a drive's
images); this module turns them into bytes and writes them through :mod:`lanegame.runio`'s
atomic helpers, so that a reader (or a resumed run) never sees a half-written file and a file
gets the mode ``open`` would give it. One exception is stated in
:mod:`lanegame.adapters.sumo_common`: the network and trace files SUMO itself reads are
written there, for the simulator (``docs/architecture.md``, "Pipeline computes, evaluation
writes").

This module imports only the standard library and :mod:`lanegame.runio` when it is imported
(the crash log is written by it when anything else may be broken); the rest is imported where
it is used.
"""

from __future__ import annotations

import io
import os
import re
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import EnvironmentFault, UserError
from ..runio import atomic_write_bytes, atomic_write_text, npz_bytes, write_manifest

if TYPE_CHECKING:
    import numpy as np

    # by its module: two classes are named Demonstrations (a set, and the learners' input)
    from ..demos import format as demo_format
    from ..grid.space import Policy

__all__ = ["copy_files", "write_crash_log", "write_demonstration_run", "write_demonstrations",
           "write_frames", "write_policy", "write_sumo_net_manifest"]


# -- policies ------------------------------------------------------------------------------------
def write_policy(policy: Policy, path: str | os.PathLike, **extra: Any) -> None:
    """``policy`` as the ``.npz`` file :meth:`lanegame.grid.space.Policy.load` reads: its
    arrays (:meth:`~lanegame.grid.space.Policy.arrays`; ``extra`` joins its metadata), at
    zlib level 1 (:func:`lanegame.runio.npz_bytes`)."""
    atomic_write_bytes(path, npz_bytes(**policy.arrays(**extra)))


# -- demonstration sets --------------------------------------------------------------------------
def write_demonstrations(demos: demo_format.Demonstrations, out_dir: str | os.PathLike,
                         dataset_id: str | None = None, description: str | None = None) -> str:
    """Write ``demos`` into ``out_dir`` (the layout of :mod:`lanegame.demos.store`): the
    Minari dataset ``out_dir/minari/<dataset_id>``, written by Minari's storage API, and
    ``out_dir/steps.parquet``. ``dataset_id`` defaults to
    :func:`lanegame.demos.store.dataset_id_for` the road and the source's kind. Returns the
    id.

    Write into a run's staging directory (:func:`lanegame.runio.run_directory`): the set
    appears only when the run completes. A write the disk refuses is one
    :class:`EnvironmentFault` line naming the file being written."""
    from ..demos import store

    minari = store.require_minari(str(out_dir))
    from minari.dataset.minari_storage import MinariStorage

    # absolute: pyarrow's partitioned writer joins a relative base directory twice
    # (DIR/minari/.../data/DIR/minari/.../data/0)
    out = Path(os.path.abspath(out_dir))
    kind = store.source_kind(demos)
    dataset_id = dataset_id or store.dataset_id_for(demos.road, kind)
    minari.dataset.minari_dataset.parse_dataset_id(dataset_id)  # ValueError when malformed
    root = out / store.MINARI_DIR
    data = root / dataset_id / "data"
    if data.exists():
        raise UserError(f"{data}: a dataset is already there")
    where = data / "metadata.json"  # the file being written, named when the disk refuses
    try:
        data.parent.mkdir(parents=True, exist_ok=False)
        parts = dataset_id.split("/")[:-1]  # the namespaces, outermost first
        for i in range(1, len(parts) + 1):
            marker = root.joinpath(*parts[:i]) / store.NAMESPACE_FILE
            if not marker.exists():
                where = marker
                atomic_write_text(marker, "{}")
        where = data / "metadata.json"
        obs_space, act_space = store.spaces(demos.lanes, demos.rows, demos.region_length)
        storage = MinariStorage.new(data, observation_space=obs_space, action_space=act_space,
                                    env_spec=store.env_spec(demos),
                                    data_format=store.DATA_FORMAT, jpeg_encoding=False)
        storage.update_metadata(store.minari_metadata(demos, dataset_id, kind, description,
                                                      minari.__version__))
        # Minari 0.5.4 walks the whole directory for the dataset size after every episode
        # (quadratic: minutes for 500 episodes); the size is computed once, at the end
        storage.get_size = lambda: 0.0

        def episodes():
            nonlocal where
            for e in range(demos.n_episodes):
                where = data / str(e) / "part-0.arrow"
                yield store.episode_buffer(demos, e)
            where = data / "metadata.json"

        storage.update_episodes(episodes())
        del storage.get_size
        storage.update_metadata({"dataset_size": storage.get_size()})
        where = out / store.PARQUET
        buf = io.BytesIO()
        demos.to_frame().to_parquet(buf, index=False)
        atomic_write_bytes(out / store.PARQUET, buf.getvalue())
    except OSError as exc:
        if exc.filename is not None:  # the OS named it
            raise
        # pyarrow's and json's write errors name no file: the one being written
        raise EnvironmentFault(f"{where}: cannot write ({_os_problem(exc)})") from None
    return dataset_id


def _os_problem(exc: OSError) -> str:
    """The reason of an :class:`OSError`: the errno pyarrow embeds in its message (``Error
    writing bytes to file. Detail: [errno 28] No space left on device``) as the system
    words it, else its ``strerror``, else the message."""
    m = re.search(r"\[errno (\d+)\]", str(exc))
    if m:
        return os.strerror(int(m.group(1)))
    if exc.strerror:
        return str(exc.strerror)
    return (str(exc).splitlines() or [type(exc).__name__])[0]


def write_demonstration_run(demos: demo_format.Demonstrations, out: Path, command: str,
                            config: Any, seed: int | None, started: float,
                            extra: dict | None = None) -> str:
    """The run directory of ``lanegame demos`` or ``record`` (``command``): the set
    (:func:`write_demonstrations`) and ``manifest.json`` (``config``, ``seed``, ``started`` a
    ``time.time()``; the road, the set's place, its size and source, then ``extra``). Returns
    the dataset id."""
    from ..demos import store

    dataset_id = write_demonstrations(demos, out)
    write_manifest(out, command, config, seed, started, {
        "road": demos.road, "road_source": demos.road_source, "dataset_id": dataset_id,
        "dataset": f"{store.MINARI_DIR}/{dataset_id}", "steps_table": store.PARQUET,
        "episodes": demos.n_episodes, "steps": demos.n_steps, "source": demos.source,
        **(extra or {})})
    return dataset_id


# -- rendered frames -----------------------------------------------------------------------------
def write_frames(out_dir: str | os.PathLike, frames: Iterable[tuple[int, np.ndarray]]
                 ) -> list[Path]:
    """``frames`` (``(step, RGB image)`` pairs, as
    :func:`lanegame.adapters.highway.drive_frames` renders them) as
    ``out_dir/frame_<step>.png`` (``out_dir`` created if missing; existing frames of the same
    names are replaced atomically). Returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for t, img in frames:
        buf = io.BytesIO()
        plt.imsave(buf, img, format="png")
        p = out / f"frame_{t:05d}.png"
        atomic_write_bytes(p, buf.getvalue())
        paths.append(p)
    return paths


# -- the command line's other files --------------------------------------------------------------
def write_sumo_net_manifest(out: Path, road_name: str, geometry: dict, net: Path,
                            started: float) -> Path:
    """The manifest of ``lanegame sumo-net`` (the network itself is SUMO's file, written by
    :func:`lanegame.adapters.sumo.write_road_net`): the road, the geometry, the network's
    name."""
    return write_manifest(out, "sumo-net", {"road": road_name, "geometry": geometry}, None,
                          started, {"net": net.name})


def copy_files(pairs: Iterable[tuple[Path, Path]]) -> list[Path]:
    """Copy each ``(source, target)`` file's bytes to ``target`` (its directories created),
    as ``lanegame examples --copy`` copies the shipped examples. Returns the targets."""
    written = []
    for src, target in pairs:
        atomic_write_bytes(target, Path(src).read_bytes())
        written.append(target)
    return written


def write_crash_log(text: str, name: str, places: Iterable[str]) -> str | None:
    """``text`` (an internal error's traceback) as the file ``name`` in the first of
    ``places`` (directories, created if missing) that takes it. Returns its path, or None
    when none does: the crash is reported either way."""
    for place in places:
        path = os.path.join(place, name)
        try:
            os.makedirs(place, exist_ok=True)
            atomic_write_text(path, text)
        except (OSError, EnvironmentFault):
            continue
        return path
    return None
