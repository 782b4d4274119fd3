"""Learner-neutral rollouts: the control prior alone, the paper's baseline of every learner."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from corerl_jax import episode_stats
from envs_jax.base import PureEnv

Prior = Callable[[jax.Array], jax.Array]

# The kinds of episode a learner's one rollout body serves, in the order an episode (or
# iteration) runs them: learning, the prior alone from the same start (the paper's
# baseline), and the deterministic evaluation when one is due. A learner traces its env
# step, networks and statistics once for all three (the racecar's step alone is about 70
# XLA kernels); the kind is shared by every run of a sweep, so branches on it stay real
# branches under vmap.
TRAIN, PRIOR, EVAL = 0, 1, 2
KINDS = ("train", "prior", "eval")


def kinds_to_run(eval_due) -> jax.Array | int:
    """How many kinds run this episode: TRAIN and PRIOR, and EVAL when ``eval_due``
    (an unbatched bool, or None when the learner never evaluates)."""
    return 2 if eval_due is None else jnp.where(eval_due, 3, 2)


def run_kinds(rollout, carry, slots, n_kinds):
    """``carry, out = rollout(kind, carry)`` for kind = TRAIN, PRIOR[, EVAL] in ONE loop.

    ``slots`` holds one ``out`` per kind (NaN or zeros where a kind does not run); returns
    the final ``carry`` and the slots, each filled by its kind. ``n_kinds`` comes from
    :func:`kinds_to_run`: a loop bound shared by every run, so a skipped evaluation costs
    nothing.
    """
    def body(kind, state):
        carry, slots = state
        carry, out = rollout(kind, carry)
        return carry, [jax.tree.map(lambda new, old, k=k: jnp.where(kind == k, new, old),
                                    out, slot) for k, slot in enumerate(slots)]

    return jax.lax.fori_loop(0, n_kinds, body, (carry, list(slots)))


def batched_like(carry, ref):
    """``carry`` with every value unchanged, each made to depend on ``ref`` (a value that
    differs between runs, such as the start state ``x0 [S]``): for tracing time only.

    Under the sweep's ``vmap``, a scan whose initial carry holds constants (zero sums,
    ``alive = True``) that its step makes per-run is batched once per such discovery, each
    time re-tracing the whole step (three passes for DDPG's training episode, a quarter
    of a second each on the racecar). With every leaf batched from the start, one pass
    settles it. ``where(p, x, x)`` is ``x`` exactly (NaN included), and XLA folds it away.
    """
    same = jnp.all(ref == ref)
    return jax.tree.map(lambda x: jnp.where(same, x, x), carry)


def prior_rollout(env: PureEnv, prior: Prior, x0, low, high):
    """The prior alone for one episode from ``x0``: ``(return, episode stats)``.

    Shared by every learner: the paper's baseline is this return from the SAME start.
    """

    def step(carry, _):
        es, ret, stats, alive = carry
        action = jnp.clip(prior(es.obs), low, high)
        es_next = env.step(es, action)
        ret = ret + jnp.where(alive, es_next.reward, 0.0)
        stats = episode_stats.update(
            env, stats, env.step_stats(es.pipeline_state, action, es_next.pipeline_state), alive)
        return (es_next, ret, stats, alive & (es_next.done == 0)), None

    init = batched_like((env.reset_to(x0), jnp.zeros((), jnp.float32), episode_stats.init(env),
                         jnp.array(True)), x0)
    (_, ret, stats, _), _ = jax.lax.scan(step, init, None, length=env.episode_steps)
    return ret, stats
