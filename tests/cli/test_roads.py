"""``lanegame roads``: listing, --png and one-line errors (exit 2, nothing written)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import pytest

from lanegame import cli
from lanegame.scenarios import builtin_road_names

BAD_ROAD = 'name = "bad"\nlanes = 3\nregion_length = 2\nspawn_probability = 0.5\n' \
           'terrain = """\n#.#\n.x.\n"""\n'
_REAL_COMMANDS = cli._COMMANDS
GOOD_ROAD = 'name = "mine"\nlanes = 3\nregion_length = 2\nspawn_probability = 0.5\n' \
            'terrain = """\n#.#\n0.2 . -0.5\n"""\n'


@pytest.fixture(autouse=True)
def only_roads_command(monkeypatch):
    """Build the parser with this command alone, so other sub-commands under construction
    cannot break these tests."""
    monkeypatch.setattr(cli, "_COMMANDS", ("lanegame.cli.roads",))


def run(capsys, *argv):
    code = cli.main(["roads", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_lists_all_builtin_roads(capsys):
    code, out, err = run(capsys)
    assert code == 0 and not err
    header = out.splitlines()[0].split()
    for col in ("name", "regions", "D", "lane1", "lane5", "source"):
        assert col in header
    body = [line.split()[0] for line in out.splitlines()[1:len(builtin_road_names()) + 1]]
    assert body == builtin_road_names()
    assert "builtin:road11" in out


def test_lists_names_suites_and_files(capsys, tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(GOOD_ROAD)
    code, out, _ = run(capsys, "R3", "thesis", str(path), "R3")
    assert code == 0
    names = [line.split()[0] for line in out.splitlines()[1:]]
    assert names[:13] == ["R3"] + [f"road{i}" for i in range(1, 12)] + ["mine"]
    assert names.count("R3") == 1  # repeats listed once
    assert str(path) in out


def test_png_default_list(capsys, tmp_path):
    out_dir = tmp_path / "pngs"
    code, out, _ = run(capsys, "--png", str(out_dir))
    assert code == 0
    files = sorted(p.name for p in out_dir.iterdir() if not p.name.startswith("."))
    assert files == sorted(f"{n}.png" for n in builtin_road_names()) and len(files) == 19
    for f in (p for p in out_dir.iterdir() if not p.name.startswith(".")):
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert str(out_dir) in out


def test_png_numeric_file(capsys, tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(GOOD_ROAD)
    code, _, _ = run(capsys, str(path), "--png", str(tmp_path / "o"))
    assert code == 0 and (tmp_path / "o" / "mine.png").stat().st_size > 0


@pytest.mark.parametrize("item, needles", [
    ("R9", ["R9: unknown road", "road11", "thesis"]),
    ("missing.toml", ["missing.toml: no such file"]),
])
def test_bad_names(capsys, tmp_path, item, needles, one_line_error):
    code, _, err = run(capsys, "R1", item, "--png", str(tmp_path / "o"))
    one_line_error(code, err, *needles)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("text, needle", [
    (BAD_ROAD, "terrain row 2: unknown cell 'x'"),
    ("name = [\n", "malformed TOML"),
    (GOOD_ROAD.replace("lanes = 3", "lane = 3"), "lane: unknown key"),
    (GOOD_ROAD.replace("= 0.5", "= 2"), "spawn_probability: 2 outside [0, 1]"),
    ('name = "s"\nbasis = ["R1"]\nroads = ["R99"]\n', "roads: entry 1: 'R99'"),
])
def test_bad_file_writes_nothing(capsys, tmp_path, text, needle, one_line_error):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out_dir = tmp_path / "o"
    code, _, err = run(capsys, "R1", str(path), "--png", str(out_dir))
    one_line_error(code, err, str(path), needle)
    assert not out_dir.exists()


def test_same_name_different_roads(capsys, tmp_path, one_line_error):
    path = tmp_path / "r1.toml"
    path.write_text(GOOD_ROAD.replace('"mine"', '"R1"'))
    code, _, err = run(capsys, "R1", str(path), "--png", str(tmp_path / "o"))
    one_line_error(code, err, str(path), "'R1' is also the name of a different road")
    assert not (tmp_path / "o").exists()


def test_png_path_is_existing_file(capsys, tmp_path, one_line_error):
    target = tmp_path / "taken"
    target.write_bytes(b"keep me")
    code, _, err = run(capsys, "R1", "--png", str(target))
    one_line_error(code, err, str(target), "--png")
    assert target.read_bytes() == b"keep me"


def test_console_script_has_no_traceback(tmp_path):
    """The real entry point: errors reach stderr as one line, exit status 2."""
    bad = tmp_path / "bad.toml"
    bad.write_text(BAD_ROAD)
    if all(importlib.util.find_spec(m) for m in _REAL_COMMANDS):
        cmd = [sys.executable, "-m", "lanegame.cli"]
    else:  # another sub-command is not written yet: run the same main() with this one alone
        shim = ("import sys, lanegame.cli as c; "
                "c._COMMANDS = ('lanegame.cli.roads',); sys.exit(c.main())")
        cmd = [sys.executable, "-c", shim]
    proc = subprocess.run([*cmd, "roads", str(bad), "--png", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    expected = (f"lanegame: error: {bad}: terrain row 2: unknown cell 'x' "
                "(expected '.', '#' or a number in [-1, 1])")
    assert proc.stderr.strip().splitlines() == [expected]
    assert not (tmp_path / "o").exists()
    ok = subprocess.run([*cmd, "roads", "R1"], capture_output=True, text=True, timeout=120,
                        check=False)
    assert ok.returncode == 0 and "builtin:R1" in ok.stdout and not ok.stderr
