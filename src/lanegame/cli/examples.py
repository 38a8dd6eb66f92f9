"""``lanegame examples``: list the road, suite and SUMO scenario files that ship with lanegame,
with the paths they are installed at, and (``--copy DIR``) copy them out for editing."""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path

from ..errors import UserError
from ..evaluation.files import copy_files
from ..road import natural_key
from ..runio import check_out_path

_HERE = Path(__file__).resolve().parents[1] / "scenarios"
# folder -> (what it holds, file patterns); the folders are copied under the same names
GROUPS = {
    "roads": ("roads (basis R1-R8, evaluation road1-road11)", ("*.toml",)),
    "suites": ("suites (named sets of roads; a [batch] table declares a batch)", ("*.toml",)),
    "sumo": ("SUMO scenario five_lane: network, routes and flows",
             ("*.sumocfg", "*.xml", "*.txt")),
}

DESCRIPTION = """\
Lists the example files that come with lanegame: the built-in roads and suites (TOML) and an
example SUMO scenario (a network of its own with routes and flows), each with the path it is
installed at. Every command that takes a road also takes these names (R3, road6, thesis)
without a path; copy the files out to start a road, suite or scenario of your own.

--copy DIR copies them into DIR/roads, DIR/suites and DIR/sumo. DIR may exist; a file that
is already there is never replaced (the command stops first and names it).
"""

EPILOG = """\
examples:
  lanegame examples
  lanegame examples --copy my-examples
  lanegame roads my-examples/roads/road6.toml
  lanegame roads my-examples/sumo/five_lane.sumocfg
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "examples", help="list the shipped roads, suites and SUMO scenario; copy them out",
        description=DESCRIPTION, epilog=EPILOG)
    p.add_argument("--copy", metavar="DIR",
                   help="copy every example file into DIR/roads, DIR/suites and DIR/sumo")
    p.set_defaults(func=run)


def example_files() -> dict[str, list[Path]]:
    """The shipped example files by folder (``roads``, ``suites``, ``sumo``), in natural
    order."""
    out = {}
    for folder, (_, patterns) in GROUPS.items():
        files = {f for pat in patterns for f in (_HERE / folder).glob(pat)}
        out[folder] = sorted(files, key=lambda f: natural_key(f.name))
    return out


def copy_examples(dest: Path) -> list[Path]:
    """Copy every example file to ``dest/<folder>/<name>``; refuses (``UserError``) before
    copying anything when one of the targets exists. Returns the written paths."""
    files = example_files()
    targets = [(f, dest / folder / f.name) for folder, fs in files.items() for f in fs]
    existing = [t for _, t in targets if t.exists() or t.is_symlink()]
    if existing:
        more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
        raise UserError(f"--copy: {existing[0]}{more} already exist(s); nothing was copied "
                        f"(choose another DIR or move those files away)")
    if dest.exists() and not dest.is_dir():
        raise UserError(f"--copy: {dest} is a file, not a directory")
    return copy_files(targets)


def run(args: argparse.Namespace) -> int:
    if args.copy is not None:
        dest = check_out_path(args.copy, "copy")
        written = copy_examples(dest)
        for folder in GROUPS:
            n = sum(1 for w in written if w.parent.name == folder)
            print(f"{dest / folder}/  {n} files")
        print(f"copied {len(written)} example files into {dest}")
        return 0
    for folder, files in example_files().items():
        print(f"{GROUPS[folder][0]}:\n  {_HERE / folder}/")
        print(textwrap.fill("  ".join(f.name for f in files), width=92,
                            initial_indent="    ", subsequent_indent="    "))
    print("\ncopy them out for editing: lanegame examples --copy DIR")
    return 0
