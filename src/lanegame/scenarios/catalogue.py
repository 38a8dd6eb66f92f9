"""The built-in roads and suites shipped with lanegame, and :func:`load_road`.

The road files live in ``scenarios/roads/*.toml`` (the basis roads ``R1``..``R8`` and the
evaluation roads ``road1``..``road11``, docs/model.md section 7), the suite files in
``scenarios/suites/*.toml``.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import UserError
from ..road import Road, natural_key
from .net import discretise_net
from .parse import read_text, road_from_toml_text
from .sumocfg import is_scenario

__all__ = ["builtin_road_names", "builtin_suite_names", "load_road"]

_HERE = Path(__file__).resolve().parent
ROADS_DIR = _HERE / "roads"
SUITES_DIR = _HERE / "suites"


def builtin_road_names() -> list[str]:
    """``["R1", ..., "R8", "road1", ..., "road11"]``: the road files shipped with lanegame."""
    return sorted((p.stem for p in ROADS_DIR.glob("*.toml")), key=natural_key)


def builtin_suite_names() -> list[str]:
    """The suite files shipped with lanegame (``["basis", "compare", "robustness", "thesis"]``)."""
    return sorted(p.stem for p in SUITES_DIR.glob("*.toml"))


def looks_like_path(s: str) -> bool:
    return (s.endswith((".toml", ".net.xml")) or is_scenario(s) or "/" in s or "\\" in s
            or Path(s).exists())


def unknown_name(name: str, suites: bool) -> UserError:
    msg = f"{name}: unknown road (built-in roads: {', '.join(builtin_road_names())}"
    if suites:
        msg += f"; suites: {', '.join(builtin_suite_names())}"
    return UserError(msg + "; or give a path to a .toml, SUMO .net.xml or .sumocfg file)")


def empty_road_name() -> UserError:
    """The error of an empty road name (``--roads ""``: an unset shell variable): said as
    such, not as the current directory that ``Path("")`` is."""
    return UserError("an empty road name was given (give a built-in road name such as road6, "
                     "a suite name or a road file; is a shell variable unset?)")


def load_road(name_or_path: str) -> Road:
    """A built-in road by name (source ``"builtin:<name>"``), or a road file by path: TOML, or
    a SUMO ``.net.xml`` with terrain lane parameters (:func:`~lanegame.scenarios.net.
    discretise_net`, with the thesis's traffic: spawn probability 0.5, uniform lanes), or a
    SUMO scenario ``.sumocfg`` (:mod:`~lanegame.scenarios.sumocfg`: its network's road)."""
    name_or_path = str(name_or_path)
    if not name_or_path.strip():
        raise empty_road_name()
    if name_or_path in builtin_road_names():
        source = f"builtin:{name_or_path}"
        road = road_from_toml_text(read_text(ROADS_DIR / f"{name_or_path}.toml"), source)
        if road.name != name_or_path:
            raise UserError(f"{source}: name: {road.name!r} differs from the file name")
        return road
    if name_or_path.endswith(".net.xml"):
        return discretise_net(name_or_path)
    if is_scenario(name_or_path):
        from .sumocfg import scenario_road

        return scenario_road(name_or_path)
    if looks_like_path(name_or_path):
        return road_from_toml_text(read_text(Path(name_or_path)), name_or_path)
    raise unknown_name(name_or_path, suites=False)
