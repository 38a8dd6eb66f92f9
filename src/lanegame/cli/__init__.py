"""The ``lanegame`` command. Each sub-command is one thin module of this package (parse the
options, call :mod:`lanegame.pipeline` or the library, write the run directory) that registers
itself through a ``register(subparsers)`` function listed in ``_COMMANDS``. Nothing else in
lanegame imports this package: the library is usable without it.

Every path an option or positional names (an output directory, an input file, a road file)
is made absolute right after parsing, once (:func:`lanegame.cli.options.absolute_paths`), so
that nothing below depends on the working directory; an error line still shows each path as
the user typed it (:func:`lanegame.cli.options.as_typed`).

Failures end here as one line on stderr and no traceback:

* bad input (:class:`lanegame.errors.UserError`, a bad option): exit status 2; the library's
  :class:`lanegame.errors.SettingError` names a config field, printed here as its option
  (:func:`option_of`: ``demos_from`` -> ``--demos-from``, :data:`OPTIONS` for the fields
  named otherwise on the command line), as is every setting a library message names in
  backquotes (:func:`lanegame.errors.name_settings`);
* a fault of the environment (an unwritable path, a full disk, memory exhausted;
  :class:`lanegame.errors.EnvironmentFault` and :class:`OSError`): exit status 1;
* anything unexpected (a bug): exit status 1, one line naming a log file that holds the
  traceback, for a bug report;
* a closed stdout (``lanegame roads thesis | head -3``): quiet, as Python's documentation on
  SIGPIPE recommends;
* Ctrl-C (SIGINT) and SIGTERM: one line, ``lanegame: interrupted`` (and, for a run kept for
  ``--resume``, ``; the unfinished run is kept in DIR.incomplete (--resume finishes it)``);
  exit status 130 and 143 (128 + the signal's number, as a shell reports it);
* ``--resume`` on a complete run: one line saying so, nothing changed, exit status 0;
* a ``TQDM_*`` variable tqdm cannot use (``TQDM_MININTERVAL=abc``): a warning line naming
  it, the variable ignored, the command run (:func:`lanegame.cli.options.
  check_progress_environment`).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import re
import signal
import sys
import tempfile
import threading
import time
import traceback

from .. import __version__
from ..errors import (
    EXIT_FAULT,
    SettingError,
    UserError,
    name_settings,
    option_name,
    os_error_message,
)
from ..runio import KEPT, RunComplete
from .options import (
    NEGATIVE_VALUE,
    absolute_paths,
    as_typed,
    check_progress_environment,
    subcommand_parser,
)

# Modules that provide ``register(subparsers)``; each adds its sub-commands.
_COMMANDS = (
    "lanegame.cli.roads",
    "lanegame.cli.compose",
    "lanegame.cli.evaluate",
    "lanegame.cli.reproduce",
    "lanegame.cli.basis",
    "lanegame.cli.batch",
    "lanegame.cli.report",
    "lanegame.cli.demo",
    "lanegame.cli.sumo_net",
    "lanegame.cli.calibrate",
    "lanegame.cli.demos",
    "lanegame.cli.record",
    "lanegame.cli.examples",
)

# Sphinx roles and literals as they appear in docstrings used as --help text
_ROLE = re.compile(r":(?:py:)?(?:mod|class|func|meth|data|attr|obj|exc|ref):`~?([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")


def plain(text: str | None) -> str | None:
    """``text`` without Sphinx markup: ``:class:`~a.B``` -> ``a.B``, double backquotes
    dropped."""
    if not text:
        return text
    return _LITERAL.sub(r"\1", _ROLE.sub(r"\1", text))


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Plain-text help: descriptions keep their line breaks, Sphinx markup is stripped, and
    every option shows its choices and its default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = plain(action.help) or ""
        extra = []
        if action.choices is not None and action.metavar is not None and "choices" not in text:
            extra.append("choices: " + ", ".join(map(str, action.choices)))
        default = action.default
        if ("default" not in text and default is not None and default is not False
                and default is not argparse.SUPPRESS
                and action.nargs != 0 and action.option_strings):
            shown = ", ".join(map(str, default)) if isinstance(default, list | tuple) else default
            extra.append(f"default: {shown}")
        if extra:
            text = f"{text} ({'; '.join(extra)})" if text else "; ".join(extra)
        return text.replace("%", "%%").replace("%%(", "%(")

    def _format_text(self, text: str) -> str:
        return super()._format_text(plain(text) or "")

    def _format_usage(self, usage, actions, groups, prefix) -> str:
        return super()._format_usage(plain(usage), actions, groups, prefix)


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (the usage is one ``--help`` away)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        if kwargs["formatter_class"] in (argparse.HelpFormatter,
                                         argparse.RawDescriptionHelpFormatter):
            kwargs["formatter_class"] = HelpFormatter
        if "description" in kwargs:
            kwargs["description"] = plain(kwargs["description"])
        super().__init__(*args, **kwargs)
        # "-1G" is a value (refused by its type, "must be positive"), not an unknown option:
        # argparse takes only plain negative numbers ("-1", "-.5") for values
        self._negative_number_matcher = NEGATIVE_VALUE

    def error(self, message: str):
        self.exit(2, f"lanegame: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="lanegame",
        description="Learn structured driving strategies from demonstration (MWAL + composition).",
    )
    parser.add_argument("--version", action="version", version=f"lanegame {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in _COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


def crash_log(exc: BaseException) -> str:
    """Write the traceback of ``exc`` to a log file and return its path (the state directory
    ``$XDG_STATE_HOME/lanegame``, else the temporary directory)."""
    text = (f"lanegame {__version__}, {time.strftime('%Y-%m-%dT%H:%M:%S')}\n"
            f"argv: {sys.argv}\n\n" + "".join(traceback.format_exception(exc)))
    stamp = f"lanegame-crash-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.log"
    from ..evaluation.files import write_crash_log

    places = [os.path.join(base, "lanegame") if base != tempfile.gettempdir() else base
              for base in (os.environ.get("XDG_STATE_HOME"), os.path.expanduser("~/.local/state"),
                           tempfile.gettempdir()) if base]
    return write_crash_log(text, stamp, places) or "(no writable place for a log)"


class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill``, a batch system's time limit), raised where the program is, as
    Ctrl-C raises :class:`KeyboardInterrupt`: the same cleanup (a resumable run is kept for
    ``--resume``), the same message, exit status 128 + 15 = 143."""

    signum = int(signal.SIGTERM)


def _on_sigterm(signum, frame):
    raise Terminated()


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """Handle SIGTERM as :class:`Terminated` and SIGINT as :class:`KeyboardInterrupt` while a
    command runs (main thread only; the previous handlers are restored, so that ``main``
    called in-process leaves no trace). SIGINT's handler is installed again because a
    simulator's C library may have replaced it at the operating-system level in this process
    (SUMO's signal handling outlives a simulation), which would swallow Ctrl-C."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)


#: Config fields whose command-line option is not their default name (``option_name``).
OPTIONS = {"trace": "--from-fcd"}


def option_of(setting: str) -> str:
    """The option that sets config field ``setting`` (``demos_from`` -> ``--demos-from``;
    :data:`OPTIONS` for the fields named otherwise on the command line)."""
    return OPTIONS.get(setting) or option_name(setting)


def _fail(message: str, status: int, typed: dict[str, str] | None = None) -> int:
    print(f"lanegame: error: {as_typed(message, typed or {})}", file=sys.stderr)
    return status


#: The options (argparse dests) that name a directory a command writes.
OUTPUTS = ("out", "render", "png", "copy")
#: The options and arguments that name a file or directory a command reads, as the messages
#: name them (a value that is not an existing path, a built-in road's name say, is no file).
INPUTS = {"basis": "--basis", "demos": "--demos", "calibrated": "--calibrated",
          "policy": "--policy", "keys": "--keys", "from_fcd": "--from-fcd",
          "collisions": "--collisions", "scenario": "--scenario", "roads": "road",
          "road": "road", "items": "road", "suite": "suite"}


def _check_outputs_not_inputs(args: argparse.Namespace) -> None:
    """Refuse an output directory that is an input of the run, contains one or lies inside
    one (``--out B`` with ``--basis B``, ``--out runs`` with ``--basis runs/basis``): the run
    directory rule (:mod:`lanegame.runio`) would replace it, ``--overwrite`` or ``--resume``
    given, or write into it. One line naming both, exit status 2."""
    inputs = []
    for dest, name in INPUTS.items():
        values = getattr(args, dest, None)
        for v in values if isinstance(values, list | tuple) else [values]:
            if isinstance(v, str) and v.strip() and os.path.exists(v):
                inputs.append((name, v, os.path.realpath(v)))
    for dest in OUTPUTS:
        out = getattr(args, dest, None)
        if not isinstance(out, str) or not out.strip():
            continue
        real, opt = os.path.realpath(out), option_of(dest)
        for name, given, path in inputs:
            if real == path:
                how = f"is the {name} this run reads"
            elif path.startswith(real.rstrip(os.sep) + os.sep):
                how = f"contains {given}, the {name} this run reads"
            elif real.startswith(path.rstrip(os.sep) + os.sep):
                how = f"is inside {given}, the {name} this run reads"
            else:
                continue
            raise UserError(f"{out}: {opt}: {how}; the run would replace or write into its "
                            f"own input, even with --overwrite or --resume (choose another "
                            f"directory)")


def _clear_progress() -> None:
    """Close the progress bars an interruption left open, clearing them (``leave=False``):
    closed later, at exit, each would print itself again after the last line."""
    tqdm = sys.modules.get("tqdm")
    for bar in list(getattr(getattr(tqdm, "tqdm", None), "_instances", None) or []):
        with contextlib.suppress(Exception):
            bar.leave = False
            bar.close()


def _dispatch(args: argparse.Namespace, typed: dict[str, str] | None = None) -> int:
    """Run the command; a failure is one line, its paths shown as typed (``typed``:
    :func:`lanegame.cli.options.absolute_paths`)."""
    try:
        # the layer kernels' choice (LANEGAME_KERNELS) is checked before any work starts
        from ..grid.kernels import backend

        backend()
        _check_outputs_not_inputs(args)
        return int(args.func(args) or 0)
    except SettingError as exc:  # the library names the setting; the command line, its option
        return _fail(exc.worded(option_of(exc.setting), option_of), exc.exit_status, typed)
    except UserError as exc:  # settings named in backquotes, worded as options
        return _fail(name_settings(str(exc), option_of), exc.exit_status, typed)
    except RunComplete as exc:  # --resume on a complete run: said, nothing changed
        print(f"lanegame: {as_typed(name_settings(str(exc), option_of), typed or {})}",
              file=sys.stderr)
        return 0
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (Terminated): the same line
        _clear_progress()
        kept = [n for n in getattr(exc, "__notes__", ()) if n.startswith(KEPT)]
        print("lanegame: interrupted" + (f"; {kept[-1]}" if kept else ""), file=sys.stderr)
        return 128 + (exc.signum if isinstance(exc, Terminated) else int(signal.SIGINT))
    except MemoryError:
        # the guards refuse what they can foresee; this is what they did not: name both causes
        return _fail("out of memory (the road's exact model grows with lanes and "
                     "region_length, the drive records with --steps x --replicates; "
                     "--max-memory sets the guards' limit)", EXIT_FAULT)
    except BrokenPipeError:
        raise
    except OSError as exc:  # the environment: permissions, a full disk, a vanished path
        return _fail(os_error_message(exc), EXIT_FAULT, typed)
    except Exception as exc:
        log = crash_log(exc)
        first = (str(exc).splitlines() or [""])[0]
        return _fail(f"internal error: {type(exc).__name__}: {first} (traceback in {log}; "
                     f"please include it in a bug report)", EXIT_FAULT)


def _quiet_progress_off_terminal() -> None:
    """Progress bars into a log (stderr not a terminal): tqdm's nested bars move the cursor
    with ANSI escapes (``ESC[A``) that a log file keeps; pinning every bar to line 0 leaves
    plain carriage returns, and a 5 s interval keeps the log short. Set as tqdm's environment
    defaults (``TQDM_*``, read when tqdm is imported), so worker processes inherit them."""
    if "tqdm" in sys.modules or sys.stderr is None or sys.stderr.isatty():
        return
    os.environ.setdefault("TQDM_POSITION", "0")
    os.environ.setdefault("TQDM_MININTERVAL", "5")


def main(argv: list[str] | None = None) -> int:
    for line in check_progress_environment():  # before tqdm reads them, at its import
        print(line, file=sys.stderr)
    _quiet_progress_off_terminal()
    parser = build_parser()
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help, --version, a bad option: a status, not an exit
            return exc.code if isinstance(exc.code, int) else 2
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        # every path made absolute here, once (the module docstring)
        typed = absolute_paths(subcommand_parser(parser, args.command), args)
        with _sigterm_as_interrupt():
            status = _dispatch(args, typed)
        sys.stdout.flush()
        return status
    except BrokenPipeError:
        # the reader went away (`| head`): Python's documented recipe (signal module notes)
        # points stdout at devnull so the interpreter's final flush does not fail again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
