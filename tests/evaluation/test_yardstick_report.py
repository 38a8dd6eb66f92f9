"""The reports open with the demonstrator (docs/model.md sections 5.6, 5.7): an evaluate run
on the grid writes front.csv, fronts/, expert.csv and model_check.csv, its report's verdict
opens with "as good as the demonstrator" and shows the fronts; a highway-env run sets every
composite against the demonstrator by the paired t interval; a basis learned from a user's
demonstration set gets the note that the yardstick is the built-in demonstrator."""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pytest

from lanegame import cli
from lanegame.evaluation.yardstick import provenance_line

TINY = ["--iterations", "4", "--refresh-every", "2", "--no-nature-table"]


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_grid_evaluate_and_report_open_with_the_demonstrator(capsys, tmp_path, basis_dir):
    out = tmp_path / "ev"
    code, stdout, err = run(capsys, "evaluate", "--basis", str(basis_dir), "--roads", "road1",
                            "road2", "--steps", "60", "--replicates", "3", *TINY,
                            "--collision-tolerance", "0.001", "--out", str(out))
    assert code == 0, err
    assert stdout.startswith("As good as the demonstrator in both criteria")
    assert "collisions within +0.001 per step" in stdout
    front = pd.read_csv(out / "front.csv")
    assert set(front.road) == {"road1", "road2"} and (front.plans >= 6).all()
    for road in ("road1", "road2"):
        assert (out / "fronts" / f"{road}.png").read_bytes()[:4] == b"\x89PNG"
    gaps = pd.read_csv(out / "gaps.csv")
    assert gaps.front_excess.notna().all() and gaps.as_good_as_expert.notna().all()
    ex = pd.read_csv(out / "expert.csv")
    assert set(ex.method) == {"exact"} and len(ex) == 3 * 2 * (len(gaps) // 2 - 1)
    mc = pd.read_csv(out / "model_check.csv")
    assert len(mc) == 3 * len(gaps)
    man = json.loads((out / "manifest.json").read_text())
    assert man["config"]["collision_tolerance"] == 0.001
    code, _, err = run(capsys, "report", str(out))
    assert code == 0, err
    md = (out / "report.md").read_text()
    verdict = md.split("## Verdict", 1)[1]
    # the verdict's first line is the demonstrator's, per composite, with the tolerance used
    first = [ln for ln in verdict.splitlines() if ln.strip()][0]
    assert "As good as the demonstrator in both criteria" in first
    assert "composite-gpi on" in first and "of 2 roads" in first
    assert "+0.001 per step" in first
    assert "the demonstrator none" in verdict
    assert "The demonstrator as the yardstick, and the exact front" in md
    assert "fronts" in md and "the front's cost per road" in md
    assert "inside the drives' 95% interval in" in md


def test_provenance_of_a_users_demonstrations(tmp_path, basis_dir):
    assert provenance_line(basis_dir) is None  # the stand-in basis has no manifest
    b = tmp_path / "b"
    shutil.copytree(basis_dir, b)
    (b / "manifest.json").write_text(json.dumps({"config": {"demo_set": "mydrives"}}))
    line = provenance_line(b)
    assert line is not None and "built-in demonstrator" in line and "mydrives" in line
    (b / "manifest.json").write_text(json.dumps({"config": {"demo_set": None}}))
    assert provenance_line(b) is None


@pytest.mark.highway
def test_highway_composites_against_the_demonstrator(capsys, tmp_path, basis_dir):
    out = tmp_path / "hw"
    code, _, err = run(capsys, "evaluate", "--basis", str(basis_dir), "--roads", "road1",
                       "--backend", "highway", "--steps", "20", "--replicates", "3", *TINY,
                       "--out", str(out))
    assert code == 0, err
    m = pd.read_csv(out / "metrics.csv")
    assert "expert" in set(m.policy) and (m.backend == "highway").all()
    assert not (out / "front.csv").exists()  # no exact model of a simulator
    ex = pd.read_csv(out / "expert.csv")
    assert set(ex.method) == {"paired t"}
    assert set(ex.metric) == {"off_paved_rate", "collision_rate", "reward_per_step"}
    t = m.set_index("policy")
    r = ex[(ex.policy == "composite-gpi") & (ex.metric == "collision_rate")].iloc[0]
    assert r["diff"] == pytest.approx(t.at["composite-gpi", "collision_rate"]
                                      - t.at["expert", "collision_rate"], abs=1e-12)
    comp = pd.read_csv(out / "comparisons.csv")
    assert set(comp.method) == {"paired t"}
    code, _, err = run(capsys, "report", str(out))
    assert code == 0, err
    md = (out / "report.md").read_text()
    assert "On highway (thesis traffic), collisions per step" in md
    assert "Against the demonstrator (paired 95% t, per road)" in md
