"""SUMO backend through libsumo: road networks, the simulation session and drives.

**Networks.** ``lanegame sumo-net ROAD --out DIR`` writes a road as a SUMO network
(:func:`write_road_net`: ``DIR/<name>.nod.xml`` and ``DIR/<name>.edg.xml``, plain netconvert
input, and ``netconvert --no-internal-links --no-turnarounds``'s ``DIR/<name>.net.xml``), one
``Geometry.row_length``-metre edge per terrain row with the terrain as lane parameters. The
format, and reading a network back as a road (:func:`discretise_net`, pure XML, no SUMO
needed), live in :mod:`lanegame.scenarios.net`.

**Simulation** (thesis road, docs/model.md section 1, in continuous space;
``geometry.Geometry``).
One libsumo simulation per process (libsumo allows one); episodes are reset with
``simulation.load`` on a private straight ``L``-lane edge (the terrain is read from the road by
row, as on the grid; the edge only carries the traffic dynamics). Options passed to SUMO:
``--seed``, ``--collision.action warn`` (collisions are reported and the drive goes on, as on
the grid; the adapter latches the ego's flag because SUMO reports a collision only in the step
it happens), ``--collision.mingap-factor 0`` (a collision is a physical overlap),
``--time-to-teleport -1`` and ``--step-length = Geometry.decision_period`` (one SUMO step per
decision). The ego: lane-change mode 0, speed mode 32 (every speed check off: no safe-gap
braking, so it runs into a car as the grid agent does) and a fixed speed; both are re-applied
after every load. Traffic: cars drive SUMO's Krauss car following at ``traffic_speed``
(driver imperfection ``sigma`` optional), lane changes off (mode 0) unless asked for, and
arrive by the grid's process (``geometry.ArrivalProcess``) at the far edge of the window; a car
is removed once it has passed the window's near edge (the grid's car leaves after row D).
Geometry: :func:`sumo_geometry` (``geometry.Geometry`` with the window offset that makes a row-D
car level with the ego after the step). Cars are queued with ``vehicle.add`` and inserted by
SUMO at the end of the next step; a vehicle is queried only once ``vehicle.getIDList`` lists
it (querying a vehicle still pending insertion returns garbage or crashes libsumo), and an
insertion SUMO could not make is dropped. Near the end of the driving edge every vehicle is
moved back by the same distance (``moveTo``), so drives of any length fit on one edge.

The ego's lane change is applied with ``vehicle.moveTo`` to the clipped target lane at its
current position, before the step. ``vehicle.changeLane`` is not used because SUMO executes a
requested change after the step's movement phase (``MSNet::simulationStep``: movements, collision
check, then lane changes); a dodge would then still collide in the old lane, which the grid's
step (the collision depends on the lane the step ends in) does not do.

The drives, demonstrations and observed arrivals are the shared driver's
(:class:`lanegame.adapters.base.Adapter`) on the process's :class:`SumoSession`.

The module is longer than most (~770 lines): it holds the two libsumo sessions, the private
straight edge of the thesis traffic (insertion, removal, the latched collision flag, the edge
wrap-around; some 250 lines) and a user's own scenario driven as it is, which share the SUMO
tooling (``SUMO_HOME``, netconvert, the network writer) and the vehicle-type handling.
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

from ..errors import UserError
from ..road import Road
from ..scenarios.net import (
    REGION_LENGTH_PARAM,
    REGION_PARAM,
    TERRAIN_PARAM,
    discretise_net,
    grid_to_sumo_lane,
    sumo_to_grid_lane,
)
from ..seeds import draw_seed, generator, speed_generator
from .base import Adapter, GridObservation
from .geometry import ArrivalProcess, Geometry
from .traffic import Traffic, car_speed

__all__ = [
    "ADAPTER",
    "TERRAIN_PARAM",
    "SumoOptions",
    "ScenarioSession",
    "SumoSession",
    "demo_features",
    "discretise_net",
    "drive_many",
    "drive_records",
    "observed_arrivals",
    "traffic_options",
    "session",
    "sumo_geometry",
    "write_road_net",
]

EGO = "ego"
_EDGE = "road"
_ROUTE = "lanegame_route"
_EGO_TYPE = "lanegame_ego"
_CAR_TYPE = "lanegame_car"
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
        """The options that drive traffic mode ``traffic`` (:mod:`lanegame.adapters.traffic`):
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
def _sumo_home() -> str:
    """SUMO_HOME of the pip package ``eclipse-sumo`` (set in-process when unset)."""
    home = os.environ.get("SUMO_HOME")
    if home and Path(home).is_dir():
        return home
    try:
        import sumo  # the eclipse-sumo package
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise UserError("--backend sumo: SUMO is not installed (pip install 'lanegame[sumo]')"
                        ) from exc
    os.environ["SUMO_HOME"] = sumo.SUMO_HOME
    return sumo.SUMO_HOME


def _libsumo():
    """Import libsumo lazily (silencing its pyarrow-version notice on stdout)."""
    _sumo_home()
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            import libsumo
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise UserError("--backend sumo: libsumo is not installed (pip install "
                        "'lanegame[sumo]')") from exc
    return libsumo


def _netconvert(nodes: Path, edges: Path, out: Path) -> None:
    home = _sumo_home()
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


def _fmt(x: float) -> str:
    return f"{float(x):.6g}"


def _write_xml(path: Path, root: ET.Element) -> None:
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
        ET.SubElement(nodes, "node", id=f"n{i}", x=_fmt(i * length), y="0")
    edges = ET.Element("edges")
    speed = _fmt(geometry.ego_speed + 5.0)
    for i in range(N):
        e = ET.SubElement(edges, "edge", id=f"row{i + 1}",
                          **{"from": f"n{i}", "to": f"n{i + 1}"},  # type: ignore[arg-type]
                          numLanes=str(L), speed=speed)
        for k in range(L):  # SUMO lane index k = grid lane L-1-k
            lane = ET.SubElement(e, "lane", index=str(k))
            ET.SubElement(lane, "param", key=TERRAIN_PARAM,
                          value=_fmt(road.terrain[i, sumo_to_grid_lane(k, L)]))
        ET.SubElement(e, "param", key=REGION_PARAM, value=str(i // road.region_length + 1))
        ET.SubElement(e, "param", key=REGION_LENGTH_PARAM, value=str(road.region_length))
    nod, edg, net = out / f"{stem}.nod.xml", out / f"{stem}.edg.xml", out / f"{stem}.net.xml"
    _write_xml(nod, nodes)
    _write_xml(edg, edges)
    with tempfile.TemporaryDirectory(dir=out) as tmp:  # net appears only when complete
        tmp_net = Path(tmp) / net.name
        _netconvert(nod, edg, tmp_net)
        os.replace(tmp_net, net)
    return net


_DRIVE_NETS: dict[tuple, Path] = {}


def _drive_net(lanes: int, options: SumoOptions) -> Path:
    """The private straight driving edge for ``lanes`` lanes (built once per process)."""
    key = (lanes, options.edge_length, options.geometry.ego_speed)
    net = _DRIVE_NETS.get(key)
    if net is not None and net.exists():
        return net
    tmp = Path(tempfile.mkdtemp(prefix="lanegame-sumo-"))
    nodes = ET.Element("nodes")
    ET.SubElement(nodes, "node", id="a", x="0", y="0")
    ET.SubElement(nodes, "node", id="b", x=_fmt(options.edge_length), y="0")
    edges = ET.Element("edges")
    ET.SubElement(edges, "edge", id=_EDGE, **{"from": "a", "to": "b"},  # type: ignore[arg-type]
                  numLanes=str(lanes), speed=_fmt(options.geometry.ego_speed + 5.0))
    _write_xml(tmp / "drive.nod.xml", nodes)
    _write_xml(tmp / "drive.edg.xml", edges)
    net = tmp / "drive.net.xml"
    _netconvert(tmp / "drive.nod.xml", tmp / "drive.edg.xml", net)
    _DRIVE_NETS[key] = net
    return net


# --------------------------------------------------------------------------- session
_ACTIVE: dict = {"started": False, "session": None}


def _window_observation(s) -> GridObservation:
    """The grid observation ``(lane, row, c)`` of a SUMO session ``s`` now
    (``geometry.discretise`` of ``s.window``); ``dx`` (L,) per lane the distance [m] of its
    nearest car into the window (inf for none).

    One pass over the window's handful of cars in plain Python (numpy's per-call overhead
    dominates on 3-5 cars): the arithmetic of :func:`geometry.discretise` operation for
    operation (``dx = x - offset``, row ``max(1, D - floor(dx / cell))``, the nearest car of
    a lane kept), so the vector is bit-for-bit the discretiser's."""
    L, D = s.lanes, s.depth
    g = s.geometry
    cell, offset = g.cell_length, g.window_offset
    top = D * cell
    cars = [0] * L
    dx = [math.inf] * L
    for lane, x in s.window.values():
        d = x - offset
        if 0.0 <= d < top and 0 <= lane < L:  # NaN fails both comparisons: ignored
            row = max(1, D - math.floor(d / cell))
            if row > cars[lane]:
                cars[lane] = row
            if d < dx[lane]:
                dx[lane] = d
    return GridObservation(s.ego_lane, s.row, np.array(cars, dtype=np.int64), np.array(dx))


def _add_ego_type(t, speed: float, length: float) -> None:
    """The ego's vehicle type in the running simulation ``t`` (libsumo): the grid's speed and a
    car's length; hard braking and a short headway, so the ego never blocks the insertion of a
    car ahead of it; no driver imperfection and no speed factor."""
    t.vehicletype.copy("DEFAULT_VEHTYPE", _EGO_TYPE)
    t.vehicletype.setMaxSpeed(_EGO_TYPE, speed)
    t.vehicletype.setLength(_EGO_TYPE, length)
    for setter in (t.vehicletype.setDecel, t.vehicletype.setEmergencyDecel,
                   t.vehicletype.setApparentDecel):
        setter(_EGO_TYPE, 100.0)
    t.vehicletype.setTau(_EGO_TYPE, 0.05)
    t.vehicletype.setImperfection(_EGO_TYPE, 0.0)
    t.vehicletype.setSpeedFactor(_EGO_TYPE, 1.0)


class SumoSession:
    """One libsumo simulation of the thesis road (a :class:`lanegame.adapters.base.Session`).

    libsumo holds one simulation per process: the first session starts it, later ones (and
    every :meth:`reset`) reload it. Lanes in and out are grid lanes (0 = leftmost).
    """

    def __init__(self, road: Road, options: SumoOptions | None = None):
        self.road = road
        self.options = options or SumoOptions()
        self.geometry = g = self.options.geometry
        # geometry constants, read every step (Geometry's derived values are properties)
        self._cell = g.cell_length
        self._offset = g.window_offset
        self._row_length = g.row_length
        self._spawn_dx = g.spawn_dx(road.region_length)
        self._traffic_step = g.traffic_speed * g.decision_period
        self._traffic_speed = repr(float(g.traffic_speed))
        self._wrap_at = self.options.edge_length - 3 * g.row_length - self._spawn_dx
        self._sumo_lane = [str(grid_to_sumo_lane(k, road.lanes)) for k in range(road.lanes)]
        self._rows = road.rows
        self.lanes = road.lanes
        self.depth = road.region_length
        self.arrivals = ArrivalProcess.from_road(road)
        self.net = _drive_net(self.lanes, self.options)
        self.traci = _libsumo()
        self.rng = generator(0)
        # traffic speeds from a generator of their own: the arrivals' stream stays the same
        self._speed_rng = generator(0)
        self._speeds: dict[str, float] = {}  # queued car -> its speed (speed spread only)
        self._collided = False
        self._counter = 0
        self.row = 0
        self.ego_x = 0.0
        self.ego_lane = 0
        self.window: dict[str, tuple[int, float]] = {}  # id -> (grid lane, dx) in the window
        self._queued: list[str] = []  # added, pending insertion (never queried)
        self._active: dict[str, None] = {}  # traffic cars on the road (ordered: determinism)
        _ACTIVE["session"] = self

    # -- low level
    def _load(self, seed: int) -> None:
        args = self.options.sumo_args(self.net, seed)
        t = self.traci
        if _ACTIVE["started"] and t.isLoaded():
            t.load(args)
        else:  # first simulation of this process (or someone closed it)
            t.start(["sumo", *args])
            _ACTIVE["started"] = True
        o, g = self.options, self.geometry
        t.route.add(_ROUTE, [_EDGE])
        _add_ego_type(t, g.ego_speed, o.car_length)
        t.vehicletype.copy("DEFAULT_VEHTYPE", _CAR_TYPE)
        # with a speed spread each car gets its own maximum after insertion; the type's must
        # admit the fastest departure (traffic.car_speed clips at 1.5 x traffic_speed)
        t.vehicletype.setMaxSpeed(_CAR_TYPE, g.traffic_speed * (1.5 if o.speed_spread else 1.0))
        t.vehicletype.setLength(_CAR_TYPE, o.car_length)
        t.vehicletype.setMinGap(_CAR_TYPE, o.traffic_min_gap)
        t.vehicletype.setTau(_CAR_TYPE, o.traffic_tau)
        t.vehicletype.setImperfection(_CAR_TYPE, o.sigma)
        t.vehicletype.setSpeedFactor(_CAR_TYPE, 1.0)
        t.vehicletype.setSpeedDeviation(_CAR_TYPE, 0.0)

    def _lane_id(self, grid_lane: int) -> str:
        return f"{_EDGE}_{grid_to_sumo_lane(grid_lane, self.lanes)}"

    def add_car(self, grid_lane: int, x: float) -> str:
        """Queue a new traffic car at ``x`` [m] on the driving edge in ``grid_lane``; SUMO
        inserts it at the end of the next simulation step (it is pending until then)."""
        t = self.traci
        vid = f"c{self._counter}"
        self._counter += 1
        speed = self._traffic_speed
        if self.options.speed_spread:
            v = car_speed(self.geometry, self.options.speed_spread, self._speed_rng)
            self._speeds[vid] = v
            speed = repr(v)
        t.vehicle.add(vid, _ROUTE, typeID=_CAR_TYPE, departLane=self._sumo_lane[grid_lane],
                      departPos=repr(float(x)), departSpeed=speed)
        self._queued.append(vid)
        return vid

    def _simulation_step(self) -> None:
        t = self.traci
        t.simulationStep()
        if EGO in t.simulation.getCollidingVehiclesIDList():
            self._collided = True  # latched until consume_collision()
        if self._queued:
            present = set(t.vehicle.getIDList())
            for vid in self._queued:
                if vid not in present:  # still pending (blocked insertion): never query it
                    t.vehicle.remove(vid)
                    continue
                if vid != EGO:
                    if not self.options.traffic_lane_changes:
                        t.vehicle.setLaneChangeMode(vid, 0)
                    if vid in self._speeds:  # its own desired speed (the type's is the mean)
                        t.vehicle.setMaxSpeed(vid, self._speeds.pop(vid))
                    self._active[vid] = None
            self._queued = []
            self._speeds.clear()

    def _read(self) -> None:
        """Ego state and the window (grid lane, dx) of every active traffic car; cars that
        have passed the window's near edge are removed."""
        v = self.traci.vehicle
        position, index = v.getLanePosition, v.getLaneIndex
        ego_x = self.ego_x = position(EGO)
        self.ego_lane = sumo_to_grid_lane(index(EGO), self.lanes)
        window = {}
        # a car that has passed the window's near edge has left the grid's world (the step
        # in which it could collide is over); removing it now keeps a later lane change of the
        # ego from landing on it. Two getters per car: under libsumo they cost less than a
        # subscription (measured: subscribing a car costs ~8 getter calls, and a removed car
        # must be unsubscribed first; benchmarks/bench_sumo.py)
        near = self._offset
        last = self.lanes - 1
        active = self._active
        for vid in list(active):
            dx = position(vid) - ego_x
            if dx < near:
                del active[vid]
                v.remove(vid)
                continue
            window[vid] = (last - index(vid), dx)  # sumo_to_grid_lane, inlined (hot loop)
        self.window = window

    def observation(self) -> GridObservation:
        """The grid observation ``(lane, row, c)`` now (:func:`_window_observation`)."""
        return _window_observation(self)

    def _spawn(self, ego_x_next: float) -> int:
        """Draw this step's arrival (``ArrivalProcess``) and queue it at the window's far edge
        as seen after the step; returns its grid lane or -1."""
        x_new = ego_x_next + self._spawn_dx
        free = None  # all lanes (the common case: skip building a mask)
        step, cell = self._traffic_step, self._cell - 1e-9
        for lane, dx in self.window.values():  # positions predicted after the step
            if abs(self.ego_x + dx + step - x_new) < cell:
                if free is None:
                    free = np.ones(self.lanes, dtype=bool)
                free[lane] = False
        lane = self.arrivals.draw(self.rng, free)
        if lane < 0:
            return lane
        self.add_car(lane, x_new)
        return lane

    def _shift_back(self) -> None:
        """Move every vehicle back by the same distance before the ego runs off the edge."""
        v = self.traci.vehicle
        shift = self.ego_x - self.options.start_x
        for vid in [EGO, *self._active]:
            v.moveTo(vid, v.getLaneID(vid), v.getLanePosition(vid) - shift)
        self.ego_x -= shift  # window distances are relative and do not change

    # -- the Session interface (lanegame.adapters.base.Session)
    def reset(self, seed: int | None = None, start_row: int = 0,
              start_lane: int | None = None) -> GridObservation:
        """Reload SUMO (``simulation.load``) and start an episode: empty road, ego at terrain
        row ``start_row`` in grid lane ``start_lane`` (None: drawn), then the grid's first
        arrival (thesis step 2 precedes the first observation)."""
        if seed is not None:
            self.rng = generator(seed)
            self._speed_rng = speed_generator(seed)
        sumo_seed = draw_seed(self.rng)
        if start_lane is None:
            start_lane = int(self.rng.integers(self.lanes))
        self._load(sumo_seed)
        t = self.traci
        self._queued, self._active, self.window = [], {}, {}
        self._collided = False
        x0 = self.options.start_x
        t.vehicle.add(EGO, _ROUTE, typeID=_EGO_TYPE,
                      departLane=str(grid_to_sumo_lane(start_lane, self.lanes)),
                      departPos=repr(x0), departSpeed=repr(float(self.geometry.ego_speed)))
        self.ego_x = x0
        self._queued.append(EGO)
        self._spawn(x0)  # inserted in the same step as the ego, which does not move in it
        self._simulation_step()
        # an empty road always admits the ego
        if EGO not in self.traci.vehicle.getIDList():  # pragma: no cover
            raise RuntimeError("SUMO did not insert the ego")
        t.vehicle.setSpeedMode(EGO, EGO_SPEED_MODE)
        t.vehicle.setLaneChangeMode(EGO, EGO_LANE_CHANGE_MODE)
        t.vehicle.setSpeed(EGO, self.geometry.ego_speed)
        self._read()
        self.row = int(start_row) % self.road.rows
        self._collided = False
        return self.observation()

    def advance(self, action: int) -> None:
        """Apply a grid action (0 left, 1 stay, 2 right) and run one decision period; the
        collision flag latches (see :meth:`consume_collision`)."""
        t = self.traci
        if self.ego_x > self._wrap_at:
            self._shift_back()
        target = min(max(self.ego_lane + int(action) - 1, 0), self.lanes - 1)
        if target != self.ego_lane:
            t.vehicle.moveTo(EGO, self._lane_id(target), self.ego_x)
        self._spawn(self.ego_x + self._row_length)
        self._simulation_step()
        self._read()
        self.row = (self.row + 1) % self._rows

    @property
    def collided(self) -> bool:
        """The latched collision flag: set when SUMO reported the ego colliding in some step
        since the last :meth:`consume_collision`."""
        return self._collided

    def consume_collision(self) -> bool:
        flag, self._collided = self._collided, False
        return flag

    def observe(self) -> GridObservation:
        return self.observation()

    def act(self, action: int) -> tuple[bool, bool]:
        """One decision period; SUMO's episode never ends (collisions warn, the drive goes
        on), so the second value is always False."""
        self.advance(action)
        return self.consume_collision(), False

    def traffic(self) -> list[tuple[str, int, float]]:
        """The active traffic cars as ``(id, grid lane, dx)``; cars that have passed the
        window's near edge are already removed."""
        return [(vid, lane, dx) for vid, (lane, dx) in self.window.items()]

    def insert(self, lane: int, dx: float) -> None:
        """Queue a car ``dx`` metres ahead of the ego (SUMO inserts it in the next step)."""
        self.add_car(lane, self.ego_x + dx)

    def step(self, action: int) -> tuple[GridObservation, bool, bool]:
        """:meth:`act`, then the observation: ``(observation, collided, done)``."""
        collided, done = self.act(action)
        return self.observation(), collided, done


class ScenarioSession:
    """A user's SUMO scenario (``.sumocfg``) driven as it is: a
    :class:`lanegame.adapters.base.Session` on the user's network and demand.

    The scenario (:mod:`lanegame.scenarios.sumocfg`) is loaded with SUMO's own ``-c`` and the
    options of :meth:`SumoOptions.sumo_args` on top; its traffic (routes, flows, vehicle types)
    runs ``options.warmup`` seconds before the ego enters, so the road is not empty. The ego
    (the same vehicle type as :class:`SumoSession`'s: fixed speed, no safety checks, lane
    changes by ``moveTo``) drives the chain of edges; its distance ``s`` along the chain is the
    edge's start offset plus its lane position, its terrain row ``floor(s / row_length)``.
    The grid's road is cyclic: when a step would carry the ego past the last row
    (``N * row_length``), a new ego vehicle (``ego<lap>``) is inserted at the chain's start in
    the same step (the old one leaves), so drives of any length run on a short network. The
    traffic is never touched: no arrivals are added, no car is removed. A traffic car's ``dx``
    is its chain distance minus the ego's, taken cyclically (a car near the chain's start is
    ahead of an ego about to wrap), and cars on internal (junction) lanes are not seen.
    """

    def __init__(self, road: Road, options: SumoOptions):
        from ..scenarios.sumocfg import load_scenario

        if options.scenario is None:
            raise ValueError("ScenarioSession needs SumoOptions.scenario")
        g = options.geometry
        self.scenario = load_scenario(options.scenario, g.row_length)
        if road.terrain.shape != self.scenario.road.terrain.shape:
            raise UserError(f"{options.scenario}: road {road.name!r} has "
                            f"{road.rows} x {road.lanes} cells, the scenario "
                            f"{self.scenario.road.rows} x {self.scenario.road.lanes}")
        self.road = road
        self.options = options
        self.geometry = g
        self.depth = road.region_length
        self.lanes = road.lanes
        self._row_length = g.row_length
        self._wrap = road.rows * g.row_length  # [m] the ego drives [0, wrap) cyclically
        self._offsets = self.scenario.offsets
        self.traci = _libsumo()
        self.rng = generator(0)
        self._collided = False
        self.ego = EGO
        self._lap = 0
        self.row = 0
        self.ego_x = 0.0
        self.ego_lane = 0
        self.window: dict[str, tuple[int, float]] = {}
        _ACTIVE["session"] = self

    # -- low level
    def _load(self, seed: int) -> None:
        t = self.traci
        args = self.options.sumo_args(self.scenario.config, seed, config=True)
        if _ACTIVE["started"] and t.isLoaded():
            t.load(args)
        else:
            t.start(["sumo", *args])
            _ACTIVE["started"] = True
        edges = list(self.scenario.edges)
        for i in range(len(edges)):  # one route per start edge (departPos is per edge)
            t.route.add(f"{_ROUTE}_{i}", edges[i:])
        _add_ego_type(t, self.geometry.ego_speed, self.options.car_length)

    def _edge_at(self, s: float) -> tuple[int, float]:
        """(chain index of the edge under distance ``s``, position on it)."""
        x = 0.0
        for i, length in enumerate(self.scenario.lengths):
            if s < x + length or i == len(self.scenario.lengths) - 1:
                return i, s - x
            x += length
        return 0, s  # pragma: no cover - the loop always returns

    def _add_ego(self, vid: str, s: float, grid_lane: int) -> bool:
        """Queue ego ``vid`` at chain distance ``s`` in ``grid_lane``; True once SUMO inserted
        it (tries the following steps while the scenario's traffic blocks the spot)."""
        i, pos = self._edge_at(s)
        self.traci.vehicle.add(vid, f"{_ROUTE}_{i}", typeID=_EGO_TYPE,
                               departLane=str(grid_to_sumo_lane(grid_lane, self.lanes)),
                               departPos=repr(float(max(pos, 0.0))),
                               departSpeed=repr(float(self.geometry.ego_speed)))
        return False

    def _enter(self, vid: str) -> None:
        """Step until SUMO inserted ``vid`` (at most 50 s of the scenario's time)."""
        t = self.traci
        for _ in range(50):
            if vid in t.vehicle.getIDList():
                break
            t.simulationStep()
        else:
            raise UserError(f"{self.scenario.config}: the scenario's traffic blocked the ego's "
                            f"entry for 50 s")
        t.vehicle.setSpeedMode(vid, EGO_SPEED_MODE)
        t.vehicle.setLaneChangeMode(vid, EGO_LANE_CHANGE_MODE)
        t.vehicle.setSpeed(vid, self.geometry.ego_speed)

    def _along(self, vid: str) -> float | None:
        v = self.traci.vehicle
        off = self._offsets.get(v.getRoadID(vid))
        return None if off is None else off + v.getLanePosition(vid)

    def _read(self) -> None:
        v = self.traci.vehicle
        ego = self.ego
        x = self._along(ego)
        if x is not None:  # on an internal lane: keep the constant-speed prediction
            self.ego_x = x
            self.ego_lane = sumo_to_grid_lane(v.getLaneIndex(ego), self.lanes)
        L, wrap, half = self.lanes, self._wrap, self._wrap / 2
        window = {}
        for vid in v.getIDList():
            if vid == ego:
                continue
            xc = self._along(vid)
            if xc is None:
                continue
            dx = xc - self.ego_x
            if dx < -half:  # the chain is the grid's cyclic road
                dx += wrap
            index = v.getLaneIndex(vid)
            if 0 <= index < L:
                window[vid] = (L - 1 - index, dx)
        self.window = window

    def observation(self) -> GridObservation:
        return _window_observation(self)

    # -- the Session interface
    def reset(self, seed: int | None = None, start_row: int = 0,
              start_lane: int | None = None) -> GridObservation:
        """Reload the scenario, run its traffic ``warmup`` seconds, then insert the ego at
        terrain row ``start_row`` (chain distance ``start_row * row_length``) in grid lane
        ``start_lane`` (None: drawn)."""
        if seed is not None:
            self.rng = generator(seed)
        sumo_seed = draw_seed(self.rng)
        if start_lane is None:
            start_lane = int(self.rng.integers(self.lanes))
        self._load(sumo_seed)
        t = self.traci
        for _ in range(int(round(self.options.warmup / self.geometry.decision_period))):
            t.simulationStep()
        self._lap = 0
        self.ego = f"{EGO}{self._lap}"
        self.row = int(start_row) % self.road.rows
        self._add_ego(self.ego, self.row * self._row_length, int(start_lane))
        self._enter(self.ego)
        self.ego_x = self.row * self._row_length
        self._read()
        self._collided = False
        return self.observation()

    def act(self, action: int) -> tuple[bool, bool]:
        """One decision period (the scenario never ends a drive: the second value is
        False)."""
        t = self.traci
        v = t.vehicle
        ego = self.ego
        target = min(max(self.ego_lane + int(action) - 1, 0), self.lanes - 1)
        road = v.getRoadID(ego)
        if target != self.ego_lane and road in self._offsets:
            v.moveTo(ego, f"{road}_{grid_to_sumo_lane(target, self.lanes)}",
                     v.getLanePosition(ego))
        wrap = self.ego_x + self._row_length >= self._wrap - 1e-6
        nxt = f"{EGO}{self._lap + 1}"
        if wrap:  # the next lap's ego enters at the chain's start during this step
            self._add_ego(nxt, self.ego_x + self._row_length - self._wrap, target)
        t.simulationStep()
        collided = ego in t.simulation.getCollidingVehiclesIDList()
        if wrap:
            if ego in v.getIDList():
                v.remove(ego)
            self._enter(nxt)
            self.ego, self._lap = nxt, self._lap + 1
            self.ego_x = self.ego_x + self._row_length - self._wrap
        else:
            self.ego_x += self._row_length
        self._read()
        self.row = (self.row + 1) % self.road.rows
        return bool(collided), False

    def observe(self) -> GridObservation:
        return self.observation()

    def traffic(self) -> list[tuple[tuple[str, int], int, float]]:
        """The cars on the chain as ``((id, lap), grid lane, dx)``: a car met again on a
        later lap is a new arrival for the observer."""
        return [((vid, self._lap), lane, dx) for vid, (lane, dx) in self.window.items()]

    def insert(self, lane: int, dx: float) -> None:
        raise UserError(f"{self.scenario.config}: a scenario's traffic is its own demand; "
                        f"no car is inserted")


def session(road: Road, options: SumoOptions | None = None):
    """The process's SUMO session for ``road`` (reusing the running simulation): a
    :class:`ScenarioSession` when ``options.scenario`` is set or ``road`` was read from a
    ``.sumocfg``, else a :class:`SumoSession` on the private straight edge."""
    options = options or SumoOptions()
    if options.scenario is None and str(road.source).endswith(".sumocfg"):
        options = replace(options, scenario=road.source)
    s = _ACTIVE.get("session")
    if s is not None and s.road == road and s.options == options:
        return s
    if options.scenario is not None:
        return ScenarioSession(road, options)
    return SumoSession(road, options)


# --------------------------------------------------------------------------- drives
class SumoAdapter(Adapter):
    """The shared driver (:class:`lanegame.adapters.base.Adapter`) on the process's SUMO
    session (libsumo holds one simulation per process; :func:`session` reuses it)."""

    name = "sumo"

    def session(self, road: Road, options: SumoOptions | None = None):
        return session(road, options)


ADAPTER = SumoAdapter()
#: The adapter contract (:mod:`lanegame.adapters.registry`); signatures as in
#: :class:`lanegame.adapters.base.Adapter`.
drive_records = ADAPTER.drive_records
demo_features = ADAPTER.demo_features
drive_many = ADAPTER.drive_many
observed_arrivals = ADAPTER.observed_arrivals
traffic_options = SumoOptions.from_traffic
