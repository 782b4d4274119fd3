"""The paper's rule (eq. 9): ``λ_t = λ_max (1 − exp(−C |δ_{t−1}|))``, C = ``mixing.lam_c``.

Stateless. Its constants stay where they always were (``mixing.lam_max``,
``mixing.lam_c``), so a config written for the paper runs the same program as before;
the ``mixing.paper:`` section takes no key.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from corerl_jax import fields
from corerl_jax.mixing.rules.base import Rule, section_dict


@struct.dataclass
class PaperConstants:
    """No constants of its own: ``lam_max`` and ``lam_c`` are the mixing section's."""


def adaptive_lambda(td_error: jax.Array, lam_max: jax.Array, c: jax.Array) -> jax.Array:
    """Paper eq. 9: ``lam_max * (1 - exp(-c * |td_error|))``, in ``[0, lam_max)``.

    A large TD error means the critic predicts poorly here, so lean on the prior.
    """
    return lam_max * (1.0 - jnp.exp(-c * jnp.abs(td_error)))


def constants(section, prefix: str = "mixing.paper", lookup=None) -> PaperConstants:
    """``mixing.paper:`` must be empty (its constants are ``mixing.lam_max``/``lam_c``)."""
    data = section_dict(section, prefix)
    if data:
        raise fields.ConfigError(f"{prefix}: the paper's rule reads mixing.lam_max and"
                                 f" mixing.lam_c; unknown key(s) {sorted(data)}")
    return PaperConstants()


def init(c: PaperConstants):
    """No state."""
    return ()


def update(state, td_prev, c: PaperConstants, mixing):
    """``(adaptive_lambda(td_prev, mixing.lam_max, mixing.lam_c), state)``."""
    return adaptive_lambda(td_prev, mixing.lam_max, mixing.lam_c), state


RULE = Rule("paper", constants, init, update, doc="lam_max (1 - exp(-lam_c |td|))")
