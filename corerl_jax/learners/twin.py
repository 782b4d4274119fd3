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
    action_layer: int = 2  # where the action enters each critic (Critic's field)
    small_init: bool = True  # each critic's output layer uniform ±3e-3 (Critic's field)

    @nn.compact
    def __call__(self, obs, action):
        twin = nn.vmap(Critic, variable_axes={"params": 0}, split_rngs={"params": True},
                       in_axes=None, out_axes=0, axis_size=N_CRITICS)
        return twin(hidden=tuple(self.hidden), action_layer=self.action_layer,
                    small_init=self.small_init)(obs, action)


def first_critic(twin: TwinCritic, params, obs, action) -> jax.Array:
    """``Q_1(s, a)`` alone (``[...]``): the first twin's slice of ``params`` through one
    :class:`Critic`, for TD3's actor: ``twin.apply(params, obs, action)[0]`` up to the
    order of XLA's sums, at half its cost (XLA computes the whole pair before a slice)."""
    one = {"params": jax.tree.map(lambda x: x[0], params["params"]["VmapCritic_0"])}
    return Critic(hidden=tuple(twin.hidden), action_layer=twin.action_layer,
                  small_init=twin.small_init).apply(one, obs, action)


def min_q(q: jax.Array) -> jax.Array:
    """The pessimistic value ``min`` over the twin axis: ``[2, ...] -> [...]``.

    A select on ``q[0] <= q[1]``, not ``jnp.min``: the gradient of a min reduction divides
    by the number of entries equal to the result, recomputed in the backward pass, and
    where XLA compiles the two passes differently (fused or not) that count can be 0
    (NaN; seen in SAC's actor gradient at XLA:CPU's optimisation level 0). The select's
    gradient goes to the chosen critic, whatever the last bits."""
    return jnp.where(q[0] <= q[1], q[0], q[1])


def twin_mse(q: jax.Array, y: jax.Array) -> jax.Array:
    """Sum over the twins of each critic's mean squared error to the target ``y [B]``
    (``q [2, B]``; ``y`` carries no gradient): each critic is fit on its own, as in TD3."""
    return jnp.sum(jnp.mean((q - jax.lax.stop_gradient(y)[None]) ** 2, axis=-1))
