"""``lanegame reproduce --quick``: the whole chain with tiny budgets on a stand-in basis, the
report's files and computed statements, and its errors."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from lanegame import cli
from lanegame.evaluation.reproduction import statements


@pytest.fixture(autouse=True)
def only_my_commands(monkeypatch):
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.reproduce",))


def test_reproduce_quick(capsys, tmp_path, basis_dir, rendered_widths):
    out = tmp_path / "r"
    code = cli.main(["reproduce", "--quick", "--basis", str(basis_dir), "--out", str(out)])
    stdout, err = capsys.readouterr()
    assert code == 0, err
    assert f"report: {out}/report.md and {out}/report.html" in stdout
    assert "step 2/4" in err and "step 3/4" in err  # progress on stderr
    # every figure was drawn as its composition arrived: no empty bar of jobs at the end
    assert "0job" not in err and "job/s" not in err.split("step 4/4", 1)[1]
    for f in ("report.md", "report.html", "manifest.json", "evaluation/metrics.csv",
              "evaluation/table_c1.csv", "experiments/road1-R7R8/figure.png",
              "experiments/road1/composite.npz", "report/figure_4_24.png"):
        assert (out / f).is_file(), f
    md = (out / "report.md").read_text()
    # it opens with the verdict, then the computed comparison, then the thesis tables
    heads = [line[3:] for line in md.splitlines() if line.startswith("## ")]
    assert heads[0] == "Verdict"
    assert (heads.index("Where we agree and where we differ")
            < heads.index("Tables C.1 and C.2: lanegame beside the thesis"))
    assert md.index("*Table C.1: off-paved rate*") < md.index("*Table C.2: collision rate*")
    assert "of 1 roads; the thesis: 1 of 1 (Table C.1)" in md
    assert "worst-case reward" in md
    # the command prints the report's verdict and statements (the worst case over nature
    # among them), as the report has them
    section = md.split("## Where we agree and where we differ", 1)[1].split("\n## ", 1)[0]
    listed = [line[2:] for line in section.splitlines() if line.startswith("- ")]
    printed = stdout.splitlines()
    assert len(listed) > 3 and printed[-len(listed) - 2:-2] == listed
    verdict = printed[:-len(listed) - 2]
    assert 1 <= len(verdict) <= 5 and all(v in md for v in verdict)
    page = (out / "report.html").read_text()
    # Figures 4.24/4.25, the thesis-vs-ours scatter and the 2 experiments' figures
    assert page.count("data:image/png;base64,") == 5
    assert 'src="report/' not in page  # self-contained
    # read at 100% on a 1280 px screen: every figure at least 300 px wide (the experiments'
    # too, their gate panel on a row of its own), no table wider than its room
    found = rendered_widths(out / "report.html", 1280)
    assert len(found["images"]) == 5 and min(i["width"] for i in found["images"]) >= 300
    assert all(t["width"] <= t["room"] + 0.5 for t in found["tables"]), found["tables"]
    man = json.loads((out / "manifest.json").read_text())
    assert man["config"]["quick"] is True and man["times"]["total"] > 0
    # the evaluation reused the experiment's full-basis composite
    comp = json.loads((out / "evaluation" / "compositions" / "road1" / "manifest.json")
                      .read_text())
    assert comp["config"]["use"] == [f"R{i}" for i in range(1, 9)]
    # ... both composites, so step 3 composed nothing again (it was handed step 2's result)
    assert ((out / "evaluation" / "compositions" / "road1" / "manifest.json").read_bytes()
            == (out / "experiments" / "road1" / "manifest.json").read_bytes())
    assert (out / "evaluation" / "composites" / "road1_purified.npz").is_file()
    assert (out / "evaluation" / "composites" / "road1_assigned.npz").is_file()
    # the assigned composite, the oracle's gap table and the search cost are reported
    gaps = pd.read_csv(out / "evaluation" / "gaps.csv")
    assert set(gaps.policy) >= {"composite", "composite-assigned", "composite-gpi",
                                "composite-gated", "optimal"}
    assert (out / "evaluation" / "composites" / "road1_gpi.npz").is_file()
    assert (out / "evaluation" / "composites" / "road1_gated.npz").is_file()
    search = pd.read_csv(out / "evaluation" / "assignment_search.csv")
    assert list(search.road) == ["road1"] and search.evaluations[0] > 0
    assert "The assigned composite" in md and "random-to-optimal gap" in md
    assert "The GPI composite" in md and "The gated composite" in md
    assert "Exact assignment search: cost per road" in md
    assert "Settings behind these numbers" in md and "T = 20 Hedge iterations, tuned step" in md


def test_reproduce_bad_basis(capsys, tmp_path):
    code = cli.main(["reproduce", "--quick", "--basis", str(tmp_path / "nope"), "--out",
                     str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.strip().startswith("lanegame: error: ")
    assert "no such directory" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_statements_are_computed():
    rows = []
    for road, comp, prim in (("road10", 0.9, 0.7), ("road11", 0.5, 0.7)):
        # the oracle is not a primitive: the composite is not measured against it
        for pol, reward, coll in (("composite", comp, 0.02), ("R1", prim, 0.01),
                                  ("R3", prim - 0.1, 0.05), ("optimal", 1.0, 0.03)):
            rows.append({"road": road, "policy": pol, "reward_per_step": reward,
                         "reward_ci95": 0.01, "off_paved_rate": 1 - reward,
                         "collision_rate": coll})
    s = statements(pd.DataFrame(rows), None)
    assert s[0].startswith("The composite's reward per step is at least every primitive's "
                           "(within its 95% interval) on 1 of 2 roads; not on road11")
    assert "on 1 of 2 roads; the thesis: 2 of 2" in s[1]
    assert any("On road10 the composite's off-paved rate is below" in x for x in s)
    assert any("On road11 the composite's off-paved rate is not below" in x for x in s)
    assert any("within the primitives' range on 2 of 2 roads" in x for x in s)
    assert any("optimal 0.0300" in x and "primitives 0.0300" in x for x in s)


def test_the_config_reads_the_suite_when_made_not_when_imported():
    import subprocess
    import sys

    # with the suite reader broken, importing the module still works; making a config
    # with the default roads is what reads the thesis suite
    code = ("import lanegame.scenarios as s\n"
            "def boom(*a, **k): raise RuntimeError('suite read')\n"
            "s.load_suite = boom\n"
            "import lanegame.pipeline.reproduce as r\n"
            "r.quick_config()\n"
            "try:\n    r.ReproduceConfig()\nexcept RuntimeError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "suite read"


def test_quick_config_is_the_basis_commands_tiny_budget():
    from lanegame.pipeline.basis import BasisConfig
    from lanegame.pipeline.reproduce import ReproduceConfig, quick_config
    from lanegame.scenarios import load_suite

    assert quick_config().basis == BasisConfig(iterations=3, demos=10, demo_steps=50,
                                               figures=False)
    assert ReproduceConfig().roads == tuple(load_suite("thesis").roads)
    assert ReproduceConfig().basis == BasisConfig()
