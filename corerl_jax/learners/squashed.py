"""SAC's tanh-squashed Gaussian policy and its log-probability.

``u ~ N(mean(s), std(s)^2)`` per action dimension, ``y = tanh(u)`` in ``(-1, 1)``, and
the action ``low + (y + 1)(high - low)/2``. The log-density is that of ``y``, the policy
in the normalised action space ``(-1, 1)^A``, as SB3, SBX and rejax define it (their envs
are rescaled to ``[-1, 1]``): then a target entropy of ``-A`` means the same for every
env, whatever its units. By the change of variables
``log pi(y) = log N(u) - sum log(1 - tanh(u)^2)``, and the correction is computed as
``2 (log 2 - u - softplus(-2u))``, which is exact and finite where ``tanh(u)`` rounds
to ±1. The density of the action in env units differs by the constant
``sum log((high - low)/2)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0  # the log std's default range (CleanRL's bounds)


def _small_uniform(scale: float = 3e-3):
    def init(key, shape, dtype=jnp.float32):
        return jax.random.uniform(key, shape, dtype, -scale, scale)

    return init


class SquashedGaussianActor(nn.Module):
    """``obs [..., O] -> (mean [..., A], log_std [..., A])`` of the Gaussian before tanh.

    ReLU MLP; both heads start small (uniform ±3e-3, as the DDPG actor's output), so an
    initial policy's mean action is near the middle of the bounds and its log std near
    the middle of ``[log_std_min, LOG_STD_MAX]`` (std ≈ 0.22 before tanh). ``log_std:
    tanh`` squashes the head into that range (CleanRL's rule), so it has a gradient
    everywhere; ``clip`` clips it there (SB3's, rejax's rule: an initial std near 1 with
    flax's default init, no gradient beyond the bounds).
    """

    hidden: Sequence[int]
    action_size: int
    small_init: bool = True  # both heads uniform ±3e-3, else flax's default
    log_std: str = "tanh"  # tanh | clip
    log_std_min: float = LOG_STD_MIN

    @nn.compact
    def __call__(self, obs):
        h = obs
        for width in self.hidden:
            h = nn.relu(nn.Dense(width)(h))
        init = _small_uniform() if self.small_init else nn.linear.default_kernel_init
        mean = nn.Dense(self.action_size, kernel_init=init)(h)
        raw = nn.Dense(self.action_size, kernel_init=init)(h)
        if self.log_std == "clip":
            return mean, jnp.clip(raw, self.log_std_min, LOG_STD_MAX)
        lo = self.log_std_min
        return mean, lo + 0.5 * (LOG_STD_MAX - lo) * (jnp.tanh(raw) + 1.0)


def log_one_minus_tanh_sq(u: jax.Array) -> jax.Array:
    """``log(1 - tanh(u)^2)``, elementwise, as ``2 (log 2 - u - softplus(-2u))`` (stable)."""
    return 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def gaussian_log_prob(u: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """``sum log N(u; mean, exp(log_std)^2)`` over the last axis: ``[..., A] -> [...]``."""
    z = (u - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * math.log(2.0 * math.pi), axis=-1)


def log_prob(u: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """``log pi(tanh(u))`` of the squashed policy in ``(-1, 1)^A``, from the pre-tanh
    sample ``u``: ``[..., A] -> [...]``."""
    return gaussian_log_prob(u, mean, log_std) - jnp.sum(log_one_minus_tanh_sq(u), axis=-1)


def sample(key: jax.Array, mean: jax.Array, log_std: jax.Array):
    """A reparameterised draw: ``(y = tanh(u) [..., A], log pi(y) [...])``, ``u`` Gaussian."""
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape, mean.dtype)
    return jnp.tanh(u), log_prob(u, mean, log_std)


def to_bounds(y: jax.Array, low: jax.Array, high: jax.Array) -> jax.Array:
    """``y [..., A]`` in ``[-1, 1]`` mapped affinely onto ``[low, high]`` (``[A]`` each)."""
    low, high = jnp.broadcast_to(low, y.shape), jnp.broadcast_to(high, y.shape)
    return low + 0.5 * (y + 1.0) * (high - low)
