"""Diverged runs: which ones, from which episode, and which part went non-finite first.

After the sweep the host compares the first diverged episode's prior and learner returns
and checks the prior and one env step at the probe states: that blames the prior, the env
or the networks (:func:`cause`). Nothing compiled changes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def _finite(tree) -> bool:
    return all(bool(np.all(np.isfinite(np.asarray(x)))) for x in jax.tree.leaves(tree))


def probe_check(env, prior, states) -> dict[str, bool]:
    """``prior``, ``step_with_prior``, ``step_at_bounds``: finite at ``states [P, n]``?"""
    states = jnp.asarray(states, jnp.float32)
    low, high = jnp.asarray(env.action_low), jnp.asarray(env.action_high)

    def one(x):
        u = prior(env.observe(x))
        def step(a):
            x_next = env.next_state(x, a)
            return x_next, env.reward(x, a, x_next), env.observe(x_next)
        bounds = [low, jnp.clip(jnp.zeros_like(low), low, high), high]
        return u, step(jnp.clip(u, low, high)), [step(a) for a in bounds]

    u, with_prior, at_bounds = jax.jit(jax.vmap(one))(states)
    return {"prior": _finite(u), "step_with_prior": _finite(with_prior),
            "step_at_bounds": _finite(at_bounds)}


def cause(prior_return: float, episode_return: float, check: dict[str, bool]) -> str:
    """What went non-finite first in a run's first diverged episode."""
    env_bad = not (check["step_with_prior"] and check["step_at_bounds"])
    if not np.isfinite(prior_return):
        if not check["prior"]:
            return ("the prior: its action is non-finite at finite probe states (prior_return"
                    " is NaN too)")
        if env_bad:
            return ("the env's step: next_state or reward is non-finite for finite states and"
                    " actions (prior_return is NaN too)")
        return ("the env's step or the prior along the prior's own episode (prior_return is"
                " NaN too; both are finite at the probe states)")
    if not np.isfinite(episode_return):
        if env_bad:
            return ("the env's step under the learner's actions: next_state or reward is"
                    " non-finite for some finite states and in-bounds actions (prior_return"
                    " stays finite)")
        return ("the learner's episode: the networks or the env's step under their actions"
                " (prior_return stays finite)")
    return "the networks: their parameters went non-finite (the returns are finite)"


def report(metrics: dict, labels: list[str], check: dict[str, bool] | None) -> list[str]:
    """Warning lines for the diverged runs of ``metrics [C, S, E]``, grouped by cause."""
    flags = metrics["diverged"][..., -1] > 0  # [C, S]
    if not np.any(flags):
        return []
    by_cause: dict[str, list[str]] = {}
    for c, s in zip(*np.nonzero(flags), strict=True):
        first = int(np.argmax(metrics["diverged"][c, s] > 0))
        why = cause(float(metrics["prior_return"][c, s, first]),
                    float(metrics["episode_return"][c, s, first]),
                    check or {"prior": True, "step_with_prior": True, "step_at_bounds": True})
        by_cause.setdefault(why, []).append(f"{labels[c]} seed {s} (episode {first})")
    n, total = int(flags.sum()), flags.size
    head = ("every run diverged" if n == total else f"{n} of {total} runs diverged")
    lines = [f"warning: {head}; diverged runs are left out of the summaries and figures"]
    for why, runs in by_cause.items():
        shown = ", ".join(runs[:4]) + (f" and {len(runs) - 4} more" if len(runs) > 4 else "")
        lines.append(f"warning: non-finite first: {why}: {shown}")
    return lines


def all_diverged(metrics: dict) -> bool:
    """True when every run of ``metrics`` (``[C, S, E]``) diverged (nothing to summarize)."""
    return bool(np.all(metrics["diverged"][..., -1] > 0))
