"""Fixtures shared by the test modules."""

from __future__ import annotations

import pytest


@pytest.fixture
def one_line_error():
    """``check(code, err, *needles)``: a refused command exits 2 and writes exactly one stderr
    line ``lanegame: error: ...`` that contains every needle, and no traceback."""

    def check(code: int, err: str, *needles: str) -> None:
        assert code == 2
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("lanegame: error: "), err
        assert "Traceback" not in err
        for needle in needles:
            assert needle in lines[0], lines[0]

    return check
