"""Number formatting for printed tables and reports: fixed decimals without a negative zero, and
one format per kind of number (:func:`cell`), chosen from a column's name (:func:`column_kind`).

``f"{-1e-12:.4f}"`` is ``-0.0000``, which reads as a sign where there is none; every table the
commands print goes through :func:`fixed`. The reports' tables go through :func:`cell`:

========  ====================================  ===========
kind      columns                               shown as
========  ====================================  ===========
seconds   ``seconds``, ``*_seconds``            ``66.3 s``
share     ``gap_closed``, ``within CI``, ...    ``79.2%``
count     ``steps``, ``replicates``, ``n``, ... ``4500``
rate      every other number                    ``0.0150``
========  ====================================  ===========

Formatting only: the numbers themselves are never rounded before they are written to a CSV.
"""

from __future__ import annotations

import math
from collections.abc import Callable

__all__ = ["KINDS", "cell", "column_kind", "count", "fixed", "rate", "seconds", "share",
           "small_rate"]

KINDS = ("seconds", "share", "count", "rate")

# columns whose numbers are counts (integers even where a missing value made them floats)
_COUNTS = {"steps", "replicates", "n", "points", "roads", "evaluations", "sweeps", "arrivals",
           "policies", "cells", "at_least", "better", "worse", "within CI (count)", "tied",
           "equivalent", "different", "inconclusive", "undecided", "tasks", "done", "failed",
           "iterations", "demos", "demo_steps", "rows", "region", "seed", "decided", "wins",
           "learners", "rank", "replicate", "attempts", "thesis figure"}
# columns whose numbers are shares of a whole (0..1, shown as percentages)
_SHARES = {"gap_closed", "within CI", "share", "p_beats_best", "probability"}


def fixed(digits: int) -> Callable[[float], str]:
    """A ``float_format`` for pandas: ``digits`` decimals, and ``-0.00..`` printed as ``0.00..``."""
    def fmt(x: float) -> str:
        text = f"{x:.{digits}f}"
        return text[1:] if text.startswith("-") and not text.strip("-0.") else text
    return fmt


def column_kind(name: object) -> str:
    """The kind of the numbers in a column named ``name`` (one of :data:`KINDS`)."""
    n = str(name).strip().lower()
    if n == "seconds" or n.endswith(("_seconds", " seconds", "(s)")):
        return "seconds"
    if n in {x.lower() for x in _SHARES} or n.endswith(("_share", " share")) or "gap closed" in n:
        return "share"
    if n in {x.lower() for x in _COUNTS} or n.startswith("n_") or n.endswith("_count"):
        return "count"
    return "rate"


def seconds(x: float) -> str:
    """``66.3 s`` (a tenth of a second; ``66.3000`` read as a rate); under a second to the
    hundredth (``0.23 s``)."""
    return f"{x:.2f} s" if abs(x) < 1 else f"{x:.1f} s"


def rate(x: float) -> str:
    """Four decimals, without a negative zero (``0.0150``)."""
    return fixed(4)(x)


def small_rate(x: float) -> str:
    """A rate in a sentence: four decimals, or as many as show two significant digits of a
    rate below 0.001 (``0.0008`` -> ``0.00080``, ``1.9e-5`` -> ``0.000019``), so that a rare
    collision is not printed as ``0.0000``; exactly 0 is ``0``."""
    if x == 0 or not math.isfinite(x):
        return "0" if x == 0 else f"{x}"
    digits = max(4, 1 - math.floor(math.log10(abs(x))))
    return f"{x:.{digits}f}"


def share(x: float) -> str:
    """A share of a whole as a percentage with one decimal (``0.792`` -> ``79.2%``)."""
    text = f"{100 * x:.1f}%"
    return text[1:] if text.startswith("-") and not text.strip("-0.%") else text


def count(x: float) -> str:
    """An integer (``4500``; a count stored as a float, ``4500.0``, too)."""
    return str(int(round(x))) if float(x).is_integer() else rate(x)


_FORMATS = {"seconds": seconds, "rate": rate, "share": share, "count": count}


def cell(value: object, kind: str = "rate") -> str:
    """One table cell: a number in the format of ``kind``, a missing number blank, a boolean
    and any other value as ``str``."""
    if value is None:
        return ""
    if isinstance(value, bool) or not isinstance(value, int | float):
        try:  # numpy scalars
            import numpy as np

            if isinstance(value, np.bool_):
                return str(bool(value))
            if isinstance(value, np.integer | np.floating):
                return cell(value.item(), kind)
        except ImportError:  # pragma: no cover - numpy is a dependency
            pass
        return str(value)
    if isinstance(value, float) and math.isnan(value):
        return ""
    if isinstance(value, int) and kind in ("rate", "count"):
        return str(value)
    return _FORMATS[kind](float(value))
