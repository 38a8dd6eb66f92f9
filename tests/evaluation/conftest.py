"""Fixtures shared by the evaluation tests."""

from __future__ import annotations

import pytest

from lanegame.grid import expert_policy
from lanegame.scenarios import load_road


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
