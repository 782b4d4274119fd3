"""A preallocated, fixed-capacity replay buffer of transitions, as a pytree.

Why not a library buffer: DDPG needs explicit ``next_obs`` transitions (a flat
trajectory buffer pairs t with t+1, which is wrong across episode boundaries), and the
sweep vmaps thousands of buffers, so writes must be O(1) indexed updates that XLA keeps
in place. :func:`add` therefore never branches on a per-run value: a masked write is
``where(valid, new_row, old_row)`` on ONE row, never a select over the whole buffer.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


@struct.dataclass
class Transition:
    """One step. Leaves have shape ``[...]`` per transition, ``[N, ...]`` in a buffer."""

    obs: jax.Array  # [O]
    u_rl: jax.Array  # [A], the learner's own action (with exploration noise)
    u_prior: jax.Array  # [A], the prior's action
    action: jax.Array  # [A], the executed (mixed, clipped) action
    reward: jax.Array  # []
    next_obs: jax.Array  # [O]
    terminated: jax.Array  # [], 1.0 when the episode ended in a terminal state
    lam: jax.Array = 0.0  # [], the lambda the action was mixed with


@struct.dataclass
class ReplayBuffer:
    """A fixed-capacity ring buffer of :class:`Transition` rows, as a pytree.

    ``data`` leaves are ``[capacity, ...]`` (``[G, capacity, ...]`` across a sweep); ``ptr``
    and ``size`` are int32 ``[]``.
    """

    data: Transition  # leaves [capacity, ...]
    ptr: jax.Array  # int32 [], next slot to write
    size: jax.Array  # int32 [], number of filled slots (<= capacity)

    @property
    def capacity(self) -> int:
        """Number of slots, the leading axis of ``data`` (a static int)."""
        return self.data.reward.shape[0]

    def filled_part(self) -> ReplayBuffer:
        """A sweep's host copy (leaves ``[G, capacity, ...]``) cut to the slots any run has
        filled: what a checkpoint saves, as the rest are zeros (it pads them back)."""
        n = int(np.max(self.size)) if np.size(self.size) else 0
        return self.replace(data=jax.tree.map(lambda a: a[:, :n], self.data))


def init(example: Transition, capacity: int) -> ReplayBuffer:
    """An empty buffer shaped like ``example`` (one transition) with ``capacity`` slots."""
    if capacity <= 0:
        raise ValueError(f"replay buffer capacity must be > 0, got {capacity}")
    data = jax.tree.map(
        lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.result_type(x)), example
    )
    zero = jnp.zeros((), jnp.int32)
    return ReplayBuffer(data=data, ptr=zero, size=zero)


def add(buffer: ReplayBuffer, transition: Transition, valid: jax.Array = True) -> ReplayBuffer:
    """Write one transition at ``ptr`` (wrapping around) if ``valid``; O(1), in place."""
    valid = jnp.asarray(valid, bool)
    idx = buffer.ptr

    def write(store, new):
        row = jnp.where(valid, new, store[idx])
        return store.at[idx].set(row)

    data = jax.tree.map(write, buffer.data, transition)
    step = valid.astype(jnp.int32)
    return ReplayBuffer(
        data=data,
        ptr=(buffer.ptr + step) % buffer.capacity,
        size=jnp.minimum(buffer.size + step, buffer.capacity),
    )


def sample(buffer: ReplayBuffer, key: jax.Array, batch_size: int) -> Transition:
    """``batch_size`` transitions drawn uniformly, with replacement, from filled slots.

    With an empty buffer the indices are all 0 (the caller masks the update).
    """
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1))
    return jax.tree.map(lambda store: store[idx], buffer.data)


def nbytes(example: Transition, capacity: int) -> int:
    """Bytes of a buffer of ``capacity`` transitions shaped like ``example``."""
    return capacity * sum(
        int(jnp.size(x)) * jnp.dtype(jnp.result_type(x)).itemsize for x in jax.tree.leaves(example)
    )
