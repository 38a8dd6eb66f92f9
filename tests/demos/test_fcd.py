"""SUMO trajectories as demonstrations: SUMO writes the FCD trace of a live adapter drive on
the example scenario (``--fcd-output`` on the same run), ``lanegame demos --from-fcd`` reads
it back, and the discretised demonstration matches the adapter's record step for step."""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import resources

import numpy as np
import pytest

from lanegame import cli
from lanegame.errors import SettingError, UserError

pytestmark = pytest.mark.sumo
pytest.importorskip("minari")  # the demos extra; SUMO itself is the marker's

from lanegame.adapters.base import drive  # noqa: E402
from lanegame.adapters.sumo import ScenarioSession, SumoOptions  # noqa: E402
from lanegame.demos import load  # noqa: E402
from lanegame.demos.fcd import FcdConfig, fcd_demos  # noqa: E402
from lanegame.grid import expert_policy  # noqa: E402
from lanegame.scenarios.sumocfg import load_scenario  # noqa: E402

CFG = str(resources.files("lanegame") / "scenarios" / "sumo" / "five_lane.sumocfg")
STEPS = 90  # four and a half laps of the 20-row chain (one ego vehicle per lap)


@dataclass(frozen=True)
class FcdOptions(SumoOptions):
    """The adapter's options plus SUMO's own ``--fcd-output`` and ``--collision-output`` of
    the run."""

    fcd_output: str = ""
    collision_output: str = ""

    def sumo_args(self, net, seed, config=False):
        return [*super().sumo_args(net, seed, config), "--fcd-output", self.fcd_output,
                "--collision-output", self.collision_output]


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    d = tmp_path_factory.mktemp("fcd")
    trace, collisions = str(d / "trace.xml"), str(d / "collisions.xml")
    road = load_scenario(CFG).road
    session = ScenarioSession(road, FcdOptions(scenario=CFG, fcd_output=trace,
                                               collision_output=collisions))
    records = drive(session, expert_policy(road.terrain, road.region_length), road.terrain,
                    road.region_length, STEPS, seed=11)
    laps = session._lap
    session.traci.close()  # SUMO flushes the trace
    return road, records, trace, ",".join(f"ego{k}" for k in range(laps + 1)), collisions


def test_fcd_matches_the_live_adapter_step_for_step(live, tmp_path, capsys):
    road, rec, trace, egos, collisions = live
    code = cli.main(["demos", "--from-fcd", trace, "--scenario", CFG, "--ego", egos,
                     "--collisions", collisions, "--out", str(tmp_path / "set")])
    out, err = capsys.readouterr()
    assert code == 0, err
    d = load(tmp_path / "set")
    assert d.n_episodes == 1 and d.n_steps == STEPS  # the laps are one drive
    assert d.source["kind"] == "trajectory" and d.source["ego"] == egos
    L = road.lanes
    live_terrain = np.zeros((STEPS, L))
    live_terrain[np.arange(STEPS), rec.lane[:, 0]] = rec.terrain[:, 0]
    assert np.array_equal(d.lane, rec.prev_lane[:, 0])
    assert np.array_equal(d.row, rec.row[:, 0])
    assert np.array_equal(d.action, rec.action[:, 0])
    assert np.array_equal(d.features[:, :L], live_terrain)
    # the nearest cars: SUMO writes positions with 2 decimals, which may move a car across a
    # cell boundary on a rare step (docs/demonstrations.md); on this run none does
    assert np.mean(d.config() == rec.config[:, 0]) >= 0.97
    # SUMO's collision output gives the adapter's collision flag (the scenario's lane-changing
    # traffic runs into the ego now and then: 3 contacts on this run)
    assert rec.collision.sum() >= 1
    assert np.array_equal(d.collision, rec.collision[:, 0])
    assert np.array_equal(d.features, np.column_stack(
        [live_terrain, np.where(rec.collision[:, 0], -1.0, 0.5)]))


def test_fcd_splits_a_two_lane_jump(tmp_path):
    # a hand-written trace: the ego jumps from SUMO lane 0 to lane 2 within one second
    sc = load_scenario(CFG)
    e = sc.edges[0]
    lines = ['<fcd-export>']
    for t, (index, pos) in enumerate([(0, 10.0), (2, 40.0), (2, 70.0), (2, 100.0)]):
        lines.append(f'  <timestep time="{t}.00">')
        lines.append(f'    <vehicle id="me" x="0" y="0" angle="90" type="t" speed="30" '
                     f'pos="{pos}" lane="{e}_{index}" slope="0"/>')
        lines.append('  </timestep>')
    lines.append('</fcd-export>')
    p = tmp_path / "jump.xml"
    p.write_text("\n".join(lines))
    d = fcd_demos(FcdConfig(str(p), CFG, "me"))
    L = sc.lanes
    # grid lanes: SUMO 0 -> L-1, SUMO 2 -> L-3; one lane per decision, then stay
    assert d.lane.tolist() == [L - 1, L - 2, L - 3]
    assert d.action.tolist() == [0, 0, 1]
    assert d.meta["lagged_decisions"] == [1]
    assert d.row.tolist() == [0, 1, 2]  # 10 m, 40 m, 70 m: rows by distance (30 m)


def test_fcd_errors(live, tmp_path):
    trace = live[2]
    with pytest.raises(SettingError, match="^ego: nobody: no such vehicle"):
        fcd_demos(FcdConfig(trace, CFG, "nobody"))
    bad = tmp_path / "bad.xml"
    bad.write_text("<fcd-export><timestep time='0'>")
    with pytest.raises(UserError, match="not a readable FCD trace|no <timestep>"):
        fcd_demos(FcdConfig(str(bad), CFG, "x"))
    with pytest.raises(UserError, match="no such file"):
        fcd_demos(FcdConfig(os.fspath(tmp_path / "none.xml"), CFG, "x"))
