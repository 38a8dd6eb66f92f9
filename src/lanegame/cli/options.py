"""Option types shared by the sub-commands (argparse ``type=`` callables and helpers).

A bad value ends as argparse's one-line error (``lanegame CMD: error: argument --seed: ...``).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable
from pathlib import Path

from ..errors import SettingError, UserError
from ..scenarios.sumocfg import is_scenario
from ..traffic import MODES, Traffic, parse_traffic
from ..workers import check_workers

_UNITS = {"": 1, "b": 1, "k": 2**10, "kb": 10**3, "kib": 2**10, "m": 2**20, "mb": 10**6,
          "mib": 2**20, "g": 2**30, "gb": 10**9, "gib": 2**30, "t": 2**40, "tb": 10**12,
          "tib": 2**40}


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: not an integer") from None


def seed(text: str) -> int:
    """A random seed: an integer >= 0 (``numpy.random.SeedSequence`` rejects negatives)."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value}: a seed is an integer >= 0")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1 (counts of steps, episodes, iterations)."""
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: need at least 1")
    return value


def workers(text: str) -> int:
    """``--workers``: 1 .. :data:`lanegame.workers.PER_CORE` processes per core
    (:func:`lanegame.workers.check_workers`); a pool never gets more processes than tasks."""
    value = _integer(text)
    try:
        return check_workers(value)
    except SettingError as exc:
        raise argparse.ArgumentTypeError(exc.problem) from None


#: what argparse takes for a negative value rather than an option: a number with an optional
#: unit (``-1``, ``-.5``, ``-1G``, ``-1.5GiB``), so that ``--max-memory -1G`` reaches its type
#: and is refused as a negative size rather than as "expected one argument"
NEGATIVE_VALUE = re.compile(r"^-\d+$|^-\d*\.\d+$|^-(\d*\.)?\d+\s*[a-zA-Z]+$")


def memory(text: str) -> int:
    """A memory size in bytes: ``800M``, ``4G``, ``2GiB``, ``1.5GB`` or a plain byte count
    (K, M, G, T without "B" are binary, 2^10...; KB, MB, GB, TB decimal); more than 0."""
    m = re.fullmatch(r"\s*([-+]?)\s*([0-9]*\.?[0-9]+)\s*([a-zA-Z]*)\s*", text)
    unit = m.group(3).lower() if m else None
    if m is None or unit not in _UNITS:
        raise argparse.ArgumentTypeError(f"{text!r}: not a memory size (e.g. 800M, 4G, 2GiB)")
    value = int(float(m.group(2)) * _UNITS[unit])
    if m.group(1) == "-" or value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be positive (a memory size such as "
                                         f"800M or 4G)")
    return value


def add_out_options(p: argparse.ArgumentParser, resume: bool = False) -> None:
    """``--overwrite`` (and ``--resume`` for commands that can continue a run): the run
    directory rule of :mod:`lanegame.runio`."""
    p.add_argument("--overwrite", action="store_true",
                   help="replace a previous run in the output directory as a whole (when the "
                        "new run completes)")
    if resume:
        p.add_argument("--resume", action="store_true",
                       help="finish an interrupted run in the output directory")


def add_memory_option(p: argparse.ArgumentParser) -> None:
    """``--max-memory``: the limit of the size guard (:mod:`lanegame.grid.size`) and of the
    drive budget (:mod:`lanegame.pipeline.budget`)."""
    p.add_argument("--max-memory", type=memory, default=None, metavar="SIZE",
                   help="refuse roads whose exact model, or drives whose records, need more "
                        "(e.g. 800M, 4G; default: half the machine's memory)")


def traffic_help() -> str:
    """The ``--help`` paragraph of ``--traffic``: the modes of :mod:`lanegame.traffic`."""
    modes = "; ".join(f"{m} ({'/'.join(s for s in v[0] if s != 'grid') or 'grid'}): {v[3]}"
                      for m, v in MODES.items())
    return (f"traffic mode MODE[:sigma=S,spread=F] (default thesis). {modes}. spread: "
            f"relative std of the cars' speeds (default 0.2 for the richer modes)")


def add_traffic_options(p, scenario: bool = True) -> None:
    """Add ``--traffic`` (and ``--scenario``) to an argparse parser."""
    p.add_argument("--traffic", default="thesis", metavar="MODE", help=traffic_help())
    if scenario:
        p.add_argument("--scenario", metavar="FILE.sumocfg",
                       help="a SUMO scenario (network + routes/flows) driven as it is with "
                            "--backend sumo; its road is added to the roads (it is the only "
                            "road unless more are named)")


def traffic_from_args(args, backend: str) -> Traffic:
    """``args.traffic`` parsed (the one place a command's ``--traffic`` text becomes a
    :class:`Traffic`) and checked for ``backend`` (one-line errors)."""
    return parse_traffic(getattr(args, "traffic", "thesis") or "thesis").check(backend)


def scenario_roads(args, default: tuple[str, ...] = ("thesis",), key: str = "roads") -> list:
    """The road items of a command: ``args.<key>`` (default ``default``, or nothing when a
    scenario is given) followed by ``--scenario``."""
    items = list(getattr(args, key, None) or [])
    sc = getattr(args, "scenario", None)
    if sc:
        if not is_scenario(sc):
            raise UserError(f"--scenario: {sc}: expected a SUMO configuration (.sumocfg)")
        if not Path(sc).is_file():
            raise UserError(f"--scenario: {sc}: no such file")
        return [*items, str(sc)]
    return items or list(default)


# -- paths: resolved once, where the arguments are parsed -----------------------------------------
#: metavars of options and positionals that always name a path (an output directory, an input
#: file): made absolute after parsing
PATH_METAVARS = ("DIR", "FILE")
PATH_SUFFIXES = (".xml", ".sumocfg")
#: metavars of values that are a name or a path (a built-in road, suite or policy, a Minari
#: id, a count): made absolute only when they name an existing file or directory and are no
#: built-in name (built-in names take precedence, as the readers give them)
NAME_OR_PATH_METAVARS = ("ROAD", "NAME|FILE|SUITE", "SUITE", "POLICY", "N|SET")


def _path_kind(action: argparse.Action) -> str | None:
    metavar = action.metavar if isinstance(action.metavar, str) else None
    if metavar is None:
        return None
    if metavar.startswith(PATH_METAVARS) or metavar.endswith(PATH_SUFFIXES):
        return "path"
    if metavar in NAME_OR_PATH_METAVARS:
        return "name_or_path"
    return None


def _builtin_names() -> frozenset[str]:
    from ..demos.drive import BUILTIN_POLICIES
    from ..scenarios.catalogue import builtin_road_names, builtin_suite_names

    return frozenset([*builtin_road_names(), *builtin_suite_names(), *BUILTIN_POLICIES])


def path_actions(parser: argparse.ArgumentParser) -> dict[str, str]:
    """``{dest: kind}`` of the actions of ``parser`` that name a path (kind ``"path"``) or a
    name or a path (``"name_or_path"``), found by their metavar (:data:`PATH_METAVARS`,
    :data:`NAME_OR_PATH_METAVARS`)."""
    return {a.dest: kind for a in parser._actions if (kind := _path_kind(a)) is not None}


def absolute_paths(parser: argparse.ArgumentParser, args: argparse.Namespace
                   ) -> dict[str, str]:
    """Make every path of the parsed ``args`` of sub-command parser ``parser`` absolute, in
    place (``os.path.abspath``: symbolic links are kept as links), so that no later step
    depends on the working directory (a library that changes it, a writer that joins a
    relative path twice). Empty values stay empty (the run-directory rule refuses them).
    Returns ``{absolute: as typed}`` for :func:`as_typed`."""
    import os

    typed: dict[str, str] = {}
    builtin: frozenset[str] | None = None

    def absolute(value, kind: str):
        nonlocal builtin
        if not isinstance(value, str) or not value.strip():
            return value
        if kind == "name_or_path":
            builtin = _builtin_names() if builtin is None else builtin
            if value in builtin or not os.path.lexists(value):
                return value
        full = os.path.abspath(value)
        if not os.path.isabs(value):  # the path and its typed ancestors (errors name those)
            parts = Path(value).parts
            for i in range(1, len(parts) + 1):
                if parts[i - 1] not in (".", ".."):
                    shown = os.path.join(*parts[:i])
                    typed.setdefault(os.path.abspath(shown), shown)
        return full

    for dest, kind in path_actions(parser).items():
        value = getattr(args, dest, None)
        if isinstance(value, list):
            setattr(args, dest, [absolute(v, kind) for v in value])
        else:
            setattr(args, dest, absolute(value, kind))
    return typed


def as_typed(message: str, typed: dict[str, str]) -> str:
    """``message`` with each absolute path of :func:`absolute_paths` shown as the user typed
    it (``/home/me/runs/x.incomplete/demo.csv`` -> ``runs/x.incomplete/demo.csv`` for ``--out
    runs/x``): an error names what the user wrote. A path is replaced where it starts (not
    inside a longer path) and ends (followed by a separator, ``.``, punctuation or the end)."""
    for full in sorted(typed, key=len, reverse=True):
        message = re.sub(rf"(?<![\w./~-]){re.escape(full)}(?![\w-])",
                         _literal(typed[full]), message)
    return message


def _literal(text: str) -> Callable[[re.Match[str]], str]:
    """A replacement for :func:`re.sub` that inserts ``text`` as it is (no escapes read)."""
    return lambda _match: text


def subcommand_parser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    """The parser of sub-command ``name`` of the ``lanegame`` parser."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and name in action.choices:
            return action.choices[name]
    raise KeyError(name)


# -- tqdm's environment ---------------------------------------------------------------------------
#: tqdm's numeric parameters, which it reads from ``TQDM_<NAME>`` when it is imported and, on a
#: value it cannot convert, keeps as text that fails in the middle of a run (``'>=' not
#: supported between 'float' and 'str'``): the type each must convert to (``unit_scale`` also
#: takes a boolean)
TQDM_NUMERIC = {"total": float, "mininterval": float, "maxinterval": float, "miniters": float,
                "smoothing": float, "delay": float, "unit_divisor": float, "initial": float,
                "unit_scale": float, "ncols": int, "position": int, "nrows": int}
#: tqdm's parameters that take an object (a stream, an iterable, a lock) or are internal, so no
#: text from the environment can set them
TQDM_OBJECTS = ("iterable", "file", "lock_args", "gui", "write_bytes")
#: the fields a ``TQDM_BAR_FORMAT`` may name (``tqdm.format_meter``'s, and ``bar``), with a
#: stand-in value of each field's type to try the format on
TQDM_BAR_FIELDS: dict[str, object] = {
    **dict.fromkeys(("n", "total", "elapsed_s", "ncols", "rate", "rate_noinv",
                     "rate_inv", "unit_divisor", "remaining_s", "percentage"), 1.0),
    **dict.fromkeys(("n_fmt", "total_fmt", "elapsed", "desc", "unit", "rate_fmt",
                     "rate_noinv_fmt", "rate_inv_fmt", "postfix", "colour", "remaining",
                     "l_bar", "r_bar", "bar"), "x")}
_TRUTH = ("true", "yes", "on", "y", "t", "1", "false", "no", "off", "n", "f", "0", "")


def _tqdm_problem(name: str, text: str) -> str | None:
    """What is wrong with ``TQDM_<NAME>=text`` for tqdm (None: nothing it would fail on)."""
    import datetime
    import string

    if name in TQDM_OBJECTS:
        return f"cannot be set from the environment (tqdm's {name} is an object or internal)"
    kind = TQDM_NUMERIC.get(name)
    if kind is not None:
        if name == "unit_scale" and text.strip().lower() in _TRUTH:
            return None
        try:
            kind(text)
        except ValueError:
            return f"is not {'an integer' if kind is int else 'a number'} (tqdm's {name})"
    if name == "bar_format":
        try:
            fields = {f for _, f, _, _ in string.Formatter().parse(text) if f is not None}
            unknown = sorted(f for f in fields if f.split(".")[0].split("[")[0]
                             not in TQDM_BAR_FIELDS and f != "eta")
            if unknown:
                return f"names no field of tqdm's bar_format: {{{unknown[0]}}}"
            text.format(eta=datetime.datetime.now(), **TQDM_BAR_FIELDS)
        except (ValueError, KeyError, IndexError, TypeError, AttributeError) as exc:
            return f"is not a format tqdm's bar_format can use ({exc})"
    return None


def check_progress_environment(environ=None) -> list[str]:
    """Drop the ``TQDM_*`` variables tqdm could not use, before tqdm is imported: a progress
    bar's setting (often exported for another program) should not stop a run, so each bad
    one is removed from ``environ`` (default ``os.environ``; worker processes inherit the
    result) and named in the returned warning lines; the progress bars keep their default."""
    import os

    env = os.environ if environ is None else environ
    warnings = []
    for key in sorted(k for k in env if k.startswith("TQDM_")):
        problem = _tqdm_problem(key[len("TQDM_"):].lower(), env[key])
        if problem is not None:
            warnings.append(f"lanegame: warning: {key}={env[key]!r} {problem}; ignored")
            del env[key]
    return warnings
