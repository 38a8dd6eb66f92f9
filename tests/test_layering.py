"""The package's layering: no import circle between modules or between layers, lazy
(function-level) imports included; each layer imports only the layers below it (the utilities
and ``road`` at the bottom, ``cli`` at the top and imported by nothing); only ``cli`` parses
arguments; highway-env and SUMO are imported only when used."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import lanegame

SRC = Path(lanegame.__file__).resolve().parent


def _module(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, module_level: bool) -> set[str]:
    """The lanegame modules ``path`` imports (names imported from a package count as the
    submodule when one exists); ``module_level``: only statements run at import time.
    Imports under ``if TYPE_CHECKING:`` are left out: they name types for the annotations and
    the type checker, and never run (a result type's docstring names its config that way)."""
    name = _module(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING",
                                                                   "typing.TYPE_CHECKING"):
            node.body = []
    nodes = tree.body if module_level else list(ast.walk(tree))
    out = set()
    for node in nodes:
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("lanegame"):
                continue
            subs = set()
            for alias in node.names:
                sub = SRC.parent / (f"{mod}.{alias.name}".replace(".", "/"))
                if sub.with_suffix(".py").exists() or sub.is_dir():
                    subs.add(f"{mod}.{alias.name}")
            # `from .. import seeds` imports the submodule, not the package's own names
            out |= subs if node.module is None and len(subs) == len(node.names) else subs | {mod}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("lanegame")}
    return out


def _graph(module_level: bool) -> dict[str, set[str]]:
    return {_module(p): _imports(p, module_level) for p in SRC.rglob("*.py")}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v] & graph.keys():
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    # lazy imports (inside functions) included: a circle hidden in a function body still ties
    # the two modules together (each needs the other to work)
    assert _cycles(_graph(module_level=True)) == []
    assert _cycles(_graph(module_level=False)) == []


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _layer_graph() -> dict[str, set[str]]:
    """Which layer imports which (lazy imports included), a layer's own modules left out."""
    out: dict[str, set[str]] = {}
    for module, deps in _graph(module_level=False).items():
        out.setdefault(_layer(module), set()).update(
            _layer(d) for d in deps if _layer(d) != _layer(module))
    return out


def test_no_circle_between_layers():
    graph = _layer_graph()
    assert _cycles({k: v & graph.keys() for k, v in graph.items()}) == []


# What each layer may import, lazy (function-level) imports included. From the bottom up: the
# utilities (errors, the run directories, number formats, statistics, the seed scheme); the
# roads; the grid's exact model and simulator; the learners, which see only the grid's arrays
# and model; the simulator adapters; the Gymnasium environments; demonstration sets; the
# pipeline, which computes and writes nothing; the evaluation layer above it, which writes the
# run directories and the reports; the batches; the command line, imported by nothing.
_UTIL = {"errors", "runio", "fmt", "stats", "seeds", "workers"}
_CORE = _UTIL | {"road", "traffic", "scenarios", "grid", "learning", "adapters", "envs",
                 "demos"}
_ALLOWED = {
    "errors": set(),
    "fmt": set(),
    # the statistics draw their bootstrap resamples from the seed scheme
    "stats": {"seeds"},
    "seeds": set(),
    "runio": {"errors"},
    # the process pools (sized to the work, stopped at once on Ctrl-C)
    "workers": {"errors"},
    "road": {"errors"},
    # the traffic modes, a typed spec beside the road's own traffic: parsed where it enters
    "traffic": {"errors"},
    "scenarios": {"errors", "road", "seeds", "traffic"},
    # the grid imports no layer above it (a policy gives its arrays; evaluation writes the file)
    "grid": _UTIL | {"road"},
    # the learners: the grid (and the road it is built from) only
    "learning": {"errors", "stats", "seeds", "road", "grid"},
    "adapters": _UTIL | {"road", "traffic", "scenarios", "grid"},
    # the environments are built on the grid (the highway one on its adapter)
    "envs": _UTIL | {"road", "traffic", "scenarios", "grid", "adapters"},
    # demonstration sets: driven through the adapters and the environments' spaces
    "demos": _UTIL | {"road", "traffic", "scenarios", "grid", "adapters", "envs"},
    "pipeline": _CORE,
    "evaluation": _CORE | {"pipeline"},
    "batch": _CORE | {"pipeline", "evaluation"},
    # and the package itself, for its version
    "cli": _CORE | {"pipeline", "evaluation", "batch", ""},
    # `import lanegame` registers the environments' ids
    "": {"envs"},
}


def test_every_layer_has_a_rule():
    assert set(_layer_graph()) <= set(_ALLOWED), sorted(set(_layer_graph()) - set(_ALLOWED))


@pytest.mark.parametrize("layer", sorted(_ALLOWED))
def test_lower_layers_import_only_below(layer):
    for module, deps in _graph(module_level=False).items():
        if _layer(module) != layer:
            continue
        upward = {d for d in deps if _layer(d) not in _ALLOWED[layer] | {layer}}
        assert not upward, f"{module} imports {sorted(upward)}"


def test_nothing_imports_the_cli():
    # the command line is the top: the library (pipeline included) works without it
    for module, deps in _graph(module_level=False).items():
        if _layer(module) != "cli":
            assert not {d for d in deps if _layer(d) == "cli"}, f"{module} imports the cli"


def test_only_the_cli_parses_arguments():
    for path in SRC.rglob("*.py"):
        if _layer(_module(path)) == "cli":
            continue
        tree = ast.parse(path.read_text())
        names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)
                 for a in n.names} | {n.module for n in ast.walk(tree)
                                      if isinstance(n, ast.ImportFrom) and n.module}
        assert "argparse" not in names, f"{_module(path)} imports argparse"


def test_registry_and_scenarios_import_no_simulator():
    # gymnasium itself is imported on purpose: `import lanegame` registers the environment ids
    # (string entry points, so neither simulator is loaded)
    code = ("import sys, lanegame.adapters.registry, lanegame.scenarios, lanegame.batch; "
            "print(sorted(m for m in ('highway_env', 'libsumo', 'sumolib', 'traci') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"
