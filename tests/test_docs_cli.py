"""The command reference and the help texts: every option of every ``lanegame`` command
appears in its section of ``docs/cli.md``, the page is what ``docs/cli_reference.py`` writes,
no ``--help`` names an internal module, a line count or a source path, and ``lanegame
examples`` lists and copies the shipped files."""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import pytest

from lanegame.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "cli.md"
sys.path.insert(0, str(ROOT / "docs"))
import cli_reference  # noqa: E402

FORBIDDEN = re.compile(r"\bmodules?\b|\blines\b|src/", re.IGNORECASE)
COMMANDS = cli_reference.commands()


def _sections() -> dict[str, str]:
    text = PAGE.read_text(encoding="utf-8")
    parts = re.split(r"^## `lanegame ?([a-z-]*)`$", text, flags=re.M)
    return {parts[i]: parts[i + 1] for i in range(1, len(parts), 2)}


def test_every_command_has_a_section_with_all_its_options():
    sections = _sections()
    assert set(COMMANDS) <= set(sections), f"missing: {set(COMMANDS) - set(sections)}"
    missing = []
    for name, parser in COMMANDS.items():
        for action in parser._actions:
            for opt in action.option_strings:
                if not re.search(rf"(?<![\w-]){re.escape(opt)}(?![\w-])", sections[name]):
                    missing.append(f"lanegame {name} {opt}")
            positional = not action.option_strings and action.metavar and not isinstance(
                action, argparse._SubParsersAction)
            if positional and str(action.metavar) not in sections[name]:
                missing.append(f"lanegame {name} {action.metavar}")
    assert not missing, "options not in docs/cli.md:\n" + "\n".join(missing)


def test_the_page_is_up_to_date():
    assert PAGE.read_text(encoding="utf-8") == cli_reference.render(), (
        "docs/cli.md is out of date: run python docs/cli_reference.py")


@pytest.mark.parametrize("name", ["", *COMMANDS])
def test_help_is_for_users(name, capsys):
    assert main([name, "--help"] if name else ["--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: lanegame")
    bad = sorted({m.group(0) for m in FORBIDDEN.finditer(out)})
    assert not bad, f"lanegame {name} --help says {bad}"
    if name:
        assert "examples:" in out, f"lanegame {name} --help has no example"


def test_forbidden_pattern_catches_what_it_should():
    assert FORBIDDEN.search("The module is a little above 500 lines")
    assert FORBIDDEN.search("see src/lanegame/x")
    assert not FORBIDDEN.search("baselines; one line")


def test_examples_lists_installed_paths(capsys):
    assert main(["examples"]) == 0
    out = capsys.readouterr().out
    scen = ROOT / "src" / "lanegame" / "scenarios"
    import lanegame.scenarios as sc

    installed = Path(sc.__file__).resolve().parent
    for folder in ("roads", "suites", "sumo"):
        assert f"{installed / folder}/" in out
    assert "road6.toml" in out and "five_lane.sumocfg" in out and "thesis.toml" in out
    assert scen.exists()


def test_examples_copy_writes_readable_files_and_never_replaces(tmp_path, capsys):
    dest = tmp_path / "mine"
    assert main(["examples", "--copy", str(dest)]) == 0
    assert (dest / "roads" / "R3.toml").is_file()
    assert (dest / "suites" / "thesis.toml").is_file()
    assert (dest / "sumo" / "five_lane.net.xml").is_file()
    capsys.readouterr()
    # the copied files are what the commands read
    assert main(["roads", str(dest / "roads" / "road6.toml")]) == 0
    assert "road6" in capsys.readouterr().out
    # a second copy refuses before writing anything, and keeps the user's edit
    (dest / "roads" / "R3.toml").write_text("edited")
    assert main(["examples", "--copy", str(dest)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lanegame: error: --copy:") and "already exist" in err
    assert (dest / "roads" / "R3.toml").read_text() == "edited"
    assert main(["examples", "--copy", ""]) == 2
