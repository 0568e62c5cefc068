"""The flight rules, as a table the simulator composes (seed §2.2 eqs 10–27, §3 eqs 28–32).

To add a rule: write ``rules/<name>.py`` exposing a :class:`Rule`, and add it to :data:`RULES`; its
weight then becomes a key of every swarm's ``[weights]`` table in a scenario.
"""

from __future__ import annotations

from .alliance import ALLIANCE
from .base import Rule, RuleOutput, Sense
from .blend import blend, blend_reference
from .cohesion import COHESION
from .dispersion import DISPERSION
from .evasion import EVASION
from .following import FOLLOWING
from .homing import HOMING

__all__ = [
    "RULES",
    "RULE_NAMES",
    "Rule",
    "RuleOutput",
    "Sense",
    "blend",
    "blend_reference",
    "rule",
]

#: the (ordered) rule table; weights arrays follow this order
RULES: tuple[Rule, ...] = (COHESION, FOLLOWING, HOMING, DISPERSION, ALLIANCE, EVASION)
RULE_NAMES: tuple[str, ...] = tuple(r.name for r in RULES)


def rule(name: str) -> Rule:
    """The rule called ``name``."""
    for r in RULES:
        if r.name == name:
            return r
    raise KeyError(f"unknown rule {name!r}; expected one of {', '.join(RULE_NAMES)}")
