"""The policies' roles (lanegame.pipeline.roles): one enumeration read from the names, the
tables' order, and no other module parsing a role from a name's prefix."""

from __future__ import annotations

import re
from pathlib import Path

import lanegame
from lanegame.pipeline.evaluate import COMPOSITES
from lanegame.pipeline.results import COMPOSITION_NAMES
from lanegame.pipeline.roles import EXPERT, ORACLE, Role, is_primitive, policy_order, role_of


def test_roles_of_names():
    names = ("composite", "composite-purified", "composite-assigned", "composite-gpi",
             "optimal", "R3", "expert", "random", "keep-lane", "mwal-seed2")
    assert [role_of(p) for p in names] == [
        Role.COMPOSITE, Role.COMPOSITE, Role.COMPOSITE, Role.COMPOSITE, Role.ORACLE,
        Role.PRIMITIVE, Role.DEMONSTRATOR, Role.BASELINE, Role.BASELINE, Role.PRIMITIVE]
    assert [p for p in names if is_primitive(p)] == ["R3", "mwal-seed2"]
    assert role_of(EXPERT).is_baseline and role_of("random").is_baseline
    assert not role_of(ORACLE).is_baseline and not role_of("R1").is_baseline


def test_every_composite_the_pipeline_makes_is_a_composite():
    assert {role_of(n) for n in (*COMPOSITES, *COMPOSITION_NAMES)} == {Role.COMPOSITE}


def test_policy_order():
    # composites (the thesis's first), primitives in natural order, baselines, the oracle
    got = policy_order(["optimal", "R10", "random", "composite-gpi", "R2", "expert",
                        "composite", "R2"])
    assert got == ["composite", "composite-gpi", "R2", "R10", "expert", "random", "optimal"]


def test_no_module_parses_a_role_from_a_name():
    # the roles are read in one place: no other module compares a policy name with a role's
    # prefix or the oracle's name, or defines its own test of a primitive (the built-in
    # policies a user names to drive, "expert" and "random", are choices, not roles)
    src = Path(lanegame.__file__).resolve().parent
    pattern = re.compile(r'startswith\(\s*"composite|startswith\(COMPOSITE|== "optimal"'
                         r'|in BASELINES|def is_primitive|def role\b|def _kind\b')
    found = [f"{p.relative_to(src)}:{i}" for p in src.rglob("*.py")
             if p.name != "roles.py"
             for i, line in enumerate(p.read_text().splitlines(), 1) if pattern.search(line)]
    assert found == []
