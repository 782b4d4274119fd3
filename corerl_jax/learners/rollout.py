"""Learner-neutral rollouts: the control prior alone, the paper's baseline of every learner."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from corerl_jax import episode_stats
from envs_jax.base import PureEnv

Prior = Callable[[jax.Array], jax.Array]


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


def scan_prefix(f, carry, xs, n, row_shapes: dict):
    """``lax.scan(f, carry, xs)`` over the first ``n`` rows of ``xs`` only; NaN rows after.

    ``n`` is a traced count shared by every run of a sweep (not vmapped), so the loop stays
    one loop under vmap. ``f(carry, x) -> (carry, {name: row})``; ``row_shapes`` gives
    each row's shape (float32). The same as a scan whose step is
    ``cond(i < n, f, skip)``, but that cond is batched twice by vmap (once to learn which
    outputs are per-run, once to batch them), re-tracing the whole episode: about 0.25 s
    of the racecar's cold start. The while loop's carry is per-run from the start
    (:func:`batched_like`), so its body is traced once.
    """
    length = jax.tree.leaves(xs)[0].shape[0]
    ys0 = {k: jnp.full((length, *shape), jnp.nan, jnp.float32) for k, shape in row_shapes.items()}
    ys0 = batched_like(ys0, jax.tree.leaves(carry)[0])

    def body(loop):
        i, carry, ys = loop
        carry, y = f(carry, jax.tree.map(lambda x: x[i], xs))
        ys = {k: jax.lax.dynamic_update_index_in_dim(ys[k], y[k].astype(jnp.float32), i, 0)
              for k in ys}
        return i + 1, carry, ys

    end = jnp.minimum(jnp.asarray(n, jnp.int32), length)
    _, carry, ys = jax.lax.while_loop(lambda loop: loop[0] < end, body,
                                      (jnp.zeros((), jnp.int32), carry, ys0))
    return carry, ys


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
