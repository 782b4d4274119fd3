"""Episode reductions of an env's per-step statistics (``PureEnv.step_stats``).

An env declares ``step_stat_reductions = {"collisions": "sum", "min_front_headway": "min"}``
and returns those scalars each step; the learners fold them over the live steps of an
episode with these three pure functions, for the mixed policy and for the prior alone.
"""

from __future__ import annotations

import jax.numpy as jnp

_INIT = {"sum": 0.0, "min": jnp.inf, "max": -jnp.inf}
REDUCTIONS = tuple(_INIT)


def names(env) -> tuple[str, ...]:
    """The statistic names of ``env``, in declaration order (checked)."""
    for name, how in env.step_stat_reductions.items():
        if how not in _INIT:
            raise ValueError(
                f"{env.name}: step_stat_reductions[{name!r}]: expected one of"
                f" {list(REDUCTIONS)}, got {how!r}"
            )
    return tuple(env.step_stat_reductions)


def init(env) -> dict:
    """Neutral accumulators (0 for sums, +inf for minima, -inf for maxima)."""
    return {n: jnp.asarray(_INIT[env.step_stat_reductions[n]], jnp.float32) for n in names(env)}


def update(env, acc: dict, stats: dict, live) -> dict:
    """Fold one step's ``stats`` into ``acc`` where ``live`` (a scalar bool)."""
    out = {}
    for n in names(env):
        how, v = env.step_stat_reductions[n], jnp.asarray(stats[n], jnp.float32)
        new = {"sum": acc[n] + v, "min": jnp.minimum(acc[n], v),
               "max": jnp.maximum(acc[n], v)}[how]
        out[n] = jnp.where(live, new, acc[n])
    return out


def finalize(acc: dict) -> dict:
    """Accumulators as episode metrics: an untouched min/max (no live step) is NaN."""
    return {n: jnp.where(jnp.isfinite(v), v, jnp.nan) for n, v in acc.items()}
