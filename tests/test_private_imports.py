"""No private name crosses a module boundary: a name with a leading underscore is its module's
own, so ``from lanegame.x import _name`` anywhere in the package means the name belongs to both
modules and is public in the wrong place (docs/architecture.md, "Dependency rules"). A private
*module* (``from . import _numba_kernels``) is its package's own and may be imported inside
that package."""

from __future__ import annotations

import ast
from pathlib import Path

import lanegame

SRC = Path(lanegame.__file__).resolve().parent


def _package(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    return ".".join(parts[:-1])


def _is_module(mod: str, name: str) -> bool:
    sub = SRC.parent / f"{mod}.{name}".replace(".", "/")
    return sub.with_suffix(".py").exists() or sub.is_dir()


def private_imports(source: str, package: str) -> list[str]:
    """``module:line: name`` for each private name that ``source`` (a module of ``package``)
    imports from another module; private submodules of a lanegame package are allowed."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level:
            base = package.split(".")[:len(package.split(".")) - node.level + 1]
            mod = ".".join(base + ([node.module] if node.module else []))
        else:
            mod = node.module or ""
        for alias in node.names:
            name = alias.name
            if not name.startswith("_") or name.startswith("__"):
                continue
            if mod.startswith("lanegame") and _is_module(mod, name):
                continue
            out.append(f"{mod}:{node.lineno}: {name}")
    return out


def test_scanner_finds_a_private_import():
    # the scanner itself: a private function flagged, absolute or relative; a private
    # submodule and a dunder not
    src = ("from lanegame.learning.region_values import _hidden, public\n"
           "from .region_values import _other\n"
           "from lanegame.grid import _numba_kernels\n"
           "from __future__ import annotations\n")
    found = private_imports(src, "lanegame.learning")
    assert found == ["lanegame.learning.region_values:1: _hidden",
                     "lanegame.learning.region_values:2: _other"]


def test_no_private_name_is_imported_across_modules():
    found = []
    for path in sorted(SRC.rglob("*.py")):
        found += [f"{path.relative_to(SRC.parent)} imports {hit}"
                  for hit in private_imports(path.read_text(), _package(path))]
    assert found == []
