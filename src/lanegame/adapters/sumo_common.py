"""What the SUMO backend's two sessions share: options, SUMO tooling, networks, the ego.

**Networks.** ``lanegame sumo-net ROAD --out DIR`` writes a road as a SUMO network
(:func:`write_road_net`: ``DIR/<name>.nod.xml`` and ``DIR/<name>.edg.xml``, plain netconvert
input, and ``netconvert --no-internal-links --no-turnarounds``'s ``DIR/<name>.net.xml``), one
``Geometry.row_length``-metre edge per terrain row with the terrain as lane parameters.
These files and the private driving network (:func:`drive_net`) are the one stated exception
to "evaluation writes" (docs/architecture.md): SUMO's own network files, which netconvert and
the simulator read and write on disk, are written here. The format, and reading a network
back as a road
(:func:`~lanegame.scenarios.net.discretise_net`, pure XML, no SUMO needed), live in
:mod:`lanegame.scenarios.net`.

The sessions (:class:`lanegame.adapters.sumo.SumoSession` on a private straight edge,
:class:`lanegame.adapters.sumo_scenario.ScenarioSession` on a user's scenario) share the
process's one libsumo simulation (:data:`ACTIVE`), the ego's vehicle type
(:func:`add_ego_type`) and the grid observation of the window (:func:`window_observation`).
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import SettingError, UserError
from ..road import Road
from ..scenarios.net import (
    REGION_LENGTH_PARAM,
    REGION_PARAM,
    TERRAIN_PARAM,
    sumo_to_grid_lane,
)
from ..traffic import Traffic
from .base import GridObservation
from .geometry import Geometry

__all__ = ["ACTIVE", "CAR_TYPE", "EDGE", "EGO", "EGO_LANE_CHANGE_MODE", "EGO_SPEED_MODE",
           "EGO_TYPE", "POOL", "POOL_SLOT", "ROUTE", "SumoOptions",
           "add_ego_type", "drive_net", "libsumo_module", "sumo_geometry", "sumo_home",
           "window_observation", "window_state", "write_road_net"]

EGO = "ego"
EDGE = "road"
POOL = "pool"  # the pool edge behind the driving edge (drive_net)
ROUTE = "lanegame_route"
EGO_TYPE = "lanegame_ego"
CAR_TYPE = "lanegame_car"
EGO_SPEED_MODE = 32  # bits 0-4 off: no safe speed, no accel/decel limits, no junction rules
EGO_LANE_CHANGE_MODE = 0  # no own lane changes; TraCI moves are not safety-checked


def sumo_geometry(**kwargs) -> Geometry:
    """:class:`geometry.Geometry` with the window offset the SUMO backend needs (unless given).

    The ego's lane move is instantaneous (``moveTo``) and one SUMO step is one decision, so a
    car in window row D sits at ``offset + spawn_phase * cell`` at the decision and one cell
    nearer after the step. ``offset = (1 - spawn_phase) * cell`` puts it level with the ego
    after the step: a full overlap (a collision, with a car length of margin for driver
    imperfection) in the lane the ego ends the step in, while a row D-1 car ends a cell ahead.
    """
    g = Geometry(**kwargs)
    if "window_offset" in kwargs:
        return g
    return replace(g, window_offset=(1.0 - g.spawn_phase) * g.cell_length)


@dataclass(frozen=True)
class SumoOptions:
    """How the SUMO backend drives (saved into run manifests).

    ``geometry`` maps metres/seconds onto rows and cells (:class:`geometry.Geometry`; default
    :func:`sumo_geometry`).
    """

    geometry: Geometry = field(default_factory=sumo_geometry)
    sigma: float = 0.0  # [1] Krauss driver imperfection of traffic (0 = perfect drivers)
    traffic_lane_changes: bool = False  # traffic changes lanes by SUMO's LC2013 model
    car_length: float = 5.0  # [m] length of every vehicle (ego included)
    traffic_tau: float = 0.5  # [s] traffic's desired headway (must fit one cell of spacing)
    traffic_min_gap: float = 1.0  # [m] traffic's standstill gap
    edge_length: float = 5000.0  # [m] private driving edge; vehicles are shifted back near its end
    start_x: float = 100.0  # [m] ego's start position on the driving edge
    speed_spread: float = 0.0  # [1] relative std of traffic speeds (traffic.car_speed)
    scenario: str | None = None  # a user's .sumocfg driven as it is (ScenarioSession)
    warmup: float = 120.0  # [s] a scenario's traffic runs this long before the ego enters

    def __post_init__(self):
        if not 0.0 <= self.sigma <= 1.0:
            raise UserError(f"sigma: {self.sigma}: expected a value in [0, 1]")
        if not 0.0 <= self.speed_spread <= 0.5:
            raise UserError(f"speed_spread: {self.speed_spread}: expected a value in [0, 0.5]")
        if self.warmup < 0:
            raise UserError(f"warmup: {self.warmup}: must be >= 0 s")
        if self.car_length <= 0 or self.car_length >= self.geometry.cell_length:
            raise UserError(f"car_length: {self.car_length} m: must be positive and shorter "
                            f"than a traffic cell ({self.geometry.cell_length:g} m)")

    @classmethod
    def from_traffic(cls, traffic: Traffic, base: SumoOptions | None = None) -> SumoOptions:
        """The options that drive traffic mode ``traffic`` (:mod:`lanegame.traffic`):
        Krauss imperfection ``sigma``, the cars' speed spread, LC2013 lane changes for
        ``krauss-lc``. ``base``: the options to start from (default: the defaults). The mode is
        checked for this backend first."""
        traffic.check("sumo")
        return replace(base or cls(), sigma=traffic.sigma, speed_spread=traffic.spread,
                       traffic_lane_changes=traffic.mode == "krauss-lc")

    def sumo_args(self, net: str | os.PathLike, seed: int, config: bool = False) -> list[str]:
        """Command-line options of one SUMO run (without the binary name, as ``load`` wants);
        ``config``: ``net`` is a ``.sumocfg`` (its network and demand, these options on top)."""
        return ["-c" if config else "-n", str(net), "--seed", str(int(seed)),
                "--step-length", repr(float(self.geometry.decision_period)),
                "--collision.action", "warn", "--collision.mingap-factor", "0",
                "--collision.check-junctions", "false",
                "--time-to-teleport", "-1", "--no-step-log", "true", "--no-warnings", "true",
                "--duration-log.disable", "true", "--device.rerouting.probability", "0"]


# --------------------------------------------------------------------------- SUMO tooling
def sumo_home() -> str:
    """SUMO_HOME of the pip package ``eclipse-sumo`` (set in-process when unset)."""
    home = os.environ.get("SUMO_HOME")
    if home and Path(home).is_dir():
        return home
    try:
        import sumo  # the eclipse-sumo package
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise SettingError("backend", "sumo: SUMO is not installed (pip install "
                                      "'lanegame[sumo]')") from exc
    os.environ["SUMO_HOME"] = sumo.SUMO_HOME
    return sumo.SUMO_HOME


def libsumo_module():
    """Import libsumo lazily (silencing its pyarrow-version notice on stdout)."""
    sumo_home()
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            import libsumo
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise SettingError("backend", "sumo: libsumo is not installed (pip install "
                                      "'lanegame[sumo]')") from exc
    return libsumo


def netconvert(nodes: Path, edges: Path, out: Path) -> None:
    home = sumo_home()
    binary = Path(home) / "bin" / "netconvert"
    if not binary.exists():
        import sumolib

        binary = Path(sumolib.checkBinary("netconvert"))
    proc = subprocess.run(
        [str(binary), "--node-files", str(nodes), "--edge-files", str(edges),
         "--no-internal-links", "true", "--no-turnarounds", "true",
         "--offset.disable-normalization", "true", "--output-file", str(out)],
        check=False, capture_output=True, text=True,
        env={**os.environ, "SUMO_HOME": home})
    if proc.returncode != 0 or not out.exists():
        msg = (proc.stderr or proc.stdout).strip().splitlines()
        raise UserError(f"{out}: netconvert failed: {msg[-1] if msg else proc.returncode}")


def fmt_number(x: float) -> str:
    return f"{float(x):.6g}"


def write_xml(path: Path, root: ET.Element) -> None:
    """``root`` as the XML file ``path``, atomically, for SUMO to read."""
    # the one writer outside lanegame.evaluation (docs/architecture.md, "Pipeline computes,
    # evaluation writes"): SUMO's own network files, which the simulator itself needs on disk
    # (netconvert reads the node and edge files and writes the .net.xml, SUMO loads it)
    from ..runio import atomic_write_bytes

    ET.indent(root)
    atomic_write_bytes(path, ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n")


# --------------------------------------------------------------------------- networks
def write_road_net(road: Road, out_dir: str | os.PathLike,
                   geometry: Geometry | None = None) -> Path:
    """Write ``<name>.nod.xml``, ``<name>.edg.xml`` and (netconvert) ``<name>.net.xml`` into
    ``out_dir``: one edge per terrain row, lane terrain as ``terrain`` lane parameters (format:
    :mod:`lanegame.scenarios.net`). Returns the ``.net.xml`` path."""
    geometry = geometry or sumo_geometry()
    out = Path(out_dir)
    stem = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in road.name)
    N, L = road.rows, road.lanes
    length = geometry.row_length
    nodes = ET.Element("nodes")
    for i in range(N + 1):
        ET.SubElement(nodes, "node", id=f"n{i}", x=fmt_number(i * length), y="0")
    edges = ET.Element("edges")
    speed = fmt_number(geometry.ego_speed + 5.0)
    for i in range(N):
        e = ET.SubElement(edges, "edge", id=f"row{i + 1}",
                          **{"from": f"n{i}", "to": f"n{i + 1}"},  # type: ignore[arg-type]
                          numLanes=str(L), speed=speed)
        for k in range(L):  # SUMO lane index k = grid lane L-1-k
            lane = ET.SubElement(e, "lane", index=str(k))
            ET.SubElement(lane, "param", key=TERRAIN_PARAM,
                          value=fmt_number(road.terrain[i, sumo_to_grid_lane(k, L)]))
        ET.SubElement(e, "param", key=REGION_PARAM, value=str(i // road.region_length + 1))
        ET.SubElement(e, "param", key=REGION_LENGTH_PARAM, value=str(road.region_length))
    nod, edg, net = out / f"{stem}.nod.xml", out / f"{stem}.edg.xml", out / f"{stem}.net.xml"
    write_xml(nod, nodes)
    write_xml(edg, edges)
    with tempfile.TemporaryDirectory(dir=out) as tmp:  # net appears only when complete
        tmp_net = Path(tmp) / net.name
        netconvert(nod, edg, tmp_net)
        os.replace(tmp_net, net)
    return net


_DRIVE_NETS: dict[tuple, Path] = {}

#: [m/s] speed limit of the pool edge: a parked car crawls (SUMO needs a positive limit)
POOL_SPEED = 0.01
#: [m] spacing of the pool edge's parking slots (a car's length, gap and braking distance fit)
POOL_SLOT = 25.0


def drive_net(lanes: int, options: SumoOptions) -> Path:
    """The private straight driving edge for ``lanes`` lanes (built once per process), and
    behind its end the pool edge ``POOL`` where passed traffic cars wait to be reused
    (:class:`lanegame.adapters.sumo.SumoSession`): as long as the driving edge, as many lanes
    (every lane continues straight on, so no car ahead of the ego sees a reason to change
    lanes), a crawling speed limit and no lane changes on it (only the class ``custom1``,
    which no vehicle has, may change)."""
    key = (lanes, options.edge_length, options.geometry.ego_speed)
    net = _DRIVE_NETS.get(key)
    if net is not None and net.exists():
        return net
    tmp = Path(tempfile.mkdtemp(prefix="lanegame-sumo-"))
    nodes = ET.Element("nodes")
    ET.SubElement(nodes, "node", id="a", x="0", y="0")
    ET.SubElement(nodes, "node", id="b", x=fmt_number(options.edge_length), y="0")
    ET.SubElement(nodes, "node", id="c", x=fmt_number(2 * options.edge_length), y="0")
    edges = ET.Element("edges")
    ET.SubElement(edges, "edge", id=EDGE, **{"from": "a", "to": "b"},  # type: ignore[arg-type]
                  numLanes=str(lanes), speed=fmt_number(options.geometry.ego_speed + 5.0))
    pool = ET.SubElement(edges, "edge", id=POOL,
                         **{"from": "b", "to": "c"},  # type: ignore[arg-type]
                         numLanes=str(lanes), speed=fmt_number(POOL_SPEED))
    for k in range(lanes):
        ET.SubElement(pool, "lane", index=str(k), changeLeft="custom1", changeRight="custom1")
    write_xml(tmp / "drive.nod.xml", nodes)
    write_xml(tmp / "drive.edg.xml", edges)
    net = tmp / "drive.net.xml"
    netconvert(tmp / "drive.nod.xml", tmp / "drive.edg.xml", net)
    _DRIVE_NETS[key] = net
    return net


# --------------------------------------------------------------------------- the sessions' share
ACTIVE: dict = {"started": False, "session": None}


def window_state(s) -> tuple[list[int], list[float]]:
    """The nearest-car vector ``cars`` (L ints) and ``dx`` (L floats: per lane the distance
    [m] of its nearest car into the window, inf for none) of a SUMO session ``s`` now: the
    ``geometry.discretise`` of ``s.window``, as plain lists.

    One pass over the window's handful of cars in plain Python (numpy's per-call overhead
    dominates on 3-5 cars): the arithmetic of :func:`geometry.discretise` operation for
    operation (``dx = x - offset``, row ``max(1, D - floor(dx / cell))``, the nearest car of
    a lane kept), so the vector is bit-for-bit the discretiser's."""
    L, D = s.lanes, s.depth
    cell, offset = s._cell, s._offset
    top = D * cell
    cars = [0] * L
    dx = [math.inf] * L
    floor = math.floor
    for lane, x in s.window.values():
        d = x - offset
        if 0.0 <= d < top and 0 <= lane < L:  # NaN fails both comparisons: ignored
            row = D - floor(d / cell)
            if row < 1:  # the far edge: d a hair below top can round to a quotient of D
                row = 1
            if row > cars[lane]:
                cars[lane] = row
            if d < dx[lane]:
                dx[lane] = d
    return cars, dx


def window_observation(s) -> GridObservation:
    """The grid observation ``(lane, row, c)`` of a SUMO session ``s`` now
    (:func:`window_state` as arrays: ``cars`` (L,) int64, ``dx`` (L,) float64)."""
    cars, dx = window_state(s)
    return GridObservation(s.ego_lane, s.row, np.array(cars, dtype=np.int64), np.array(dx))


def add_ego_type(t, speed: float, length: float) -> None:
    """The ego's vehicle type in the running simulation ``t`` (libsumo): the grid's speed and a
    car's length; hard braking and a short headway, so the ego never blocks the insertion of a
    car ahead of it; no driver imperfection and no speed factor."""
    t.vehicletype.copy("DEFAULT_VEHTYPE", EGO_TYPE)
    t.vehicletype.setMaxSpeed(EGO_TYPE, speed)
    t.vehicletype.setLength(EGO_TYPE, length)
    for setter in (t.vehicletype.setDecel, t.vehicletype.setEmergencyDecel,
                   t.vehicletype.setApparentDecel):
        setter(EGO_TYPE, 100.0)
    t.vehicletype.setTau(EGO_TYPE, 0.05)
    t.vehicletype.setImperfection(EGO_TYPE, 0.0)
    t.vehicletype.setSpeedFactor(EGO_TYPE, 1.0)
