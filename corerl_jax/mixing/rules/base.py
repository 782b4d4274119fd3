"""What a λ rule is: a name, a struct of traced constants and two pure functions.

A rule is like an optax ``GradientTransformation``: ``init(constants) -> state`` and
``update(state, td_prev, constants, mixing) -> (lam_rule, state)``, both pure and
elementwise in the run (the sweep vmaps them over its runs). ``td_prev`` is the previous
step's TD error (a scalar), ``mixing`` the shared :class:`~corerl_jax.mixing.Mixing`
struct (``lam_max``, the paper's ``lam_c``), ``lam_rule`` the rule's λ in ``[0, lam_max]``.
The schedule (:func:`corerl_jax.mixing.step_lambda`) decides when the rule's λ is used
(after the warm-up, from each episode's second step) and calls ``update`` only on steps
with a previous one, so a rule's state sees real TD errors only.

``constants(section, prefix, lookup)`` builds the constants from the config's
``mixing.<name>:`` mapping (a one-line :class:`~corerl_jax.fields.ConfigError` naming
``{prefix}.FIELD`` on a bad value); ``lookup(name)`` gives another rule and its constants
(a rule that wraps another, as ``certified`` does). ``prepare(constants, context)``, where
given, runs on the host once before the sweep (``certified`` computes its floor there);
``context`` is what the sweep offers (:class:`PrepareContext`). ``lower(constants)``, where
given, is a λ the schedule never mixes below, its warm-up included (``certified``'s floor).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any


@dataclasses.dataclass(frozen=True)
class Rule:
    """One λ rule (hashable: it is static in the compiled program)."""

    name: str
    constants: Callable[..., Any]  # (section, prefix, lookup) -> constants struct
    init: Callable[[Any], Any]  # constants -> state (a pytree, () when stateless)
    update: Callable[..., tuple]  # (state, td_prev, constants, mixing) -> (lam, state)
    prepare: Callable[..., Any] | None = None  # (constants, PrepareContext) -> constants
    lower: Callable[[Any], Any] | None = None  # constants -> a λ the schedule never goes below
    doc: str = ""  # one line: the formula, for listings


@dataclasses.dataclass(frozen=True)
class PrepareContext:
    """What the sweep hands a rule's ``prepare`` before anything compiles.

    ``config`` is the sweep's :class:`~corerl_jax.config.Config`; ``certify(ladder, safe)``,
    where the sweep can offer it (None: no certificate exists for the env and prior), is
    the smallest λ of ``ladder`` whose certified invariant set lies inside the safe set
    (``safe``: ``((coordinate, low, high), ...)`` narrowing the env's non-terminal region),
    or None where none does.
    """

    config: Any
    certify: Callable[[list[float]], Any] | None = None


def section_dict(section: Mapping | None, prefix: str) -> dict:
    """``section`` as a dict, or a one-line error naming ``prefix`` when it is no mapping."""
    from corerl_jax.fields import ConfigError

    if section is None:
        return {}
    if not isinstance(section, Mapping):
        raise ConfigError(f"{prefix}: expected a mapping, got {section!r}")
    return dict(section)
