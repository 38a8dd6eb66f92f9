"""Logged SUMO trajectories as demonstrations: ``lanegame demos --from-fcd trace.xml
--scenario my.sumocfg --ego VEH_ID``.

SUMO's floating car data (``sumo --fcd-output trace.xml``: per time step every vehicle's
lane and position) is read with ``sumolib.xml.parse``. The ego's trajectory is discretised with
the geometry the SUMO adapter's scenario session uses (:mod:`lanegame.adapters.sumo`,
``ScenarioSession``; docs/model.md section 8):

- the network's chain of edges is the road (:func:`lanegame.scenarios.sumocfg.load_scenario`);
  a vehicle's distance ``s`` along it is its edge's start offset plus its lane position;
- the decision row is ``Geometry.road_row(s)``: rows by distance (30 m per row);
- the lane is the SUMO lane index as a grid lane (grid lane 1 = the leftmost = SUMO's highest
  index); on a junction's internal lane the ego keeps its last lane and ``s`` advances by its
  speed, as the session's constant-speed prediction does;
- the nearest cars per lane come from the other vehicles in the same time step:
  ``dx = s_car - s_ego`` (cyclic over the chain, as the session takes it) through
  :func:`lanegame.adapters.geometry.discretise` and :func:`~lanegame.adapters.geometry.to_config`
  (the session's window offset and cell length, :func:`lanegame.adapters.sumo.sumo_geometry`);
- terrain comes from the road, i.e. from the network's ``terrain`` lane parameters.

One decision per ``Geometry.decision_period`` (1 s): a trace written at a finer step is
subsampled; a coarser one is refused. **Lane changes become actions**: from the decision lane
``l_t`` toward the next record's lane, one lane per decision (left = 0, stay = 1, right = 2).
A change of two or more lanes within one period is split over the following decisions: the
demonstration's lane follows the trace one lane per decision until it catches up (the grid
agent cannot jump lanes), so its lane lags the trace for the extra decisions. **Collisions**:
an FCD trace does not record them. With ``--collisions`` (SUMO's ``--collision-output`` of the
same run) a step collides when the ego was the collider or the victim of a collision reported
within it, as the adapter's flag; without it, when the lane the step ends in has a car in the
ego's own window row ``D`` (the grid's rule, thesis 4.2.1), which misses contacts the traffic
causes (a car changing lanes into the ego).

Each ``--ego`` vehicle (a comma-separated list gives several) is one episode: its records
from its first time step on the chain to its last; the last record is the episode's final
observation. A vehicle whose records begin within one decision period of the previous one's
end continues that episode: the SUMO adapter's scenario session drives a lap of the chain
per vehicle (``ego0``, ``ego1``, ...), so ``--ego ego0,ego1,ego2`` reads one such drive
back. The other egos of the list are never counted as traffic.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SettingError, UserError
from ..grid.space import car_space
from .format import Demonstrations

__all__ = ["FcdConfig", "check_inputs", "fcd_demos", "read_trace"]


@dataclass(frozen=True)
class FcdConfig:
    """Settings of ``lanegame demos --from-fcd``.

    trace: the FCD file (``sumo --fcd-output``)
    scenario: the ``.sumocfg`` the trace was driven on (its network is the road)
    ego: the vehicle id(s) whose trajectory is the demonstration (comma-separated: one
        episode each)
    collisions: SUMO's ``--collision-output`` of the same run (optional): a step collides
        when the ego is the collider or the victim of a collision reported within it
    """

    trace: str
    scenario: str
    ego: str
    collisions: str | None = None

    @property
    def egos(self) -> tuple[str, ...]:
        return tuple(e.strip() for e in self.ego.split(",") if e.strip())


def check_inputs(cfg: FcdConfig) -> None:
    """One-line :class:`SettingError` for a missing trace or scenario, before anything runs."""
    if not Path(cfg.trace).is_file():
        raise SettingError("trace", f"{cfg.trace}: no such file")
    from ..scenarios.sumocfg import is_scenario

    if not is_scenario(cfg.scenario) or not Path(cfg.scenario).is_file():
        raise SettingError("scenario", f"{cfg.scenario}: expected an existing SUMO "
                                       f"configuration (.sumocfg)")
    if not cfg.egos:
        raise SettingError("ego", "empty (name the vehicle to follow)")
    if cfg.collisions is not None and not Path(cfg.collisions).is_file():
        raise SettingError("collisions", f"{cfg.collisions}: no such file")


def read_collisions(path: str | os.PathLike) -> list[tuple[float, str, str]]:
    """SUMO's collision output as ``[(time, collider, victim)]``."""
    import sumolib

    try:
        return [(float(c.time), str(c.collider), str(c.victim))
                for c in sumolib.xml.parse(str(path), "collision")]
    except Exception as exc:
        raise UserError(f"{path}: not a readable SUMO collision output "
                        f"({type(exc).__name__})") from None


def _split_lane(lane_id: str) -> tuple[str, int]:
    edge, _, index = lane_id.rpartition("_")
    try:
        return edge, int(index)
    except ValueError:
        return lane_id, -1


def read_trace(path: str | os.PathLike, edges: set[str]):
    """The FCD trace as ``[(time, {vehicle id: (edge, SUMO lane index, lane position [m],
    speed [m/s])})]`` in time order; vehicles on lanes outside ``edges`` (junction lanes
    included) are kept with edge ``None`` so that the ego's gaps can be bridged."""
    try:
        import sumolib
    except ImportError:
        raise SettingError("trace", "reading an FCD trace needs sumolib (pip install "
                                    "'lanegame[sumo]')") from None
    out = []
    try:
        for ts in sumolib.xml.parse(str(path), "timestep"):
            vehicles = {}
            for v in (ts.vehicle or []) if ts.hasChild("vehicle") else []:
                lane = getattr(v, "lane", None)
                if lane is None:  # a person or a container record
                    continue
                edge, index = _split_lane(lane)
                vehicles[v.id] = (edge if edge in edges else None, index, float(v.pos),
                                  float(getattr(v, "speed", 0.0) or 0.0))
            out.append((float(ts.time), vehicles))
    except Exception as exc:  # sumolib raises the XML parser's errors as they come
        raise UserError(f"{path}: not a readable FCD trace "
                        f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
                        ) from None
    if not out:
        raise UserError(f"{path}: no <timestep> records (not an FCD trace?)")
    return out


def _decisions(trace, egos: tuple[str, ...], period: float, path: str
               ) -> list[list[tuple[float, dict, str]]]:
    """The episodes of ``egos``: per episode the time steps ``(time, vehicles, ego id)``, one
    per decision period. An id whose records begin within one period of the previous id's
    last record continues its episode (the lap handover of the SUMO adapter's scenario
    session: ``ego0``, ``ego1``, ...); otherwise it starts a new episode."""
    episodes: list[list[tuple[float, dict, str]]] = []
    for ego in egos:
        times = [(t, veh) for t, veh in trace if ego in veh]
        if not times:
            raise SettingError("ego", f"{ego}: no such vehicle in {path}")
        cur = episodes[-1] if episodes else None
        if cur is None or times[0][0] > cur[-1][0] + period + 1e-6:
            cur = []
            episodes.append(cur)
        while cur and cur[-1][0] >= times[0][0] - 1e-6:
            cur.pop()  # the next vehicle takes over from its first record on
        for t, veh in times:
            if cur and cur[-1][2] == ego:
                gap = t - cur[-1][0]
                if gap < period - 1e-6:
                    continue  # a finer trace: keep one record per decision period
                if gap > period + 1e-6:
                    if len(cur) > 1:
                        break  # the ego left the trace (or the trace skips)
                    raise UserError(f"{path}: records of {ego} are {gap:g} s "
                                    f"apart; the decision period is {period:g} s (write the "
                                    f"trace with --step-length {period:g})")
            cur.append((t, veh, ego))
    return episodes


def _episode(steps: list[tuple[float, dict, str]], egos: set[str], scenario, geometry, road,
             path: str, collisions: list[tuple[float, str, str]] | None = None) -> dict:
    L, D, N = road.lanes, road.region_length, road.rows
    offsets = scenario.offsets
    wrap = road.rows * geometry.row_length
    half = wrap / 2
    cell, offset = geometry.cell_length, geometry.window_offset
    space = car_space(L, D)
    from ..adapters.geometry import discretise, to_config

    s_prev = lane_prev = t_prev = None
    lanes, rows, cars, times = [], [], [], []
    for t, veh, ego in steps:
        edge, index, pos, speed = veh[ego]
        if edge is not None and 0 <= index < L:
            s, lane = offsets[edge] + pos, L - 1 - index
        elif s_prev is not None and t_prev is not None:  # a junction lane: the session's
            # constant-speed prediction
            s, lane = (s_prev + speed * (t - t_prev)) % wrap, lane_prev
        else:
            continue  # not on the road yet
        v_lanes, v_dx = [], []
        for vid, (e, i, p, _) in veh.items():
            if vid in egos or e is None or not 0 <= i < L:
                continue
            dx = offsets[e] + p - s
            if dx < -half:  # the chain is the grid's cyclic road
                dx += wrap
            v_lanes.append(L - 1 - i)
            v_dx.append(dx)
        c = discretise(lane, 0.0, np.array(v_lanes, dtype=np.int64),
                       np.array(v_dx, dtype=np.float64), L, D, cell, offset)
        near = [math.inf] * L  # the session's tie-break: each lane's nearest car into the window
        for k, d in zip(v_lanes, v_dx, strict=True):
            d -= offset
            if 0 <= d < D * cell and d < near[k]:
                near[k] = d
        config = to_config(space, c, np.array(near))
        lanes.append(lane)
        rows.append(geometry.road_row(s, N))
        cars.append(space.configs[config].astype(np.int64))
        times.append(t)
        s_prev, lane_prev, t_prev = s, lane, t
    if len(lanes) < 2:
        raise SettingError("ego", f"{steps[0][2]}: fewer than two records on the scenario's "
                                  f"road in {path} (no decision to learn from)")
    # actions: one lane per decision toward the trace's next lane (module docstring)
    T = len(lanes) - 1
    grid_lane = [lanes[0]]
    action = np.empty(T, dtype=np.int64)
    for k in range(T):
        a = int(np.sign(lanes[k + 1] - grid_lane[k])) + 1
        action[k] = a
        grid_lane.append(grid_lane[k] + a - 1)
    car_arr = np.array(cars, dtype=np.int64)
    new_lane = np.array(grid_lane[1:], dtype=np.int64)
    if collisions is None:  # the grid's rule on the cars seen at the decision
        collision = car_arr[np.arange(T), new_lane] == D
    else:  # SUMO's report: the ego was in a collision during the step (t_k, t_k+1]
        hit = sorted(t for t, a, b in collisions if a in egos or b in egos)
        collision = np.array([any(times[k] < t <= times[k + 1] + 1e-9 for t in hit)
                              for k in range(T)], dtype=bool)
    lagged = int(np.sum(np.array(grid_lane) != np.array(lanes)))
    return {"lane": np.array(grid_lane, dtype=np.int64), "row": np.array(rows, dtype=np.int64),
            "cars": car_arr, "action": action, "collision": collision, "times": times,
            "trace_lane": lanes, "lagged": lagged}


def fcd_demos(cfg: FcdConfig) -> Demonstrations:
    """The demonstration set of ``cfg.trace``'s ego vehicle(s) on ``cfg.scenario``'s road
    (module docstring)."""
    from ..adapters.sumo import SumoOptions
    from ..scenarios.sumocfg import load_scenario

    check_inputs(cfg)
    geometry = SumoOptions().geometry  # the SUMO adapter's (sumo_geometry())
    scenario = load_scenario(cfg.scenario, geometry.row_length)
    road = scenario.road
    trace = read_trace(cfg.trace, set(scenario.edges))
    collisions = read_collisions(cfg.collisions) if cfg.collisions is not None else None
    episodes = [_episode(steps, set(cfg.egos), scenario, geometry, road, cfg.trace, collisions)
                for steps in _decisions(trace, cfg.egos, geometry.decision_period, cfg.trace)]
    source = {"kind": "trajectory", "policy": "fcd", "backend": "sumo", "traffic": "scenario",
              "human": False, "trajectory": str(Path(cfg.trace).resolve()),
              "ego": ",".join(cfg.egos), "collisions": cfg.collisions}
    meta = {"times": [ep["times"] for ep in episodes],
            "lagged_decisions": [ep["lagged"] for ep in episodes],
            "geometry": geometry.as_dict()}
    return Demonstrations.from_episodes(road, episodes, source, None, meta)
