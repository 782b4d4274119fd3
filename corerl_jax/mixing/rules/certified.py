"""The certified-safe rule: ``λ_t = max(λ_base,t, λ_floor)``.

``λ_floor`` is the smallest λ of a ladder (``mixing.certified.ladder``) whose robust
certificate (:mod:`corerl_jax.stability`) holds and whose certified invariant set lies
inside the safe set: the env's own non-terminal region by default (the cartpole: the
angle and cart limits at which an episode ends), narrowed by ``mixing.certified.safe``
(``{coordinate: [low, high]}``). It is computed on the host before the sweep
(``prepare``, with the certifier the sweep hands over) and is a traced constant after.
The base rule (``mixing.certified.base``, default ``paper``) is any other rule: this one
wraps it (composition, as optax chains transforms), so its state is the base's.

Refused in one line (:class:`~corerl_jax.fields.ConfigError`) where the sweep offers no
certificate for the env and prior (bang-bang or PID priors), or where no certified set of
the ladder fits inside the safe set.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from corerl_jax import fields
from corerl_jax.mixing.rules.base import Rule, section_dict

DEFAULT_LADDER = (0.5, 1.0, 2.0, 4.0, 8.0, 16.0)


@struct.dataclass
class CertifiedConstants:
    """``floor`` (traced; NaN until ``prepare``), the base rule and its constants, and the
    host-side settings (static): the λ ladder and the safe bounds by coordinate."""

    floor: float
    base_constants: object
    base: object = fields.static(None)  # the base Rule
    ladder: tuple = fields.static(DEFAULT_LADDER)
    safe: tuple = fields.static(())  # ((coordinate index, low, high), ...)


def constants(section, prefix: str = "mixing.certified", lookup=None) -> CertifiedConstants:
    """Keys ``base`` (a rule name, default ``paper``), ``ladder`` (λs > 0), ``safe``
    (``{index: [low, high]}``, state coordinates by index) and, for tests, ``floor``."""
    data = section_dict(section, prefix)
    unknown = sorted(set(data) - {"base", "ladder", "safe", "floor"})
    if unknown:
        raise fields.ConfigError(f"unknown key(s) {unknown} in {prefix}; expected some of"
                                 " ['base', 'floor', 'ladder', 'safe']")
    base_name = str(data.get("base", "paper"))
    if base_name == "certified":
        raise fields.ConfigError(f"{prefix}.base: the certified rule cannot wrap itself")
    base, base_c = lookup(base_name)
    ladder = tuple(float(x) for x in data.get("ladder", DEFAULT_LADDER))
    if not ladder or any(x <= 0 for x in ladder):
        raise fields.ConfigError(f"{prefix}.ladder: expected λs > 0, got {list(ladder)}")
    safe = data.get("safe") or {}
    if not isinstance(safe, dict):
        raise fields.ConfigError(f"{prefix}.safe: expected {{index: [low, high]}}, got {safe!r}")
    bounds = []
    for k, v in sorted(safe.items(), key=lambda kv: int(kv[0])):
        if not (isinstance(v, list | tuple) and len(v) == 2 and float(v[0]) < float(v[1])):
            raise fields.ConfigError(f"{prefix}.safe.{k}: expected [low, high], got {v!r}")
        bounds.append((int(k), float(v[0]), float(v[1])))
    floor = float(data.get("floor", float("nan")))
    return CertifiedConstants(floor, base_c, base, tuple(sorted(ladder)), tuple(bounds))


def init(c: CertifiedConstants):
    """The base rule's state."""
    return c.base.init(c.base_constants)


def update(state, td_prev, c: CertifiedConstants, mixing):
    """``(max(base λ, floor), base state)``."""
    lam, state = c.base.update(state, td_prev, c.base_constants, mixing)
    return jnp.maximum(lam, c.floor), state


def prepare(c: CertifiedConstants, context) -> CertifiedConstants:
    """``c`` with ``floor`` the smallest certified λ of the ladder whose set fits the safe
    set (a given ``floor`` is kept); a one-line ``ConfigError`` where none can be."""
    if c.floor == c.floor:  # set by hand (tests)
        return c
    certify = getattr(context, "certify", None)
    if certify is None:
        raise fields.ConfigError("mixing.certified: no robust certificate for this env and"
                                 " prior (the certified rule needs one: a linear prior with"
                                 " a stability certificate, not bang-bang or PID)")
    lam = certify(list(c.ladder), c.safe)
    if lam is None:
        raise fields.ConfigError(f"mixing.certified: no certified set of the λ ladder"
                                 f" {list(c.ladder)} lies inside the safe set")
    return c.replace(floor=float(lam))


def floor(c: CertifiedConstants) -> float:
    """The λ the rule never goes below (also through the schedule's warm-up)."""
    return c.floor


RULE = Rule("certified", constants, init, update, prepare=prepare, lower=floor,
            doc="max(base rule's λ, λ_floor of the robust certificate)")
