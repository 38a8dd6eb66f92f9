"""The example SUMO scenario (five_lane: a 600 m, 5-lane chain of four edges of 90-210 m with
flows of its own) end to end: ``roads``, ``calibrate``, ``evaluate --backend sumo --scenario``
(the user's network and demand), the grid with the scenario's calibrated traffic, ``report``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lanegame import cli

pytestmark = pytest.mark.sumo

CFG = Path(__file__).resolve().parents[2] / "src/lanegame/scenarios/sumo/five_lane.sumocfg"
TINY = ["--iterations", "4", "--refresh-every", "2", "--no-nature-table"]


def run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return out


def test_example_scenario_end_to_end(capsys, tmp_path, basis_dir):
    out = run(capsys, "roads", CFG)
    assert "five_lane" in out and "20 x 5" in out  # 600 m of 30 m rows, not 4 edge rows
    # the road the grid sees: which rows each edge became, and the terrain
    assert ("approach 90 m -> rows 1-3, bend 120 m -> rows 4-7, works 180 m -> rows 8-13, "
            "exit 210 m -> rows 14-20") in out
    assert "    8 ##..." in out and "   20 #...#" in out

    cal = tmp_path / "cal"
    out = run(capsys, "calibrate", CFG, "--steps", "300", "--seed", "1", "--out", cal)
    c = json.loads((cal / "calibration.json").read_text())
    assert c["backend"] == "sumo" and c["traffic"] == "scenario" and c["roads"] == ["five_lane"]
    # the scenario's own flows reach the window (0.26 vehicles/s enter the chain)
    assert 0.1 < c["spawn_probability"] < 0.9 and c["arrivals"] > 30
    assert np.isclose(sum(c["lane_weights"]), 1.0)

    ev = tmp_path / "ev"
    run(capsys, "evaluate", "--basis", basis_dir, "--backend", "sumo", "--scenario", CFG,
        "--steps", "60", "--replicates", "2", *TINY, "--out", ev)
    m = pd.read_csv(ev / "metrics.csv")
    assert set(m.road) == {"five_lane"} and set(m.traffic) == {"scenario"}
    # the five composites, the oracle, the demonstrator and the eight primitives, one row each
    assert set(m.policy) == {"composite-assigned", "composite-gpi", "composite-gated",
                             "composite", "composite-purified", "optimal", "expert",
                             *(f"R{i}" for i in range(1, 9))}
    assert len(m) == 15 and (m.backend == "sumo").all() and (m.steps == 60).all()
    assert m.off_paved_rate.between(0, 1).all() and m.collision_rate.between(0, 1).all()
    manifest = json.loads((ev / "manifest.json").read_text())
    assert manifest["config"]["traffic"] == "thesis"  # --traffic left at its default

    grid = tmp_path / "grid"
    run(capsys, "evaluate", "--basis", basis_dir, "--roads", CFG, "--calibrated",
        cal / "calibration.json", "--steps", "60", "--replicates", "2", *TINY, "--out", grid)
    g = pd.read_csv(grid / "metrics.csv")
    assert (g.backend == "grid").all() and set(g.traffic) == {"scenario"}

    run(capsys, "report", ev)
    text = (ev / "report.md").read_text()
    assert "five_lane" in text and (ev / "report.html").is_file()


def test_a_mode_on_a_scenario_is_refused(capsys, tmp_path, basis_dir):
    code = cli.main(["evaluate", "--basis", str(basis_dir), "--backend", "sumo", "--scenario",
                     str(CFG), "--traffic", "krauss", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and "drives its own demand" in err and len(err.strip().splitlines()) == 1
    code = cli.main(["evaluate", "--basis", str(basis_dir), "--scenario", "x.net.xml",
                     "--out", str(tmp_path / "y")])
    assert code == 2 and "expected a SUMO configuration" in capsys.readouterr().err
