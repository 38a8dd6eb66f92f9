"""``lanegame report`` on a ``lanegame compose`` run: the composition's report, verdict first
and computed from the run read back, its figure above the tables; a road file of the user's
own is read back from the run's manifest."""

from __future__ import annotations

import json

import pytest

from lanegame import cli
from lanegame.evaluation.compose_report import is_composition_run, load_composition_report
from lanegame.evaluation.runs import load_composition


@pytest.fixture(scope="module")
def composed(basis_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("compose") / "c"
    code = cli.main(["compose", "road1", "--basis", str(basis_dir), "--use", "R1,R7,R8",
                     "--iterations", "6", "--out", str(out)])
    assert code == 0
    return out


def test_report_of_a_compose_run(composed, capsys):
    assert is_composition_run(composed)
    code = cli.main(["report", str(composed)])
    stdout = capsys.readouterr().out
    assert code == 0
    md = (composed / "report.md").read_text()
    heads = [line[3:] for line in md.splitlines() if line.startswith("## ")]
    assert heads[:2] == ["Verdict", "The composition"]
    assert md.index("![") < md.index("*games per region*")  # the figure above the tables
    rep = load_composition_report(composed)
    verdict = rep.sections[0].verdict
    assert 3 <= len(verdict) <= 5
    # printed as the report has it
    assert [line[2:] for line in stdout.splitlines() if line.startswith("- ")] == verdict
    rc = load_composition(composed)
    fw = rc.final_weights
    dominant = [rc.names[int(fw[r].argmax())] for r in range(fw.shape[0])]
    assert all(f"region {r + 1} {d} " in verdict[1] for r, d in enumerate(dominant))
    assert "R1, R7, R8" in verdict[0] and "6 Hedge iterations" in verdict[0]
    # the worst case counts nature's processes, not the distinct worst ones
    n = rc.nature.process.nunique()
    assert n == 12 and any(f"nature's {n} traffic processes" in v for v in verdict)
    # nothing but the report was added to the run
    assert sorted(p.name for p in composed.iterdir() if p.name.startswith("report")) == [
        "report", "report.html", "report.md"]


def test_a_road_file_is_read_back_from_the_manifest(basis_dir, tmp_path):
    road = tmp_path / "mine.toml"
    rows = "\n".join([".#...", "..#..", "...#.", "..#..", ".#..."] * 2)
    road.write_text(f'name = "mine"\nregion_length = 5\nlanes = 5\nspawn_probability = 0.5\n'
                    f'terrain = """\n{rows}\n"""\n')
    out = tmp_path / "c"
    assert cli.main(["compose", str(road), "--basis", str(basis_dir), "--use", "R1,R2",
                     "--iterations", "4", "--out", str(out)]) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["config"]["road_file"] == str(road)
    assert load_composition(out).road.name == "mine"
    assert cli.main(["report", str(out)]) == 0
