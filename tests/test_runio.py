"""The run-directory rule (``lanegame.runio.run_directory``), the size guard
(``lanegame.grid.size``), the shared option types and the plain ``--help`` of every command."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import pandas as pd
import pytest

from lanegame import cli
from lanegame.cli.options import memory, seed
from lanegame.errors import EnvironmentFault, SettingError, UserError
from lanegame.grid.size import check_size, configurations, estimate, human_bytes
from lanegame.grid.space import car_space
from lanegame.runio import (
    INCOMPLETE,
    RunComplete,
    atomic_write_text,
    read_checkpoint,
    run_directory,
    staging_dir,
)
from lanegame.scenarios import load_road


class Boom(Exception):
    pass


def _files(d):
    return sorted(p.name for p in d.iterdir()) if d.exists() else None


# -- the run-directory rule ----------------------------------------------------------------------
def test_new_directory_is_staged_then_moved(tmp_path):
    out = tmp_path / "a" / "run"
    with run_directory(out, "demo") as rd:
        assert rd.staging == staging_dir(out) and (rd.staging / INCOMPLETE).is_file()
        assert not out.exists()  # nothing appears in place before the run completes
        atomic_write_text(rd.staging / "x.csv", "1\n")
    assert (out / "x.csv").read_text() == "1\n" and not staging_dir(out).exists()
    assert not (out / INCOMPLETE).exists()


def test_an_empty_directory_is_used(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    with run_directory(out, "demo") as rd:
        atomic_write_text(rd.staging / "x.csv", "1\n")
    assert (out / "x.csv").is_file()


def test_a_previous_run_is_refused_then_replaced_as_a_whole(tmp_path):
    out = tmp_path / "run"
    with run_directory(out, "basis") as rd:
        atomic_write_text(rd.staging / "old.csv", "old\n")
    with (pytest.raises(UserError, match="holds a previous run; use `overwrite`"),
          run_directory(out, "basis")):
        pass
    with run_directory(out, "basis", overwrite=True) as rd:
        assert (out / "old.csv").is_file()  # the old run stays until the new one completes
        atomic_write_text(rd.staging / "new.csv", "new\n")
    assert _files(out) == [".lanegame-run", "new.csv"]


def test_a_failed_overwrite_keeps_the_old_run(tmp_path):
    out = tmp_path / "run"
    with run_directory(out, "compose") as rd:
        atomic_write_text(rd.staging / "old.csv", "old\n")
    with pytest.raises(Boom), run_directory(out, "compose", overwrite=True) as rd:
        atomic_write_text(rd.staging / "new.csv", "new\n")
        raise Boom
    assert _files(out) == [".lanegame-run", "old.csv"] and not staging_dir(out).exists()


def test_a_directory_that_is_not_a_run_is_never_replaced(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("precious\n")
    with (pytest.raises(UserError, match="not a lanegame run; nothing is replaced"),
          run_directory(tmp_path / "mine", "demo", overwrite=True)):
        pass
    assert _files(tmp_path / "mine") == ["thesis.tex"]


def test_a_failure_leaves_nothing_not_even_parents(tmp_path):
    out = tmp_path / "p" / "q" / "run"
    with pytest.raises(Boom), run_directory(out, "evaluate") as rd:
        atomic_write_text(rd.staging / "compositions" / "x.npz", "partial\n")
        raise Boom
    assert _files(tmp_path) == []


def test_an_interrupted_resumable_run_is_kept_and_resumed(tmp_path, capsys):
    out = tmp_path / "run"
    with (pytest.raises(KeyboardInterrupt) as caught,
          run_directory(out, "basis", resume=False) as rd):
        atomic_write_text(rd.staging / "R1.done", "1\n")
        raise KeyboardInterrupt
    staging = staging_dir(out)
    # said on the command's one "interrupted" line (lanegame.cli), not printed here
    assert caught.value.__notes__ == [
        f"the unfinished run is kept in {staging} (--resume finishes it)"]
    assert capsys.readouterr().err == ""
    assert (staging / INCOMPLETE).is_file() and (staging / "R1.done").is_file()
    with (pytest.raises(UserError, match="an unfinished run is in .*`resume`"),
          run_directory(out, "basis", resume=False)):
        pass
    with run_directory(out, "basis", resume=True) as rd:
        assert rd.resumed and (rd.staging / "R1.done").is_file()
        atomic_write_text(rd.staging / "R2.done", "2\n")
    assert _files(out) == [".lanegame-run", "R1.done", "R2.done"] and not staging.exists()


def _tree(root):
    return {str(p.relative_to(root)): (p.lstat().st_mode, p.lstat().st_mtime_ns)
            for p in sorted(root.rglob("*"))}


def test_resume_of_a_complete_run_says_so_and_changes_nothing(tmp_path):
    out = tmp_path / "run"
    with run_directory(out, "evaluate", resume=False) as rd:
        atomic_write_text(rd.staging / "a", "a\n")
    before = _tree(tmp_path)
    with pytest.raises(RunComplete, match="run: the run is complete"), \
            run_directory(out, "evaluate", resume=True):
        pass
    assert _tree(tmp_path) == before
    # another command's run is not "finished" by --resume
    with pytest.raises(UserError, match="holds a `lanegame evaluate` run"), \
            run_directory(out, "basis", resume=True):
        pass
    assert _tree(tmp_path) == before


def test_resume_of_a_complete_run_with_work_left_continues_it(tmp_path):
    # a batch whose ledger holds failed tasks: the complete run is continued in place
    out = tmp_path / "run"
    with run_directory(out, "batch", resume=False) as rd:
        atomic_write_text(rd.staging / "a", "a\n")
    with run_directory(out, "batch", resume=True, unfinished=lambda p: True) as rd:
        assert rd.resumed and (rd.staging / "a").is_file() and not out.exists()
    assert (out / "a").is_file()


def test_a_dangling_link_is_refused_before_the_work(tmp_path):
    (tmp_path / "link").symlink_to(tmp_path / "gone")
    with pytest.raises(SettingError, match="link: out: a symbolic link to .*gone, which does "
                                           "not exist") as e, run_directory(tmp_path / "link",
                                                                            "demo"):
        pass
    assert e.value.setting == "out" and e.value.path == str(tmp_path / "link")
    assert e.value.worded("--out").startswith(f"{tmp_path / 'link'}: --out: a symbolic link")
    assert _files(tmp_path) == ["link"]


@pytest.mark.parametrize("path, message", [
    ("", "empty path"), ("  ", "empty path"), (None, "empty path"),
    ("afile", "is an existing file"), ("afile/sub", "afile is a file, not a directory"),
])
def test_bad_paths(tmp_path, monkeypatch, path, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    with pytest.raises(UserError, match=message), run_directory(path, "demo"):
        pass
    assert _files(tmp_path) == ["afile"]


def test_an_uncreatable_directory_is_an_environment_fault(tmp_path):
    with (pytest.raises(EnvironmentFault, match="^/proc/x: cannot create"),
          run_directory("/proc/x", "demo")):
        pass
    assert EnvironmentFault("x").exit_status == 1 and UserError("x").exit_status == 2


def test_a_staging_directory_in_use_is_refused(tmp_path):
    out = tmp_path / "run"
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        with pytest.raises(KeyboardInterrupt), run_directory(out, "batch", resume=False) as rd:
            atomic_write_text(rd.staging / "ledger.sqlite", "x")
            raise KeyboardInterrupt
        marker = staging_dir(out) / ".lanegame-run"
        data = json.loads(marker.read_text())
        marker.write_text(json.dumps({**data, "pid": child.pid}))  # a live writer
        with (pytest.raises(UserError, match=f"a running lanegame \\(pid {child.pid}\\)"),
              run_directory(out, "batch", resume=True)):
            pass
    finally:
        child.kill()
        child.wait()
    with run_directory(out, "batch", resume=True) as rd:  # the writer is gone: resumable
        assert rd.resumed


def test_manifests_name_the_final_place(tmp_path):
    out = tmp_path / "run"
    with run_directory(out, "reproduce") as rd:
        atomic_write_text(rd.staging / "evaluation" / "manifest.json",
                          json.dumps({"basis_dir": str(rd.staging / "basis")}))
    assert json.loads((out / "evaluation" / "manifest.json").read_text()) == {
        "basis_dir": str(out / "basis")}


def test_basis_keeps_finished_roads_on_ctrl_c_and_resume_matches(tmp_path, monkeypatch,
                                                                   capsys):
    from lanegame.evaluation.basis_runs import PARTIAL
    from lanegame.pipeline import basis

    args = ["basis", "R1", "R2", "R3", "--demos", "4", "--demo-steps", "60", "--iterations", "3",
            "--no-figures"]
    assert cli.main([*args, "--out", str(tmp_path / "ref")]) == 0
    real, calls = basis.learn_road, []

    def interrupted(road, *a, **k):
        calls.append(road.name)
        if len(calls) == 3:
            raise KeyboardInterrupt  # Ctrl-C while the third road is learned
        return real(road, *a, **k)

    monkeypatch.setattr(basis, "learn_road", interrupted)
    out = tmp_path / "run"
    assert cli.main([*args, "--out", str(out)]) == 130
    staging = staging_dir(out)
    assert not out.exists() and _files(staging / PARTIAL) == ["R1.pkl", "R2.pkl"]
    monkeypatch.setattr(basis, "learn_road", real)
    capsys.readouterr()
    assert cli.main([*args, "--resume", "--out", str(out)]) == 0
    assert "resuming: 2 road(s) already finished (R1, R2)" in capsys.readouterr().out
    a = pd.read_csv(out / "basis.csv").drop(columns="seconds")
    b = pd.read_csv(tmp_path / "ref" / "basis.csv").drop(columns="seconds")
    pd.testing.assert_frame_equal(a, b)
    assert not staging.exists() and not (out / PARTIAL).exists()


def test_read_checkpoint_keeps_only_a_readable_result_of_its_type(tmp_path):
    import pickle

    good = tmp_path / "good.pkl"
    good.write_bytes(pickle.dumps({"road": "R1", "result": 3.5}))
    assert read_checkpoint(good, float) == {"road": "R1", "result": 3.5}
    assert read_checkpoint(good, str) is None  # another kind of result
    assert read_checkpoint(tmp_path / "absent.pkl", float) is None
    cut = tmp_path / "cut.pkl"
    cut.write_bytes(good.read_bytes()[:-3])  # truncated by a crash mid-write
    assert read_checkpoint(cut, float) is None
    other = tmp_path / "list.pkl"
    other.write_bytes(pickle.dumps([1, 2]))
    assert read_checkpoint(other, float) is None


# -- the size guard ------------------------------------------------------------------------------
@pytest.mark.parametrize("lanes, depth", [(2, 2), (3, 5), (5, 5), (5, 3), (6, 4)])
def test_configurations_match_the_enumerated_space(lanes, depth):
    assert configurations(lanes, depth) == car_space(lanes, depth).size


def test_known_sizes():
    assert configurations(5, 5) == 1546
    assert configurations(8, 10) == 12_975_561  # the 46 GiB policy table of an earlier version
    e = estimate(5, 5, 45)
    assert e.states == 1546 * 5 * 45 and e.bytes > 1546 * 5 * 45 * 3 * 8


def test_check_size_refuses_with_the_estimate_the_limit_and_what_to_reduce():
    road = load_road("road11")
    assert check_size(road, limit=2**30).configurations == 1546
    with pytest.raises(UserError) as exc:
        check_size(road, limit=2**20)
    text = str(exc.value)
    assert "road11" in text and "needs about" in text and "1.0 MiB" in text
    assert "1,546 car configurations x 5 lanes x 45 rows" in text
    assert text.endswith("reduce lanes or region_length")


def test_human_bytes():
    assert [human_bytes(n) for n in (12, 2048, 5 * 2**20, 46 * 2**30)] == [
        "12 B", "2.0 KiB", "5.0 MiB", "46 GiB"]


# -- option types --------------------------------------------------------------------------------
def test_option_types():
    assert memory("800M") == 800 * 2**20 and memory("4G") == 4 * 2**30
    assert memory("1.5GB") == 1_500_000_000 and memory("2GiB") == 2 * 2**30
    assert seed("0") == 0 and seed("7") == 7
    for bad, fn in (("-1", seed), ("x", seed), ("lots", memory), ("0", memory), ("5Q", memory)):
        with pytest.raises(argparse.ArgumentTypeError):
            fn(bad)


# -- help ----------------------------------------------------------------------------------------
COMMANDS = ["roads", "demo", "basis", "compose", "evaluate", "reproduce", "batch", "report",
            "sumo-net", "calibrate"]


@pytest.mark.parametrize("command", COMMANDS)
def test_help_is_plain_text_with_choices_and_defaults(command, capsys):
    assert cli.main([command, "--help"]) == 0
    text = capsys.readouterr().out
    # no Sphinx markup, and no file outside the repository (names split so that this test
    # file does not cite them itself)
    for markup in ("``", ":mod:", ":class:", ":func:", "%%", "MODEL" ".md", "DESIGN" ".md",
                   ".." "/shared"):
        assert markup not in text, markup
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    flat = " ".join(text.split())
    for action in sub.choices[command]._actions:
        if not action.option_strings or action.help == argparse.SUPPRESS:
            continue
        if action.choices is not None and action.metavar is not None:
            assert all(str(c) in flat for c in action.choices), action.dest
        if (action.default not in (None, False, argparse.SUPPRESS) and action.nargs != 0
                and not isinstance(action.default, list | tuple)):
            # shown by the formatter, or stated in the option's own words
            assert str(action.default) in flat or "default" in action.help, action.dest


def test_basis_help_shows_choices_and_defaults(capsys):
    cli.main(["basis", "--help"])
    flat = " ".join(capsys.readouterr().out.split())
    for part in ("{exact,mc}", "{tuned,thesis,optimistic}", "{grid,highway,sumo}",
                 "(default: exact)", "(default: tuned)", "(default: grid)",
                 "processes, one road each (default 1)"):
        assert part in flat, part


def test_environment_defaults_for_progress_off_a_terminal():
    code = ("import os, sys; from lanegame import cli; cli._quiet_progress_off_terminal(); "
            "print(os.environ.get('TQDM_POSITION'))")
    env = {k: v for k, v in os.environ.items() if not k.startswith("TQDM_")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout.strip()
    assert out == "0"  # stderr is a pipe here, not a terminal


def test_a_long_build_is_announced_before_it_starts(capsys):
    from types import SimpleNamespace

    big = SimpleNamespace(name="b77", source="b77.toml", lanes=7, region_length=7, rows=7)
    est = check_size(big, limit=2**40)
    err = capsys.readouterr().err
    assert est.configurations == 130_922
    assert err.startswith("lanegame: b77: building an exact model of 6,415,178 states")
    check_size(load_road("R3"), limit=2**40)
    assert capsys.readouterr().err == ""  # a small model is built without a word


def test_the_current_directory_as_out(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "here").mkdir()
    monkeypatch.chdir(tmp_path / "here")
    with run_directory(".", "demo") as rd:
        assert rd.staging == tmp_path / "here.incomplete"
        atomic_write_text(rd.staging / "x.csv", "1\n")
    assert (tmp_path / "here" / "x.csv").is_file()
    with pytest.raises(UserError, match="holds a previous run"), run_directory(".", "demo"):
        pass


def test_a_setting_error_names_its_settings_as_the_command_line_does():
    from lanegame.cli import option_of
    from lanegame.errors import name_settings

    e = SettingError("out", "holds a previous run; use `overwrite` to replace it", "runs/x")
    assert str(e) == "runs/x: out: holds a previous run; use `overwrite` to replace it"
    assert e.worded("--out", option_of) == ("runs/x: --out: holds a previous run; use "
                                            "--overwrite to replace it")
    # a field named otherwise on the command line; backquoted text that is not one word stays
    assert name_settings("`trace` of `demos_from` (`lanegame calibrate`)", option_of) == (
        "--from-fcd of --demos-from (`lanegame calibrate`)")
