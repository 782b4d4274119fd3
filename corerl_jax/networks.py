"""DDPG actor and critic (flax linen), shaped as in the paper's reference code.

Actor: ReLU MLP, tanh output affinely scaled to ``[low, high]``. Critic: ``Q(s, a)``
with the action entering at the SECOND layer. Final layers start small
(uniform +-3e-3) so initial actions and Q values are near zero.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


def _small_uniform(scale: float = 3e-3):
    def init(key, shape, dtype=jnp.float32):
        return jax.random.uniform(key, shape, dtype, -scale, scale)

    return init


class Actor(nn.Module):
    """``mu(s)`` in ``[low, high]``; ``obs [O] -> action [A]``."""

    hidden: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, obs, low, high):
        h = obs
        for width in self.hidden:
            h = nn.relu(nn.Dense(width)(h))
        t = jnp.tanh(nn.Dense(self.action_size, kernel_init=_small_uniform())(h))
        low, high = jnp.broadcast_to(low, t.shape), jnp.broadcast_to(high, t.shape)
        return low + 0.5 * (t + 1.0) * (high - low)


class Critic(nn.Module):
    """``Q(s, a)``; ``obs [O], action [A] -> []``. Two hidden layers; action at the 2nd."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs, action):
        h = nn.relu(nn.Dense(self.hidden[0])(obs))
        h = jnp.concatenate([h, action], axis=-1)
        h = nn.relu(nn.Dense(self.hidden[1])(h))
        return nn.Dense(1, kernel_init=_small_uniform())(h)[..., 0]
