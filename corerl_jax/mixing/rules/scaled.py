"""A scale-free rule: ``λ_t = λ_max (1 − exp(−C |δ_{t−1}| / σ_t))``.

``σ_t`` is a running scale of ``|δ|``: an exponential moving average with decay ``decay``
(default 0.99, a memory of about 100 steps) over the TD errors seen so far, bias-corrected
as Adam's moments are (``m_t / w_t`` with ``m`` and ``w`` the EMAs of ``|δ|`` and of 1,
both started at 0). So the start needs no guess of the reward's scale: after the first
update ``σ = |δ_first|``, which scales with the reward exactly as every later ``|δ|``.
Multiplying every TD error by ``k > 0`` multiplies ``m`` by ``k`` and leaves ``w``
alone, so ``|δ| / σ`` and λ are unchanged up to float rounding: the rule's C need not be
retuned for a reward's units. ``σ`` is floored at ``sigma_floor`` (1e-8) so the ratio is
defined before the first TD error (``σ_0 = 0``) and while every ``|δ|`` so far is 0; the
floor touches only such steps, where λ is then ``λ_max (1 − exp(0)) = 0`` or close.

Constants (``mixing.scaled:``): ``C`` (default 0.3: chosen once on the cartpole DDPG
task, docs/lambda_rules.md), ``decay`` in [0, 1), ``sigma_floor`` > 0; all traced, so
each can be a grid axis (``--grid mixing.scaled.C=0.5,1,2``). ``λ_max`` is the shared
``mixing.lam_max``.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from corerl_jax import fields
from corerl_jax.mixing.rules.base import Rule, section_dict


@struct.dataclass
class ScaledConstants:
    """The scaled rule's traced constants (``mixing.scaled:``)."""

    C: float = 0.3
    decay: float = 0.99
    sigma_floor: float = 1e-8


@struct.dataclass
class ScaledState:
    """``m``, ``w``: the EMAs of ``|δ|`` and of 1 (float32 scalars, both 0 at the start)."""

    m: object
    w: object


def constants(section, prefix: str = "mixing.scaled", lookup=None) -> ScaledConstants:
    """The section checked: ``C >= 0``, ``decay`` in [0, 1), ``sigma_floor > 0``."""
    c = ScaledConstants(**fields.build_kwargs(ScaledConstants, section_dict(section, prefix),
                                              prefix))
    fields.positive(c.C, f"{prefix}.C", allow_zero=True)
    fields.in_unit(c.decay, f"{prefix}.decay", open_high=True)
    fields.positive(c.sigma_floor, f"{prefix}.sigma_floor")
    return c


def init(c: ScaledConstants) -> ScaledState:
    """``m = w = 0``: no TD error seen."""
    zero = jnp.zeros((), jnp.float32)
    return ScaledState(zero, zero)


def scale(state: ScaledState, c: ScaledConstants):
    """``σ = max(m / w, sigma_floor)`` (``sigma_floor`` before any update)."""
    return jnp.maximum(state.m / jnp.maximum(state.w, 1e-30), c.sigma_floor)


def update(state: ScaledState, td_prev, c: ScaledConstants, mixing):
    """Fold ``|td_prev|`` into σ, then ``λ_max (1 − exp(−C |td_prev| / σ))``."""
    a = jnp.abs(td_prev)
    state = ScaledState(c.decay * state.m + (1.0 - c.decay) * a,
                        c.decay * state.w + (1.0 - c.decay))
    lam = mixing.lam_max * (1.0 - jnp.exp(-c.C * a / scale(state, c)))
    return lam, state


RULE = Rule("scaled", constants, init, update, doc="lam_max (1 - exp(-C |td| / ema|td|))")
