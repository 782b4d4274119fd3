"""Ornstein-Uhlenbeck exploration noise (DDPG), one state per run, reset per episode.

``x_{t+1} = x_t + theta (mu - x_t) dt + sigma sqrt(dt) eps``, ``eps ~ N(0, I)``, with
``mu = 0``. Its stationary variance is ``sigma^2 dt / (1 - (1 - theta dt)^2)``
(about ``sigma^2 / (2 theta)`` for small dt).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def ou_step(x: jax.Array, key: jax.Array, sigma, theta, dt) -> jax.Array:
    """One OU update of the noise state ``x`` (shape ``[A]``)."""
    eps = jax.random.normal(key, x.shape, x.dtype)
    return x - theta * x * dt + sigma * jnp.sqrt(dt) * eps


def ou_stationary_variance(sigma, theta, dt):
    """Exact stationary variance of the discrete OU recursion above."""
    a = 1.0 - theta * dt
    return sigma**2 * dt / (1.0 - a**2)
