"""Run directories: the one rule every command follows, atomic writes and the manifest.

**The run-directory rule.** A run owns its output directory (``--out``):

* a new or empty directory is used;
* a directory holding a previous run is refused with one line, unless the user asks for
  ``--resume`` (commands that can continue a run) or ``--overwrite`` (the new run replaces the
  old one as a whole, and only when it completes; a directory that is not a lanegame run is
  never replaced);
* results are written into a staging directory beside it, ``DIR.incomplete/``, marked by an
  ``INCOMPLETE`` file, and moved into place when the run completes. A failed or interrupted
  run leaves nothing, or (commands with ``--resume``, when something was finished) the
  marked ``DIR.incomplete/`` that ``--resume`` finishes;
* ``--out ""`` is an error (an unset shell variable must not write into the current
  directory).

:func:`run_directory` is that rule; every command calls it once per output directory.

Every run writes ``manifest.json`` with its configuration, seed, package versions and timings
so that any table can be traced back to what produced it. Files are written atomically (a
temporary file and a rename) with the mode the umask gives, as ``open`` would.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import pickle
import platform
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

from .errors import EnvironmentFault, SettingError, UserError, os_error_message

_VERSIONED = (
    "lanegame", "numpy", "scipy", "pandas", "matplotlib", "pyarrow",
    "gymnasium", "highway-env", "libsumo", "sumolib", "eclipse-sumo", "dask", "distributed",
)

#: the staging directory of ``DIR`` is ``DIR`` + this suffix
STAGING_SUFFIX = ".incomplete"
#: the file that marks a staging directory (and says how to finish or discard it)
INCOMPLETE = "INCOMPLETE"
#: written into every run directory, so that ``--overwrite`` recognises a run it may replace
RUN_MARKER = ".lanegame-run"
# files that mark a directory written by lanegame before RUN_MARKER existed
_OLD_MARKERS = ("manifest.json", "ledger.sqlite")
_umask_lock = threading.Lock()


#: How a kept unfinished run is said (the note an interruption carries to the command line).
KEPT = "the unfinished run is kept in"


def _umask() -> int:
    """The process's umask (read by setting and restoring it, under a lock)."""
    with _umask_lock:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def check_out_path(path: str | os.PathLike | None, setting: str = "out") -> Path:
    """``path`` as a :class:`Path` after the checks that need no writing: not empty, not an
    existing file, no ancestor that is a file. Raises :class:`SettingError` of ``setting``
    (the config field that gave the path: ``out``, ``render``, ``png``)."""
    if path is None or not str(path).strip():
        raise SettingError(setting, "empty path (give a directory; is a shell variable unset?)")
    out = Path(path)
    if out.name in ("", ".", ".."):  # ".", "..", "/": the staging directory needs a name
        out = out.resolve()
    if not out.name:  # "/" (or "//"): no name to stage beside, and never a run's own place
        raise SettingError(setting, "the root directory; give a directory of its own for the "
                                    "run", out)
    if out.is_symlink() and not out.exists():  # found now, not at the final rename
        raise SettingError(setting, f"a symbolic link to {os.readlink(out)}, which does not "
                                    f"exist (remove the link or create its target)", out)
    if out.exists() and not out.is_dir():
        raise SettingError(setting, "is an existing file, not a directory", out)
    for parent in out.parents:  # nearest first; the first that exists must be a directory
        if parent.exists():
            if not parent.is_dir():
                raise SettingError(setting, f"{parent} is a file, not a directory", out)
            break
    return out


def _mkdirs(path: Path, shown: Path | None = None) -> list[Path]:
    """Create ``path`` and its missing ancestors; returns those created, deepest last.
    An :class:`OSError` (permissions, read-only or full file system) becomes an
    :class:`EnvironmentFault` naming ``shown`` (the path the user gave)."""
    missing = [p for p in (path, *path.parents) if not p.exists()][::-1]
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise EnvironmentFault(f"{shown or path}: cannot create the directory "
                               f"({exc.strerror or type(exc).__name__})") from None
    return missing


def prepare_output_dir(path: str | os.PathLike, setting: str = "out") -> Path:
    """Create ``path`` as a directory (an existing one is used as it is). For directories
    inside a run; a command's own output directory goes through :func:`run_directory`.
    ``setting``: the config field that gave the path (:func:`check_out_path`)."""
    out = check_out_path(path, setting)
    _mkdirs(out, out)
    return out


def is_run(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a directory written by lanegame (a run, complete or not)."""
    p = Path(path)
    return p.is_dir() and any((p / m).exists() for m in (RUN_MARKER, INCOMPLETE, *_OLD_MARKERS))


def staging_dir(path: str | os.PathLike) -> Path:
    """The staging directory of run directory ``path``: ``path.incomplete`` beside it."""
    p = Path(path)
    return p.with_name(p.name + STAGING_SUFFIX)


class RunComplete(Exception):
    """``--resume`` on a run that is complete: nothing to finish, nothing changed. Not an
    error (the run the user asked for exists): the command line prints the message and exits
    with status 0."""


@dataclasses.dataclass(frozen=True)
class RunDir:
    """A run directory in use. ``staging`` is where the run writes (``path`` + ``.incomplete``);
    ``path`` is where it appears when complete; ``resumed``: the staging directory holds the
    previous run's files (``--resume``)."""

    path: Path
    staging: Path
    resumed: bool


def _remove(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)


def _has_results(staging: Path) -> bool:
    return staging.is_dir() and any(p.name not in (INCOMPLETE, RUN_MARKER)
                                    for p in staging.iterdir())


def _rebase_manifests(staging: Path, out: Path) -> None:
    """Manifests written inside the run name paths in its staging directory (a nested run's
    ``basis_dir``, say); make them name the place the run is moved to."""
    pairs = [(str(staging.resolve()), str(out.resolve().parent / out.name)),
             (str(staging), str(out))]
    for path in staging.rglob("manifest.json"):
        text = original = path.read_text()
        for old, new in pairs:
            text = text.replace(json.dumps(old)[1:-1], json.dumps(new)[1:-1])
        if text != original:
            atomic_write_text(path, text)


def _move_into_place(staging: Path, out: Path) -> None:
    """Move the finished ``staging`` to ``out``: one rename when ``out`` does not exist.
    An existing ``out`` (empty, or a previous run replaced by ``--overwrite``) keeps its own
    directory, which may be a mount point or a shell's working directory: the previous run's
    entries are moved aside first (and removed after), then the new run's entries are moved
    in, each by a rename."""
    if not out.exists():
        os.rename(staging, out)
        return
    old = None
    if any(out.iterdir()):
        old = out.with_name(f".{out.name}.replaced-{os.getpid()}")
        old.mkdir()
        for child in list(out.iterdir()):
            os.rename(child, old / child.name)
    for child in list(staging.iterdir()):
        os.rename(child, out / child.name)
    staging.rmdir()
    if old is not None:
        _remove(old)


def _live_writer(staging: Path) -> int | None:
    """The pid of a process on this machine still writing ``staging`` (from its run marker),
    or None when the run is dead (interrupted, killed) or the marker unreadable."""
    try:
        marker = json.loads((staging / RUN_MARKER).read_text())
        pid, host = int(marker["pid"]), marker.get("host")
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if host != platform.node() or pid == os.getpid():
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except OSError:
        return pid  # exists, owned by another user
    return pid


def _run_command(path: Path) -> str | None:
    """The command that wrote the run in ``path`` (its run marker, else its manifest), or
    None when unknown."""
    for name in (RUN_MARKER, "manifest.json"):
        try:
            command = json.loads((path / name).read_text()).get("command")
        except (OSError, ValueError, AttributeError):
            continue
        if isinstance(command, str):
            return command
    return None


def _check_run_dir(out: Path, staging: Path, command: str, setting: str, overwrite: bool,
                   resume: bool | None, unfinished: Callable[[Path], bool] | None
                   ) -> tuple[bool, bool]:
    """Every check of :func:`run_directory` before anything is created: ``(resumed,
    previous)``, whether the staging directory is continued and whether ``out`` holds a
    previous run. Refusals are one-line :class:`SettingError` of ``setting``;
    :class:`RunComplete` for ``--resume`` on a complete run."""
    can_resume = resume is not None
    if resume and overwrite:
        raise SettingError(setting, "`resume` and `overwrite` exclude each other")
    again = ("use `resume` to finish it or `overwrite` to start again" if can_resume
             else "use `overwrite` to start again (or remove it)")
    resumed = False
    if staging.exists():
        writer = _live_writer(staging)
        if writer is not None:
            raise SettingError(setting, f"a running lanegame (pid {writer}) is writing "
                                        f"{staging}; wait for it or stop it first", out)
        if not (staging / INCOMPLETE).is_file():
            raise UserError(f"{staging}: in the way of {out}'s staging directory and not a "
                            f"lanegame run; move it")
        if resume:
            resumed = True
        elif overwrite:
            pass  # removed below, once every check has passed
        else:
            raise SettingError(setting, f"an unfinished run is in {staging}; {again}", out)
    previous = out.is_dir() and any(out.iterdir())
    if resume:  # --resume continues a run of this command only
        other = _run_command(staging if resumed else out)
        if other is not None and other != command:
            where = staging if resumed else out
            raise SettingError(setting, f"holds a `lanegame {other}` run, not a "
                                        f"`lanegame {command}` run; `resume` cannot finish it "
                                        f"(choose another directory)", where)
    if (previous and resume and not resumed and is_run(out)
            and not (out / INCOMPLETE).exists()
            and not (unfinished is not None and unfinished(out))):
        raise RunComplete(f"{out}: the run is complete: `resume` has nothing to finish and "
                          f"changed nothing (`overwrite` runs it again)")
    if previous and not resumed:
        if not is_run(out):
            raise SettingError(setting, "not empty and not a lanegame run; nothing is "
                                        "replaced (choose a new or empty directory)", out)
        if not (resume or overwrite):
            hint = ("use `resume` to continue it or `overwrite` to replace it" if can_resume
                    else "use `overwrite` to replace it")
            raise SettingError(setting, f"holds a previous run; {hint}, or choose another "
                                        f"directory", out)
    return resumed, previous


@contextlib.contextmanager
def run_directory(path: str | os.PathLike | None, command: str, *, setting: str = "out",
                  overwrite: bool = False, resume: bool | None = None,
                  unfinished: Callable[[Path], bool] | None = None) -> Iterator[RunDir]:
    """The run-directory rule (module docstring) for one output directory.

    ``resume`` is None for a command without ``--resume``; True/False is the user's choice.
    ``--resume`` on a complete run raises :class:`RunComplete` and changes nothing, unless
    ``unfinished(path)`` says the complete run still has work to redo (a batch's failed
    tasks).
    Yields a :class:`RunDir`; write into its ``staging``. All checks happen before anything
    is created, so refused input leaves the file system as it was. On success the staging
    directory becomes ``path``; on an exception (Ctrl-C included) it is removed, or kept as
    a marked incomplete run when the command can resume and something was finished.
    """
    out = check_out_path(path, setting)
    staging = staging_dir(out)
    can_resume = resume is not None
    resumed, previous = _check_run_dir(out, staging, command, setting, overwrite, resume,
                                       unfinished)
    created: list[Path] = []
    try:
        if staging.exists() and overwrite:
            _remove(staging)
        if previous and resume and not resumed:
            os.rename(out, staging)  # continue the complete run in place of the staging dir
            resumed = True
        created = _mkdirs(staging, out)
        marker = {"command": command, "argv": sys.argv, "pid": os.getpid(), "host": platform.node(),
                  "started": time.strftime("%Y-%m-%dT%H:%M:%S")}
        atomic_write_text(staging / RUN_MARKER, json.dumps(marker) + "\n")
        finish = (f"`lanegame {command} ... --resume --out {out}` finishes it" if can_resume
                  else f"`lanegame {command} ... --overwrite --out {out}` starts it again")
        atomic_write_text(staging / INCOMPLETE,
                          f"This run of `lanegame {command}` has not finished (started "
                          f"{marker['started']}, pid {os.getpid()}). When it completes, this "
                          f"directory is moved to {out}.\n{finish}; removing this directory "
                          f"discards it.\n")
    except BaseException as exc:  # nothing may stay behind from a run that never started
        if not resumed:
            _remove(staging)
            for p in reversed(created):
                with contextlib.suppress(OSError):
                    p.rmdir()
        if isinstance(exc, OSError):
            raise EnvironmentFault(f"{out}: cannot write "
                                   f"({exc.strerror or type(exc).__name__})") from None
        raise
    try:
        yield RunDir(out, staging, resumed)
    except BaseException as exc:
        if can_resume and _has_results(staging):
            kept = f"{KEPT} {staging} (--resume finishes it)"
            if isinstance(exc, KeyboardInterrupt):  # said on the command's one "interrupted"
                exc.add_note(kept)                  # line (lanegame.cli), after the bars close
            else:
                print(f"lanegame: {kept}", file=sys.stderr)
        else:
            _remove(staging)
            for p in reversed(created):
                with contextlib.suppress(OSError):
                    p.rmdir()
        raise
    try:
        (staging / INCOMPLETE).unlink()
        _rebase_manifests(staging, out)
        _move_into_place(staging, out)
    except OSError as exc:
        raise EnvironmentFault(f"{os_error_message(exc, str(out))} (the finished run is in "
                               f"{staging})") from None


def check_writable(path: str | os.PathLike, what: str) -> None:
    """Refuse at once, in one line (:class:`EnvironmentFault`, exit 1), a directory ``path``
    that takes no new file, before any work is done for ``what`` (the files to be written
    there). Tried by creating and removing an empty temporary file: ``os.access`` says yes
    to root on a read-only mount."""
    try:
        fd, tmp = tempfile.mkstemp(dir=path, prefix=".lanegame-probe.", suffix=".tmp")
    except OSError as exc:
        raise EnvironmentFault(f"{path}: cannot write {what} there "
                               f"({exc.strerror or type(exc).__name__})") from None
    os.close(fd)
    os.unlink(tmp)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename, so a reader (or a
    resumed batch) never sees a half-written file. The file gets the mode ``open`` would give
    it (0666 less the umask: 0644 under umask 022), not ``mkstemp``'s private 0600."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fchmod(fh.fileno(), 0o666 & ~_umask())
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError):  # a full disk, a vanished directory: name the file
            raise EnvironmentFault(f"{path}: cannot write "
                                   f"({exc.strerror or type(exc).__name__})") from None
        raise


def npz_bytes(**arrays: Any) -> bytes:
    """``arrays`` as the bytes of an ``.npz`` archive that ``numpy.load`` reads, as
    ``numpy.savez_compressed`` writes it but at zlib level 1: policy tables are float
    probabilities that deflate barely compresses further at higher levels (2.09 against
    1.98 MB on road10's composite) at twice the time, and compressing them was most of a
    run's writing (``benchmarks/bench_reproduce.py``)."""
    import io
    import zipfile

    import numpy as np

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for name, value in arrays.items():
            with zf.open(name + ".npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)
    return buf.getvalue()


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def read_checkpoint(path: str | os.PathLike, result_type: type) -> dict | None:
    """A checkpoint pickle an interrupted run left at ``path`` (a dict whose ``"result"`` is a
    ``result_type``), or None when it is absent, unreadable, from another version of the
    classes or not one. Only a run's own staging directory holds these files, written by this
    package's checkpointers, so unpickling them runs no one else's code."""
    try:
        saved = pickle.loads(Path(path).read_bytes())
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ValueError, TypeError,
            ImportError):
        return None
    if not isinstance(saved, dict) or not isinstance(saved.get("result"), result_type):
        return None
    return saved


def versions() -> dict[str, str]:
    """Installed versions of lanegame and the libraries whose behaviour shapes results."""
    out = {"python": platform.python_version()}
    for name in _VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def _jsonable(value: Any) -> Any:
    """``value`` as JSON data: a value with a ``to_manifest()`` (a traffic mode: its spec) as
    what that returns, a dataclass as a dict of its fields, containers element by element."""
    if callable(getattr(value, "to_manifest", None)) and not isinstance(value, type):
        return _jsonable(value.to_manifest())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return repr(value)


def write_manifest(out_dir: str | os.PathLike, command: str, config: Any, seed: int | None,
                   started: float, extra: dict | None = None) -> Path:
    """Write ``out_dir/manifest.json``: command line, typed config, seed, versions, seconds."""
    manifest = {
        "command": command,
        "argv": sys.argv,
        "config": _jsonable(config),
        "seed": seed,
        "versions": versions(),
        "platform": platform.platform(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(started)),
        "seconds": round(time.time() - started, 3),
    }
    if extra:
        manifest.update(_jsonable(extra))
    path = Path(out_dir) / "manifest.json"
    atomic_write_text(path, json.dumps(manifest, indent=2, sort_keys=False) + "\n")
    return path
