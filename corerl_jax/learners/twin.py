"""Twin critics (TD3, SAC): one critic module vmapped over a leading axis of 2.

Two independent ``Q(s, a)`` (the DDPG critic's shape, :class:`corerl_jax.learners.networks.Critic`)
with their parameters stacked on a leading axis, as rejax and SBX build them: one set of
kernels evaluates both, and the pessimistic value is the ``min`` over that axis.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from corerl_jax.learners.networks import Critic

N_CRITICS = 2


class TwinCritic(nn.Module):
    """``obs [..., O], action [..., A] -> Q [2, ...]``: two critics, parameters ``[2, ...]``."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs, action):
        twin = nn.vmap(Critic, variable_axes={"params": 0}, split_rngs={"params": True},
                       in_axes=None, out_axes=0, axis_size=N_CRITICS)
        return twin(hidden=tuple(self.hidden))(obs, action)


def min_q(q: jax.Array) -> jax.Array:
    """The pessimistic value ``min`` over the twin axis: ``[2, ...] -> [...]``."""
    return jnp.min(q, axis=0)


def twin_mse(q: jax.Array, y: jax.Array) -> jax.Array:
    """Sum over the twins of each critic's mean squared error to the target ``y [B]``
    (``q [2, B]``; ``y`` carries no gradient): each critic is fit on its own, as in TD3."""
    return jnp.sum(jnp.mean((q - jax.lax.stop_gradient(y)[None]) ** 2, axis=-1))
