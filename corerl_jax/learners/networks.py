"""DDPG actor and critic (flax linen), shaped as in the paper's reference code.

Actor: ReLU MLP, tanh output affinely scaled to ``[low, high]``. Critic: ``Q(s, a)``
with the action entering at the SECOND layer (TD3 and SAC may set ``action_layer: 1``,
their papers' critic). Final layers start small (uniform +-3e-3) so initial actions and
Q values are near zero; TD3 and SAC may set ``last_layer_init: default`` (flax's
LeCun-normal, rejax's), which matters on Pendulum-v1 (docs/learners.md).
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


def last_kernel_init(small: bool):
    """The final layer's kernel init: uniform ±3e-3 (``small``) or flax's default."""
    return _small_uniform() if small else nn.linear.default_kernel_init


class Actor(nn.Module):
    """``mu(s)`` in ``[low, high]``; ``obs [O] -> action [A]``."""

    hidden: Sequence[int]
    action_size: int
    small_init: bool = True  # the output layer uniform ±3e-3, else flax's default

    @nn.compact
    def __call__(self, obs, low, high):
        h = obs
        for width in self.hidden:
            h = nn.relu(nn.Dense(width)(h))
        t = jnp.tanh(nn.Dense(self.action_size,
                              kernel_init=last_kernel_init(self.small_init))(h))
        low, high = jnp.broadcast_to(low, t.shape), jnp.broadcast_to(high, t.shape)
        return low + 0.5 * (t + 1.0) * (high - low)


class Critic(nn.Module):
    """``Q(s, a)``; ``obs [O], action [A] -> []``. Two hidden layers; the action enters
    at layer ``action_layer``: 2 (the DDPG paper's, the default) or 1, concatenated with
    the observation at the input (the TD3 and SAC papers', rejax's, SB3's)."""

    hidden: Sequence[int]
    action_layer: int = 2
    small_init: bool = True  # the output layer uniform ±3e-3, else flax's default

    @nn.compact
    def __call__(self, obs, action):
        if self.action_layer == 1:
            obs = jnp.concatenate([obs, action], axis=-1)
        h = nn.relu(nn.Dense(self.hidden[0])(obs))
        if self.action_layer == 2:
            h = jnp.concatenate([h, action], axis=-1)
        h = nn.relu(nn.Dense(self.hidden[1])(h))
        return nn.Dense(1, kernel_init=last_kernel_init(self.small_init))(h)[..., 0]


_ACTIVATIONS = {"tanh": jnp.tanh, "relu": nn.relu}


class GaussianPolicy(nn.Module):
    """Mean of the on-policy learners' Gaussian policy; ``obs [..., O] -> mean [..., A]``.

    Tanh output scaled to ``[low, high]`` (the reference PPO's ``tanh * a_bound``), so
    an initial policy acts inside the bounds. The state-independent log std is a
    separate parameter (kept outside this module so that its initial value can be a
    traced hyperparameter).
    """

    hidden: Sequence[int]
    action_size: int
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs, low, high):
        act = _ACTIVATIONS[self.activation]
        h = obs
        for width in self.hidden:
            h = act(nn.Dense(width)(h))
        t = jnp.tanh(nn.Dense(self.action_size, kernel_init=nn.initializers.orthogonal(0.01))(h))
        low, high = jnp.broadcast_to(low, t.shape), jnp.broadcast_to(high, t.shape)
        return low + 0.5 * (t + 1.0) * (high - low)


class ValueNet(nn.Module):
    """State value ``V(s)``; ``obs [..., O] -> [...]``."""

    hidden: Sequence[int]
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs):
        act = _ACTIVATIONS[self.activation]
        h = obs
        for width in self.hidden:
            h = act(nn.Dense(width)(h))
        return nn.Dense(1, kernel_init=nn.initializers.orthogonal(1.0))(h)[..., 0]
