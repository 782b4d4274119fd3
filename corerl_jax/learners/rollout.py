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
    """``{kind: rollout(kind)}`` for the kinds ``order[:last]``, in ONE loop.

    ``last`` may be traced: a kind not due (evaluation) sits at the end of ``order`` and
    costs nothing; it gets ``unset`` (NaN, shaped like an acc). Each kind's accumulators are
    one flat row, one in-place write rather than a select per leaf.
    """
    flat_unset, unravel = ravel_pytree(unset)
    kinds = jnp.asarray(order, jnp.int32)

    def body(i, rows):
        return rows.at[i].set(ravel_pytree(rollout(kinds[i]))[0])

    rows0 = jnp.tile(flat_unset, (len(order), 1))
    rows = jax.lax.fori_loop(0, len(order) if last is None else last, body, rows0)
    return {kind: unravel(rows[i]) for i, kind in enumerate(order)}


def by_kind(kind, which: int, if_which, otherwise):
    """``if_which`` where the kind is ``which``, else ``otherwise`` (static or a select)."""
    if isinstance(kind, int):
        return if_which if kind == which else otherwise
    return jnp.where(kind == which, if_which, otherwise)


def batched_like(carry, ref):
    """``carry`` unchanged, each leaf made to depend on ``ref`` (e.g. ``x0``), for tracing only.

    Under ``vmap`` a scan whose initial carry holds constants that become per-run is
    re-traced once per such discovery; batching every leaf from the start needs one pass.
    ``where(p, x, x)`` is ``x`` exactly, and XLA folds it away.
    """
    same = jnp.all(ref == ref)
    return jax.tree.map(lambda x: jnp.where(same, x, x), carry)


def prior_rollout(env: PureEnv, prior: Prior, x0, low, high):
    """The prior alone for one episode from ``x0``: ``(return, episode stats)``, the baseline."""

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
