"""Number formatting for printed tables: fixed decimals without a negative zero.

``f"{-1e-12:.4f}"`` is ``-0.0000``, which reads as a sign where there is none; every table the
commands print goes through :func:`fixed`.
"""

from __future__ import annotations

from collections.abc import Callable


def fixed(digits: int) -> Callable[[float], str]:
    """A ``float_format`` for pandas: ``digits`` decimals, and ``-0.00..`` printed as ``0.00..``."""
    def fmt(x: float) -> str:
        text = f"{x:.{digits}f}"
        return text[1:] if text.startswith("-") and not text.strip("-0.") else text
    return fmt
