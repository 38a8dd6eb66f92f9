"""Fixtures shared by the test modules."""

from __future__ import annotations

import os

import pytest

from lanegame.grid import expert_policy
from lanegame.scenarios import load_road


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory):
    """The drive-speed cache (lanegame.pipeline.budget) in a temporary directory, not the
    user's ~/.cache: the tests measure on their own (subprocesses inherit it)."""
    old = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("cache"))
    yield
    if old is None:
        os.environ.pop("XDG_CACHE_HOME", None)
    else:
        os.environ["XDG_CACHE_HOME"] = old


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


@pytest.fixture(scope="session")
def basis_dir(tmp_path_factory):
    """A stand-in basis: the expert of each basis road R1..R8 as its primitive, saved as
    ``policies/<road>.npz`` the way ``lanegame basis`` writes them."""
    d = tmp_path_factory.mktemp("basis")
    (d / "policies").mkdir()
    for i in range(1, 9):
        expert_policy(load_road(f"R{i}").terrain, 5, name=f"R{i}").save(
            d / "policies" / f"R{i}.npz")
    return d
