"""Learner-neutral rollouts: the control prior alone, the paper's baseline of every learner."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from corerl_jax.learners import episode_stats
from envs_jax.base import PureEnv

Prior = Callable[[jax.Array], jax.Array]

# The kinds of episode a learner runs: learning, the prior alone from the same start (the
# paper's baseline), and the deterministic evaluation when one is due. PRIOR and EVAL share
# one rollout body, which traces its env step, networks and statistics once, so they are
# compiled once. TRAIN keeps a body of its own in every learner: a learning step behind a
# branch in every step, or the on-policy batch carried through the shared loop, runs
# slower (docs/performance.md). The kind is shared by every run of a sweep, so branches
# on it stay real branches under vmap.
TRAIN, PRIOR, EVAL = 0, 1, 2


def run_kinds(rollout, unset, order: tuple[int, ...], last=None):
    """``acc = rollout(kind)`` for the kinds ``order[:last]``, in ONE loop.

    ``last`` may be a traced (unbatched) int: a kind not due this time (evaluation) sits
    at the end of ``order`` and is left out of the loop's range, so it costs nothing.
    Returns ``{kind: acc}`` for every kind in ``order``, ``unset`` (a pytree like ``acc``,
    NaN) for a kind that did not run. Each kind's accumulators are recorded as one flat
    row (``ravel_pytree``), one in-place write, not a select per leaf and kind.
    """
    flat_unset, unravel = ravel_pytree(unset)
    kinds = jnp.asarray(order, jnp.int32)

    def body(i, rows):
        return rows.at[i].set(ravel_pytree(rollout(kinds[i]))[0])

    rows0 = jnp.tile(flat_unset, (len(order), 1))
    rows = jax.lax.fori_loop(0, len(order) if last is None else last, body, rows0)
    return {kind: unravel(rows[i]) for i, kind in enumerate(order)}


def by_kind(kind, which: int, if_which, otherwise):
    """``if_which`` where the episode kind is ``which``, else ``otherwise``: chosen in
    Python for a static (Python int) kind, a select for a traced one."""
    if isinstance(kind, int):
        return if_which if kind == which else otherwise
    return jnp.where(kind == which, if_which, otherwise)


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
