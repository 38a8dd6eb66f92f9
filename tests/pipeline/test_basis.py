"""The Phase 1 pipeline (thesis 4.3, Algorithm 2) called as a library: its config checks and
a basis directory written without the command line, equal to the command's."""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
import pytest

from lanegame import cli
from lanegame.errors import UserError
from lanegame.grid import Policy
from lanegame.pipeline.basis import BasisConfig, basis_roads, check_config, write_basis

TINY = ('name = "tiny"\nlanes = 3\nregion_length = 3\nspawn_probability = 0.5\n'
        'terrain = """\n#..\n.#.\n..#\n"""\n')


@pytest.mark.parametrize(("cfg", "needle"), [
    (BasisConfig(demos=1), "--demos: 1: at least 2 demonstrations"),
    (BasisConfig(iterations=0), "--iterations: 0: must be a positive integer"),
    (BasisConfig(learners=("mwal", "gail")), "--learner: 'gail': unknown learner"),
    (BasisConfig(solver="dp"), "--solver: 'dp': choose from exact, mc"),
    (BasisConfig(mc_epsilon=1.5), "--mc-epsilon: 1.5: must lie in [0, 1]"),
    (BasisConfig(learners=("bc",), demos_from="sumo"), "--learner: bc: needs state-action records"),
])
def test_check_config_refuses_unusable_settings(cfg, needle):
    with pytest.raises(UserError, match="^" + needle.split(":")[0]) as exc:
        check_config(cfg)
    assert needle in str(exc.value) and "\n" not in str(exc.value)


def test_check_config_passes_the_defaults():
    assert check_config(BasisConfig()) == BasisConfig()


def test_basis_roads_refuses_a_road_of_two_regions(tmp_path):
    road = tmp_path / "two.toml"
    road.write_text('name = "two"\nlanes = 2\nregion_length = 2\nspawn_probability = 0.5\n'
                    'terrain = """\n..\n..\n.#\n.#\n"""\n')
    with pytest.raises(UserError, match="two has 2 regions; a basis road is one region"):
        basis_roads([str(road)])
    assert [r.name for r in basis_roads(["R1", "R1", "R2"])] == ["R1", "R2"]


def test_write_basis_equals_the_command(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.basis",))
    tiny = tmp_path / "tiny.toml"
    tiny.write_text(TINY)
    assert cli.main(["basis", str(tiny), "--iterations", "3", "--demos", "10",
                     "--demo-steps", "50", "--no-figures", "--out", str(tmp_path / "cmd")]) == 0
    capsys.readouterr()
    out = tmp_path / "lib"
    out.mkdir()
    cfg = BasisConfig(iterations=3, demos=10, demo_steps=50, figures=False)
    table = write_basis(basis_roads([str(tiny)]), cfg, out, time.time(), progress=False)
    assert list(table.road) == ["tiny"]
    for d in (out, tmp_path / "cmd"):
        assert {p.name for p in d.iterdir()} >= {"basis.csv", "basis.parquet", "policies",
                                                 "manifest.json"}
    ours, theirs = (pd.read_csv(d / "basis.csv").drop(columns="seconds")
                    for d in (out, tmp_path / "cmd"))
    pd.testing.assert_frame_equal(ours, theirs)
    a, b = (Policy.load(d / "policies" / "tiny.npz") for d in (out, tmp_path / "cmd"))
    np.testing.assert_array_equal(a.table, b.table)
    assert not (out / ".finished-roads").exists()
