"""Write ``docs/cli.md``, the command reference, from the ``lanegame`` parser itself: every
command's ``--help`` as the command prints it.

    python docs/cli_reference.py          # rewrite docs/cli.md
    python docs/cli_reference.py --check  # exit 1 if docs/cli.md is not what it would write

``tests/test_docs_cli.py`` runs the check, so the page cannot fall behind the commands.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
from pathlib import Path

PAGE = Path(__file__).resolve().parent / "cli.md"
WIDTH = "92"  # argparse wraps at $COLUMNS - 2; fixed so the page does not depend on a terminal


def _help(parser: argparse.ArgumentParser) -> str:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        parser.print_help()
    return buf.getvalue().rstrip() + "\n"


def commands() -> dict[str, argparse.ArgumentParser]:
    """``{name: parser}`` of every ``lanegame`` sub-command, in the order ``--help`` lists
    them."""
    from lanegame.cli import build_parser

    top = build_parser()
    sub = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices.items())


def render() -> str:
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = WIDTH
    try:
        from lanegame.cli import build_parser

        cmds = commands()
        sub = next(a for a in build_parser()._actions
                   if isinstance(a, argparse._SubParsersAction))
        summary = {a.dest: a.help for a in sub._choices_actions}
        parts = ["# Command reference", "",
                 "Every `lanegame` command with its `--help`, as the command prints it. This page "
                 "is written by `python docs/cli_reference.py` from the commands themselves.",
                 "", "| command | what it does |", "|---|---|"]
        parts += [f"| [`lanegame {n}`](#lanegame-{n}) | {summary.get(n, '')} |" for n in cmds]
        parts += ["", "## `lanegame`", "", "```text", _help(build_parser()).rstrip(), "```", ""]
        for name, p in cmds.items():
            parts += [f"## `lanegame {name}`", "", summary.get(name, "") or "", "",
                      "```text", _help(p).rstrip(), "```", ""]
        return "\n".join(parts)
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
    ap.add_argument("--check", action="store_true", help="compare instead of writing")
    args = ap.parse_args(argv)
    text = render()
    if args.check:
        if PAGE.read_text(encoding="utf-8") != text:
            print(f"{PAGE} is out of date: run python docs/cli_reference.py", file=sys.stderr)
            return 1
        return 0
    PAGE.write_text(text, encoding="utf-8")
    print(f"wrote {PAGE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
