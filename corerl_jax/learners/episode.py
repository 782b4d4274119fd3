"""What every learner records about an episode: one accumulator, one set of metric names.

DDPG and the on-policy learners step episodes differently but report the same metrics;
each step calls :func:`update` on scalars (vmap it for parallel envs) and
:func:`finalize` turns the sums into the metrics written to ``results.csv``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from corerl_jax.learners import episode_stats
from corerl_jax.mixing import mix
from corerl_jax.runtime import program_cache

# Per-episode metrics every learner reports first, in this order ...
HEAD_METRICS = ("episode_return", "prior_return", "improvement", "lam_mean", "td_abs_mean",
                "lam_sat_frac", "eval_return")
# ... and last (see :func:`tail_metric_names` for the env-dependent ones).
LAM_SATURATED = 0.9  # a step counts in lam_sat_frac when lam >= 0.9 lam_max
# With a certified rule in the grid (``region``, :class:`corerl_jax.learners.region.Region`):
# the shares of steps whose state lay inside lambda_floor's certified set and the safe set,
# and inside the certified set among the steps from the first one inside it (the set is
# invariant, not attractive: an episode may start outside it).
REGION_METRICS = ("cert_set_frac", "safe_set_frac", "cert_kept_frac")
_REGION_ACC = ("in_cert", "in_safe", "entered", "n_after", "in_after")


def deviation_names(env) -> tuple[str, ...]:
    """The env's deviation metrics (``abs_theta``, ...), whose episode maxima are reported."""
    return tuple(env.deviation_metrics(jnp.zeros(env.physical_state_size)))


def tail_metric_names(env) -> tuple[str, ...]:
    """The metrics every learner reports after its own (action gap, saturation, deviations, ...)."""
    return ("mean_abs_u_diff", "saturation_frac", "diverged",
            *(f"max_{m}" for m in deviation_names(env)), *episode_stats.names(env),
            *(f"prior_{m}" for m in episode_stats.names(env)), "probe_u_mix")


def metric_names(region) -> tuple[str, ...]:
    """:data:`REGION_METRICS` when the learner has a ``region``, else none (static)."""
    return REGION_METRICS if region is not None else ()


def init(env, x0, region=None) -> dict:
    """The accumulator of one episode starting from the physical state ``x0``."""
    zero = jnp.zeros((), jnp.float32)
    acc = {"ret": zero, "lam": zero, "udiff": zero, "sat": zero, "n": zero, "td_abs": zero,
           "n_td": zero, "lam_sat": zero, "dev": env.deviation_metrics(x0),
           "stats": episode_stats.init(env)}
    if region is not None:
        acc.update(dict.fromkeys(_REGION_ACC, zero))
    return acc


def update(acc: dict, env, *, alive, t, reward, lam, td, lam_max, adaptive, u_rl, u_prior, low,
           high, state, action, next_state, region=None) -> dict:
    """``acc`` after one step, every argument a single run's.

    ``alive`` masks steps after the end; ``td`` at ``t == 0`` has no previous step and is
    skipped; ``adaptive`` (bool) says whether ``lam`` comes from the rule. With a
    ``region``, the step's ``state`` (where its action was taken) is tested for both sets.
    """
    m = alive.astype(jnp.float32)
    m_td = m * (t > 0)
    raw = mix(u_rl, u_prior, lam)
    if region is not None:
        from corerl_jax.learners.region import inside

        in_cert, in_safe = inside(region, state)
        entered = jnp.maximum(acc["entered"], m * in_cert)
        acc = {**acc, "in_cert": acc["in_cert"] + m * in_cert,
               "in_safe": acc["in_safe"] + m * in_safe, "entered": entered,
               "n_after": acc["n_after"] + m * entered,
               "in_after": acc["in_after"] + m * entered * in_cert}
    out = {} if region is None else {k: acc[k] for k in _REGION_ACC}
    return {**out,
        "ret": acc["ret"] + jnp.where(alive, reward, 0.0),  # a dead step adds nothing, NaN too
        "lam": acc["lam"] + m * lam,
        "udiff": acc["udiff"] + m * jnp.mean(jnp.abs(u_rl - u_prior)),
        "sat": acc["sat"] + m * jnp.mean((raw < low) | (raw > high)),
        "n": acc["n"] + m,
        "td_abs": acc["td_abs"] + m_td * jnp.abs(td),
        "n_td": acc["n_td"] + m_td,
        # a fixed lambda does not saturate (it ignores lam_max): NaN, not a share
        "lam_sat": jnp.where(adaptive, acc["lam_sat"] + m * (lam >= LAM_SATURATED * lam_max),
                             jnp.nan),
        "dev": jax.tree.map(lambda a, d: jnp.where(alive, jnp.maximum(a, d), a), acc["dev"],
                            env.deviation_metrics(next_state)),
        "stats": episode_stats.update(env, acc["stats"], env.step_stats(state, action,
                                                                        next_state), alive),
    }


def diverged(params, episode_return) -> jax.Array:
    """True once any parameter or the return is non-finite (bool ``[]``), in one joined check."""
    flat = jnp.concatenate([jnp.ravel(x).astype(jnp.float32) for x in jax.tree.leaves(params)])
    finite = jnp.all(jnp.isfinite(flat))
    return ~(finite & jnp.all(jnp.isfinite(episode_return)))


PROBE_SEED = 2019  # the probe states are the same for every run, learner and sweep
_PROBES: dict[tuple[str, int], tuple[jax.Array, jax.Array]] = {}  # by env content


def probe_points(env, n: int) -> tuple[jax.Array, jax.Array]:
    """The fixed probe states ``[n, state]`` and observations ``[n, obs]`` (Theorem 1's spread).

    Drawn by one jitted program, since op by op under vmap some envs compile many tiny
    programs; kept per env fingerprint for the process, so an equal env draws them once.
    """
    try:
        key = (program_cache.fingerprint(env).hexdigest(), n)
    except program_cache.UncacheableError:
        key = None
    if key not in _PROBES:
        def draw_probe_points(rng, data):  # the env's data as inputs, not constants
            e = env.with_data(data) if data else env
            states = jax.vmap(e.sample_initial_state)(jax.random.split(rng, n))
            return states, jax.vmap(e.observe)(states)

        points = jax.jit(draw_probe_points)(jax.random.PRNGKey(PROBE_SEED), env.data())
        if key is None:
            return points
        _PROBES[key] = points
    return _PROBES[key]


def probe_actions(u_rl, prior, probe_obs, lam, low, high) -> jax.Array:
    """The deterministic mixed action at the probe states, ``u_rl [P, A] -> [P, A]``."""
    u = jax.vmap(mix, in_axes=(0, 0, None))(u_rl, jax.vmap(prior)(probe_obs), lam)
    return jnp.clip(u, low[None], high[None]).astype(jnp.float32)


def finalize(acc: dict, *, prior_return, prior_stats, eval_return, is_diverged,
             probe_u_mix) -> dict:
    """The shared per-episode metrics from ``acc`` and the episode's other results."""
    n = jnp.maximum(acc["n"], 1.0)
    region = {} if "in_cert" not in acc else {
        "cert_set_frac": acc["in_cert"] / n, "safe_set_frac": acc["in_safe"] / n,
        # NaN for an episode that never entered the set
        "cert_kept_frac": jnp.where(acc["n_after"] > 0,
                                    acc["in_after"] / jnp.maximum(acc["n_after"], 1.0), jnp.nan)}
    return {
        "episode_return": acc["ret"],
        "prior_return": prior_return,
        "improvement": acc["ret"] - prior_return,
        "lam_mean": acc["lam"] / n,
        # what adaptive lambda saw: mean |TD error| (steps 1..T-1), share of steps mixed at
        # >= 0.9 lam_max (saturated; NaN for a fixed lambda)
        "td_abs_mean": acc["td_abs"] / jnp.maximum(acc["n_td"], 1.0),
        "lam_sat_frac": acc["lam_sat"] / n,
        "eval_return": eval_return,
        "mean_abs_u_diff": acc["udiff"] / n,
        "saturation_frac": acc["sat"] / n,
        # 1.0 once the networks or the return are non-finite (the run is then excluded from
        # summaries and figures; vmapped runs share nothing, the others go on)
        "diverged": is_diverged.astype(jnp.float32),
        **{f"max_{k}": v for k, v in acc["dev"].items()},
        **episode_stats.finalize(acc["stats"]),
        **{f"prior_{k}": v for k, v in episode_stats.finalize(prior_stats).items()},
        "probe_u_mix": probe_u_mix,
        **region,
    }


class EpisodeMetrics:
    """What the sweep asks of every learner's per-episode metrics (``metric_names``,
    ``metric_shape``); the learner sets ``env``, ``n_probe_states`` and ``metric_names``."""

    region = None  # a certified rule's sets (:meth:`with_region`): static, off by default

    def with_region(self, region) -> None:
        """Record, per episode, the shares of steps inside ``region``'s certified and safe
        sets (:data:`REGION_METRICS`, compiled in only here)."""
        self.region = region
        self.metric_names = (*self.metric_names, *metric_names(region))

    def metric_shape(self, name: str) -> tuple[int, ...]:
        """Per-episode shape of a metric: ``()`` except ``probe_u_mix [P, A]``."""
        if name == "probe_u_mix":
            return (self.n_probe_states, self.env.action_size)
        return ()
