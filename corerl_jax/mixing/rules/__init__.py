"""The λ rules, registered by name: ``paper`` (eq. 9), ``scaled``, ``certified``.

:func:`get` takes a registered name or a user's rule by import path
(``"mypkg.rules:MY_RULE"``, an object with a :class:`~.base.Rule`'s attributes);
:func:`register` adds one under its ``name``. docs/lambda_rules.md says how to write one.
"""

from __future__ import annotations

import importlib

from corerl_jax.fields import ConfigError
from corerl_jax.mixing.rules import certified, paper, scaled
from corerl_jax.mixing.rules.base import PrepareContext, Rule

__all__ = ["RULES", "PrepareContext", "Rule", "build_constants", "get", "names", "register"]

RULES: dict[str, Rule] = {r.name: r for r in (paper.RULE, scaled.RULE, certified.RULE)}


def register(rule) -> None:
    """Add ``rule`` under ``rule.name`` (a later rule of the same name replaces it)."""
    for attr in ("name", "constants", "init", "update"):
        if not hasattr(rule, attr):
            raise TypeError(f"a λ rule needs {attr!r}: {rule!r}")
    RULES[rule.name] = rule


def names() -> tuple[str, ...]:
    """The registered rules' names."""
    return tuple(RULES)


def get(spec: str):
    """The rule ``spec`` names: a registered name or ``"module:attribute"``.

    Raises :class:`~corerl_jax.fields.ConfigError` in one line naming what is known.
    """
    spec = str(spec)
    if spec in RULES:
        return RULES[spec]
    if ":" in spec:
        module, _, attr = spec.partition(":")
        try:
            rule = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as e:
            raise ConfigError(f"sweep.rules: cannot import the rule {spec!r}: {e}") from None
        register(rule)
        return rule
    raise ConfigError(f"sweep.rules: unknown rule {spec!r}; expected one of {list(RULES)}"
                      " or an import path 'module:attribute'")


def build_constants(spec: str, sections: dict):
    """``(rule, constants)`` of ``spec`` from the ``mixing.<name>:`` sections (a mapping
    name -> mapping); a wrapping rule's base is looked up the same way."""
    rule = get(spec)

    def lookup(name):
        return build_constants(name, sections)

    return rule, rule.constants(sections.get(rule.name), f"mixing.{rule.name}", lookup)
