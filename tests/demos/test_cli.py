"""``lanegame demos`` and ``lanegame basis --demos SET`` end to end on a tiny road: the set
gives basis the very ``mu_E`` of its own demonstrations, basis.csv says where it came from,
and a set a road cannot use is refused with one line."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from lanegame import cli
from lanegame.demos import load
from lanegame.evaluation.files import write_demonstrations as write
from lanegame.evaluation.files import write_policy

pytest.importorskip("minari")

TINY = ('name = "tiny"\nlanes = 3\nregion_length = 3\nspawn_probability = 0.5\n'
        'terrain = """\n#..\n.#.\n..#\n"""\n')
OTHER = ('name = "other"\nlanes = 3\nregion_length = 3\nspawn_probability = 0.5\n'
         'terrain = """\n..#\n.#.\n#..\n"""\n')
FOUR = ('name = "four"\nlanes = 4\nregion_length = 3\nspawn_probability = 0.5\n'
        'terrain = """\n#...\n.#..\n..#.\n"""\n')


@pytest.fixture(autouse=True)
def only_these_commands(monkeypatch):
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.demos", "lanegame.cli.basis"))


@pytest.fixture
def roads(tmp_path):
    out = {}
    for name, text in (("tiny", TINY), ("other", OTHER), ("four", FOUR)):
        p = tmp_path / f"{name}.toml"
        p.write_text(text)
        out[name] = str(p)
    return out


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_basis_from_the_set_equals_basis_own_demos(tmp_path, roads, capsys):
    code, out, err = run(capsys, "demos", roads["tiny"], "--episodes", "6", "--steps", "300",
                         "--seed", "4", "--out", str(tmp_path / "set"))
    assert code == 0, err
    assert "minari.load_dataset('lanegame/tiny/expert-v0')" in out
    manifest = json.loads((tmp_path / "set" / "manifest.json").read_text())
    assert manifest["dataset_id"] == "lanegame/tiny/expert-v0" and manifest["episodes"] == 6
    common = ["--iterations", "10", "--no-figures", "--seed", "4"]
    code, _, err = run(capsys, "basis", roads["tiny"], "--demos", "6", "--demo-steps", "300",
                       *common, "--out", str(tmp_path / "ref"))
    assert code == 0, err
    # no ROAD: the set's own road is learned
    code, out, err = run(capsys, "basis", "--demos", str(tmp_path / "set"), *common,
                         "--out", str(tmp_path / "fromset"))
    assert code == 0, err
    ref = json.loads((tmp_path / "ref" / "manifest.json").read_text())
    got = json.loads((tmp_path / "fromset" / "manifest.json").read_text())
    assert np.array_equal(ref["mu_E"]["tiny"], got["mu_E"]["tiny"])  # bit for bit
    a = pd.read_csv(tmp_path / "ref" / "basis.csv")
    b = pd.read_csv(tmp_path / "fromset" / "basis.csv")
    same = [c for c in a.columns if c not in ("seconds", "demo_source")]
    pd.testing.assert_frame_equal(a[same], b[same])
    assert a.demo_source[0] == "expert on grid"
    assert b.demo_source[0] == f"set {tmp_path / 'set'} (expert on grid)"
    pa = np.load(tmp_path / "ref" / "policies" / "tiny.npz")["table"]
    pb = np.load(tmp_path / "fromset" / "policies" / "tiny.npz")["table"]
    assert np.array_equal(pa, pb)


def test_behaviour_cloning_learns_from_a_set(tmp_path, roads, capsys):
    assert run(capsys, "demos", roads["tiny"], "--episodes", "3", "--steps", "200",
               "--out", str(tmp_path / "set"))[0] == 0
    code, _, err = run(capsys, "basis", roads["tiny"], "--demos", str(tmp_path / "set"),
                       "--learner", "bc", "--no-figures", "--out", str(tmp_path / "b"))
    assert code == 0, err
    table = pd.read_csv(tmp_path / "b" / "basis.csv")
    assert table.learner[0] == "bc" and table.demos[0] == 3
    # the expert is deterministic off ties: cloning it scores like it
    assert table.apprentice_reward[0] == pytest.approx(table.expert_reward[0], abs=0.05)


def test_random_and_policy_file_sets(tmp_path, roads, capsys):
    assert run(capsys, "demos", roads["tiny"], "--policy", "random", "--episodes", "2",
               "--steps", "50", "--out", str(tmp_path / "r"))[0] == 0
    demos = load(tmp_path / "r")
    assert demos.source["policy"] == "random"
    assert set(np.unique(demos.action)) == {0, 1, 2}
    from lanegame.grid import expert_policy
    from lanegame.scenarios import load_road

    road = load_road(roads["tiny"])
    write_policy(expert_policy(road.terrain, 3, name="mine"), tmp_path / "mine.npz")
    assert run(capsys, "demos", roads["tiny"], "--policy", str(tmp_path / "mine.npz"),
               "--episodes", "2", "--steps", "50", "--out", str(tmp_path / "p"))[0] == 0
    assert (tmp_path / "p" / "minari" / "lanegame" / "tiny" / "mine-v0").is_dir()


def test_refused_sets_one_line(tmp_path, roads, capsys, one_line_error):
    assert run(capsys, "demos", roads["tiny"], "--episodes", "2", "--steps", "20",
               "--out", str(tmp_path / "set"))[0] == 0
    s = str(tmp_path / "set")
    code, _, err = run(capsys, "basis", roads["four"], "--demos", s, "--out", str(tmp_path / "x"))
    one_line_error(code, err, f"--demos: {s}: lanes: the set has 3, road four has 4")
    code, _, err = run(capsys, "basis", "R1", "R2", "--demos", s, "--out", str(tmp_path / "x"))
    one_line_error(code, err, "a set demonstrates one road")
    code, _, err = run(capsys, "basis", "--demos", str(tmp_path / "nothing"),
                       "--out", str(tmp_path / "x"))
    one_line_error(code, err, "not a Minari dataset id")
    # actions outside {0, 1, 2}
    demos = load(s)
    bad = replace(demos, action=np.full_like(demos.action, 7))
    write(bad, tmp_path / "bad")
    code, _, err = run(capsys, "basis", "--demos", str(tmp_path / "bad"),
                       "--out", str(tmp_path / "x"))
    one_line_error(code, err, "episode 0, step 0: action 7 outside {0, 1, 2}")
    assert not (tmp_path / "x").exists()
    # a different road of the same shape is learned, with a note
    code, out, err = run(capsys, "basis", roads["other"], "--demos", s, "--iterations", "2",
                         "--no-figures", "--out", str(tmp_path / "o"))
    assert code == 0, err
    assert "the set was recorded on tiny; learning other" in out


def test_demos_bad_input(tmp_path, roads, capsys, one_line_error):
    code, _, err = run(capsys, "demos", roads["tiny"], "--policy", "nope",
                       "--out", str(tmp_path / "x"))
    one_line_error(code, err, "--policy: nope: not expert, random or an existing policy file")
    code, _, err = run(capsys, "demos", "--out", str(tmp_path / "x"))
    one_line_error(code, err, "ROAD")
    code, _, err = run(capsys, "demos", "--from-fcd", str(tmp_path / "t.xml"),
                       "--out", str(tmp_path / "x"))
    one_line_error(code, err, "--from-fcd: needs --scenario")
    assert not (tmp_path / "x").exists()


def test_without_minari_one_line_before_driving(tmp_path, roads, capsys, monkeypatch,
                                                one_line_error):
    import sys

    monkeypatch.setitem(sys.modules, "minari", None)  # `import minari` raises ImportError
    code, out, err = run(capsys, "demos", roads["tiny"], "--out", str(tmp_path / "x"))
    one_line_error(code, err, "need Minari", "lanegame[demos]")
    assert out == "" and not (tmp_path / "x").exists()


@pytest.mark.parametrize("command", ["demos", "record"])
def test_help_is_plain_text_with_defaults(command, capsys, monkeypatch):
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.demos", "lanegame.cli.record"))
    assert cli.main([command, "--help"]) == 0
    text = capsys.readouterr().out
    for markup in ("``", ":mod:", ":class:", ":func:", "%%"):
        assert markup not in text, markup
    flat = " ".join(text.split())
    for needle in ("(default 500", "(default 2500", "--from-fcd") if command == "demos" \
            else ("(default 3)", "--keys", "Esc"):
        assert needle in flat, needle
