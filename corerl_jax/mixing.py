"""The CORE-RL mixing rule and the paper's adaptive, TD-error-driven weight.

``u = u_rl / (1 + lam) + lam / (1 + lam) * u_prior`` (paper eq. 3): the prior acts as a
functional regulariser of weight ``lam`` on the RL policy. Both functions are pure and
elementwise, so they vmap over ``lam`` (a traced value, never a Python constant). A
configured lambda is validated (finite, >= 0) by :mod:`corerl_jax.config` before any
program is built; traced values cannot be checked here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class MixingHParams:
    """The λ schedule every learner's ``HParams`` starts with (float scalars, ``[G]`` in a sweep).

    Fixed ``lam``, or (``adaptive`` = 1) ``lam_max (1 - exp(-lam_c |td|))`` with
    ``lam_warmup`` at each episode's first step and for the first ``warmup_episodes``.
    """

    lam: jax.Array  # fixed weight (unused when adaptive)
    adaptive: jax.Array  # 1.0: adaptive lambda, 0.0: fixed
    lam_max: jax.Array
    lam_c: jax.Array
    lam_warmup: jax.Array
    warmup_episodes: jax.Array


def mix_weights(lam: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(1/(1+lam), lam/(1+lam))``, the weights of the RL action and of the prior."""
    w_rl = 1.0 / (1.0 + lam)
    return w_rl, 1.0 - w_rl


def mix(u_rl: jax.Array, u_prior: jax.Array, lam: jax.Array) -> jax.Array:
    """Mixed action ``u_rl/(1+lam) + lam/(1+lam)*u_prior``.

    Args:
      u_rl: RL action, shape ``[A]`` (or any shape broadcasting with ``u_prior``).
      u_prior: prior action, same shape as ``u_rl``.
      lam: regularisation weight >= 0, a scalar (``inf`` gives ``u_prior``).

    Returns:
      The mixed action, shape of ``u_rl``. It is not clipped: the env saturates it.
    """
    u_rl = jnp.asarray(u_rl)
    u_prior = jnp.asarray(u_prior)
    if u_rl.shape != u_prior.shape:
        raise ValueError(f"mix: u_rl shape {u_rl.shape} != u_prior shape {u_prior.shape}")
    lam = jnp.asarray(lam)
    if lam.ndim != 0:
        raise ValueError(f"mix: lam must be a scalar (vmap to mix over many), got {lam.shape}")
    w_rl, w_prior = mix_weights(lam)  # lam = inf gives exactly (0, 1)
    return w_rl * u_rl + w_prior * u_prior


def adaptive_lambda(td_error: jax.Array, lam_max: jax.Array, c: jax.Array) -> jax.Array:
    """Paper eq. 9: ``lam_max * (1 - exp(-c * |td_error|))``, in ``[0, lam_max)``.

    A large TD error means the critic predicts poorly here, so lean on the prior.
    """
    return lam_max * (1.0 - jnp.exp(-c * jnp.abs(td_error)))
