"""Run directories: output-path checks, atomic writes and the manifest written beside results.

Every run writes ``manifest.json`` with its configuration, seed, package versions and timings
so that any table can be traced back to what produced it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path
from typing import Any

from .errors import UserError

_VERSIONED = (
    "lanegame", "numpy", "scipy", "pandas", "matplotlib", "pyarrow",
    "gymnasium", "highway-env", "libsumo", "sumolib", "eclipse-sumo", "dask", "distributed",
)


def prepare_output_dir(path: str | os.PathLike, option: str = "--out") -> Path:
    """Create ``path`` as a directory, refusing an existing file (nothing is overwritten)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: {option}: is an existing file, not a directory")
    out.mkdir(parents=True, exist_ok=True)
    return out


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename, so a reader (or a
    resumed batch) never sees a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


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
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {k: _jsonable(v) for k, v in dataclasses.asdict(value).items()}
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
