"""The ``lanegame`` command. Each sub-command lives beside the code it drives and registers
itself through a ``register(subparsers)`` function listed in ``_COMMANDS``.

Bad input raises :class:`lanegame.errors.UserError`, which ends here as one line on stderr
and exit status 2 (no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__
from .errors import UserError

# Modules that provide ``register(subparsers)``; each adds its sub-commands.
_COMMANDS = (
    "lanegame.evaluation.roads",
    "lanegame.evaluation.compose",
    "lanegame.evaluation.evaluate",
    "lanegame.evaluation.reproduce",
    "lanegame.evaluation.basis",
    "lanegame.batch.command",
    "lanegame.evaluation.report",
    "lanegame.evaluation.demo",
    "lanegame.adapters.sumo",
    "lanegame.evaluation.calibrate",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lanegame",
        description="Learn structured driving strategies from demonstration (MWAL + composition).",
    )
    parser.add_argument("--version", action="version", version=f"lanegame {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"lanegame: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lanegame: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
