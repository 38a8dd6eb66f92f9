"""Relative paths, run from a working directory of their own: every path an option or a
positional names is made absolute once, where the arguments are parsed
(:func:`lanegame.cli.options.absolute_paths`), so that a writer that joins a relative path
twice (pyarrow's partitioned writer did: ``x.incomplete/minari/.../data/x.incomplete/...``)
cannot lose a run; errors still show the paths as typed."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lanegame import cli
from lanegame.cli.options import absolute_paths, as_typed, path_actions, subcommand_parser

pytest.importorskip("minari")

from lanegame.demos import load


@pytest.fixture
def cwd(tmp_path, monkeypatch) -> Path:
    """A working directory ``tmp/work/here``: relative paths go down (``x``), stay (``./x``)
    and up (``../x``) from it."""
    here = tmp_path / "work" / "here"
    here.mkdir(parents=True)
    monkeypatch.chdir(here)
    return here


@pytest.mark.parametrize("out", ["r3_expert", "./dot", "../up", "deep/er/set"])
def test_demos_with_a_relative_out(cwd, out, capsys):
    code = cli.main(["demos", "R3", "--episodes", "2", "--steps", "10", "--out", out])
    err = capsys.readouterr().err
    assert code == 0, err
    demos = load(out)
    assert demos.n_episodes == 2 and demos.n_steps == 20 and demos.road == "R3"
    assert (cwd / out / "steps.parquet").is_file()
    assert not (cwd / f"{out}.incomplete").exists()


@pytest.mark.highway
def test_record_from_a_key_file_with_relative_paths(cwd, monkeypatch, capsys):
    """The drive runs first: a relative --out lost the recording after it (and a relative
    key file is read from where the command started)."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    (cwd.parent / "k.txt").write_text("1 left\n3 right\n")
    code = cli.main(["record", "R3", "--keys", "../k.txt", "--episodes", "1", "--steps", "6",
                     "--out", "rec"])
    err = capsys.readouterr().err
    assert code == 0, err
    demos = load(cwd / "rec")
    assert demos.n_episodes == 1 and demos.n_steps == 6
    assert demos.source["keys"] == str(cwd.parent / "k.txt")
    assert demos.action[1] == 0  # the press at 1 s: a change to the lane on the left


def test_demo_basis_compose_evaluate_with_relative_paths(cwd, basis_dir, capsys):
    """demo, a demonstration set learned by basis, compose and evaluate, every path relative
    (up and down), from the working directory; each writes where it was told."""
    assert cli.main(["demo", "R3", "--episodes", "2", "--steps", "10", "--out", "../d"]) == 0
    assert (cwd.parent / "d" / "demo.csv").is_file()
    assert cli.main(["demos", "R1", "--episodes", "2", "--steps", "20", "--out", "set"]) == 0
    assert cli.main(["basis", "R1", "--demos", "set", "--iterations", "2", "--no-figures",
                     "--out", "../b"]) == 0
    row = pd.read_csv(cwd.parent / "b" / "basis.csv").iloc[0]
    assert row["demos"] == 2 and "set" in row["demo_source"]
    shutil.copytree(basis_dir, cwd / "basis")
    assert cli.main(["compose", "road6", "--basis", "basis", "--iterations", "5",
                     "--out", "sub/comp"]) == 0
    assert (cwd / "sub" / "comp" / "composite.npz").is_file()
    assert cli.main(["evaluate", "--basis", "./basis", "--roads", "road6", "--steps", "20",
                     "--replicates", "2", "--out", "ev"]) == 0
    metrics = pd.read_csv(cwd / "ev" / "metrics.csv")
    assert set(metrics["road"]) == {"road6"} and len(metrics) > 8
    capsys.readouterr()


def test_an_error_names_the_path_as_typed(cwd, capsys):
    (cwd / "afile").write_text("x")
    assert cli.main(["demo", "R3", "--out", "../here/afile/sub"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("lanegame: error: ../here/afile") and str(cwd) not in err


# -- the resolution itself -----------------------------------------------------------------------
#: metavars of every option and positional that names no path
NOT_PATHS = {None, "N", "T", "S", "K", "R", "SIZE", "MODE", "ID", "NAME", "ADDRESS", "VEH_ID",
             "STEPS", "COMMAND", "R1,R2,...", "W", "B|off"}


def _commands() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_option_is_known_as_a_path_or_not():
    """A new option whose metavar names a path (DIR, FILE, FILE.xml...) is resolved; one
    this table does not know fails here until it is classified."""
    unknown = {}
    for name, p in _commands().items():
        kinds = path_actions(p)
        for a in p._actions:
            metavar = a.metavar if isinstance(a.metavar, str) else None
            if a.dest not in kinds and metavar not in NOT_PATHS and a.option_strings != [
                    "-h", "--help"]:
                unknown[f"{name} {a.dest}"] = metavar
    assert unknown == {}
    # the ones that matter, by name
    assert path_actions(_commands()["demos"]) == {
        "road": "name_or_path", "policy": "name_or_path", "scenario": "path",
        "from_fcd": "path", "collisions": "path", "out": "path"}
    assert path_actions(_commands()["record"]) == {"road": "name_or_path", "keys": "path",
                                                   "out": "path"}
    assert path_actions(_commands()["report"]) == {"run_dir": "path"}


def test_absolute_paths_keeps_names_counts_and_empty_values(cwd):
    (cwd / "R3").mkdir()  # a directory named like a built-in road: the road wins, as it reads
    (cwd / "mine.toml").write_text("")
    parser = subcommand_parser(cli.build_parser(), "evaluate")
    args = parser.parse_args(["--basis", "b/", "--roads", "R3", "thesis", "mine.toml", "no.toml",
                              "--out", "../x"])
    typed = absolute_paths(parser, args)
    assert args.basis == str(cwd / "b") and args.out == str(cwd.parent / "x")
    assert args.roads == ["R3", "thesis", str(cwd / "mine.toml"), "no.toml"]
    assert typed == {str(cwd / "b"): "b", str(cwd.parent / "x"): "../x",
                     str(cwd / "mine.toml"): "mine.toml"}
    args = parser.parse_args(["--basis", "/abs/b", "--out", "./a/b"])
    assert absolute_paths(parser, args) == {str(cwd / "a"): "a", str(cwd / "a" / "b"): "a/b"}
    basis = subcommand_parser(cli.build_parser(), "basis")
    args = basis.parse_args(["R1", "--demos", "12", "--out", ""])
    absolute_paths(basis, args)
    assert args.demos == 12 and args.out == ""
    args = basis.parse_args(["--demos", "lanegame/R3/human-v0", "--out", "o"])
    absolute_paths(basis, args)
    assert args.demos == "lanegame/R3/human-v0"  # a Minari id, not a file here


def test_as_typed_replaces_whole_paths_only():
    typed = {"/w/x": "x", "/w/x/basis": "../w/x/basis"}
    assert as_typed("/w/x.incomplete/demo.csv: cannot write", typed) == (
        "x.incomplete/demo.csv: cannot write")
    assert as_typed("/w/x/basis: not a basis; /w/xy and /a/w/x stay", typed) == (
        "../w/x/basis: not a basis; /w/xy and /a/w/x stay")
    assert np.array_equal(as_typed("no path", typed), "no path")
