"""The policies' roles in an evaluation, from their names: the one vocabulary every table,
verdict and report reads a policy's part from (docs/model.md sections 5 and 9).

A metrics or replicates row names its policy; the name says what the policy is:

- ``composite`` and every name starting with it (``composite-assigned``, ``composite-gpi``,
  ``composite-gated``, ``composite-purified``, ``composite-assigned-rows``): the Phase 2
  strategies (thesis Algorithm 3, section 4.4; docs/model.md sections 4 and 4.9);
- ``optimal``: the oracle, the exact best response on the road (a reference, never a learner);
- ``expert``: the demonstrator, the thesis's heuristic expert (4.3.1), the yardstick of every
  evaluation (docs/model.md section 5.6);
- ``random`` (thesis 4.3.2) and ``keep-lane``: the other fixed baselines of a batch;
- any other name: a primitive, a basis policy learned in Phase 1 (thesis Algorithm 2).
"""

from __future__ import annotations

import enum
from collections.abc import Iterable

from ..road import natural_key

__all__ = ["BASELINES", "COMPOSITE", "EXPERT", "ORACLE", "Role", "is_primitive",
           "policy_order", "role_of"]

#: The thesis's composite (the per-state mixture of Algorithm 3), and the prefix of every
#: composite's name.
COMPOSITE = "composite"

#: The oracle row: the optimal policy of the road's own reward under the composition's
#: collision weight (docs/model.md section 4.9; not a learner).
ORACLE = "optimal"

#: The demonstrator row: the thesis's heuristic expert (4.3.1), driven on every road as the
#: yardstick of every evaluation (docs/model.md section 5.6). No composition reads it.
EXPERT = "expert"

#: The fixed policies beside the learners: the demonstrator, the random policy (thesis 4.3.2)
#: and the keep-lane policy of a batch.
BASELINES = (EXPERT, "random", "keep-lane")


class Role(enum.Enum):
    """A policy's part in an evaluation (:func:`role_of` reads it from the name)."""

    COMPOSITE = "composite"        # a Phase 2 strategy
    PRIMITIVE = "primitive"        # a basis policy (Phase 1)
    DEMONSTRATOR = "demonstrator"  # expert: the yardstick
    BASELINE = "baseline"          # random, keep-lane
    ORACLE = "oracle"              # optimal: the exact best response, a reference

    @property
    def is_baseline(self) -> bool:
        """A fixed policy beside the learners (the demonstrator, random, keep-lane)."""
        return self in (Role.DEMONSTRATOR, Role.BASELINE)

    @property
    def rank(self) -> int:
        """The role's place in the tables: composites, primitives, baselines (the
        demonstrator among them), the oracle."""
        return _RANK[self]


_RANK = {Role.COMPOSITE: 0, Role.PRIMITIVE: 1, Role.DEMONSTRATOR: 2, Role.BASELINE: 2,
         Role.ORACLE: 3}


def role_of(policy: object) -> Role:
    """The role of the policy named ``policy`` (the module's docstring lists the names)."""
    p = str(policy)
    if p.startswith(COMPOSITE):
        return Role.COMPOSITE
    if p == ORACLE:
        return Role.ORACLE
    if p == EXPERT:
        return Role.DEMONSTRATOR
    if p in BASELINES:
        return Role.BASELINE
    return Role.PRIMITIVE


def is_primitive(policy: object) -> bool:
    """A basis primitive: not a composite, the oracle, the demonstrator or a baseline."""
    return role_of(policy) is Role.PRIMITIVE


def policy_order(policies: Iterable) -> list[str]:
    """The distinct policies in the tables' order: composites (``composite`` first),
    primitives, baselines, then the oracle; by natural order of the name within each."""
    return sorted({str(p) for p in policies}, key=lambda p: (
        role_of(p).rank, p != COMPOSITE, natural_key(p)))
