"""The exception types that reach the user as a one-line message.

The CLI catches :class:`UserError`, prints ``lanegame: error: <message>`` on stderr and exits
with status 2, with no traceback. Messages name the file, the place (row, key, option) and the
problem, e.g. ``roads/x.toml: terrain row 3: unknown cell 'x' (use '.', '#' or a number)``.

:class:`EnvironmentFault` is the same for a fault of the machine rather than of the input (an
unwritable path, a full disk, memory exhausted): one line, exit status 1.
"""

import re
from collections.abc import Callable

#: exit status of bad input (a file, an option, an output path the user gave)
EXIT_BAD_INPUT = 2
#: exit status of a fault of the environment (permissions, disk, memory) or an internal error
EXIT_FAULT = 1


class UserError(Exception):
    """Bad input from the user: a file, an option or an output path."""

    exit_status = EXIT_BAD_INPUT


class SettingError(UserError):
    """A bad value of one setting of a typed config, raised by the library: ``setting`` is the
    config field (``"steps"``, ``"demos_from"``), ``problem`` says what is wrong with the value.
    The library never names a command-line option; the CLI does, when it reports the error
    (``--demos-from: ...``; :func:`option_name`). ``path``: the file or directory the value
    names, when the problem is that path's (it leads the message: ``x: --out: problem``). The
    problem may name other settings in backquotes (``use `overwrite` to replace it``): the
    CLI prints each as its option (:func:`name_settings`), as it does in any
    :class:`UserError`'s message."""

    def __init__(self, setting: str, problem: str, path: object = None):
        self.setting = setting
        self.problem = problem
        self.path = None if path is None else str(path)
        super().__init__(self.worded(setting))

    def worded(self, place: str, name: Callable[[str], str] | None = None) -> str:
        """The one-line message with ``place`` (the setting, or the CLI's option) named, and
        the settings the problem names in backquotes worded by ``name`` (as they are when
        None)."""
        head = f"{self.path}: " if self.path is not None else ""
        problem = self.problem if name is None else name_settings(self.problem, name)
        return f"{head}{place}: {problem}"


#: A setting named in a message: one backquoted lower-case word (``resume``, ``demos_from``).
_SETTING_REF = re.compile(r"`([a-z][a-z0-9_]*)`")


def name_settings(text: str, name: Callable[[str], str]) -> str:
    """``text`` with every backquoted setting (``resume``) replaced by ``name(setting)``: the
    CLI's option, ``--resume``."""
    return _SETTING_REF.sub(lambda m: name(m.group(1)), text)


def option_name(setting: str) -> str:
    """The command-line option of a config field: ``demos_from`` -> ``--demos-from``."""
    return "--" + setting.replace("_", "-")


class EnvironmentFault(UserError):
    """The machine refused: an unwritable path, a full disk, not enough memory."""

    exit_status = EXIT_FAULT


def os_error_message(exc: OSError, what: str = "") -> str:
    """``path: problem`` for an :class:`OSError` (``strerror`` without Python's repr)."""
    path = exc.filename if exc.filename is not None else what
    problem = exc.strerror or exc.__class__.__name__
    if exc.filename2 is not None:
        path = f"{path} -> {exc.filename2}"
    return f"{path}: {problem}" if path else problem
