"""The CORE-RL mixing rule and the paper's adaptive, TD-error-driven weight.

``u = u_rl / (1 + lam) + lam / (1 + lam) * u_prior`` (paper eq. 3): the prior acts as a
functional regulariser of weight ``lam`` on the RL policy. Both functions are pure and
elementwise, so they vmap over ``lam`` (a traced value, never a Python constant). The
``mixing:`` config section is :class:`Mixing`, validated by :meth:`Mixing.create` before
any program is built (a sweep's lambdas by :mod:`corerl_jax.config`); traced values
cannot be checked here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from corerl_jax import fields
from corerl_jax.variants import SET_BY_VARIANT  # noqa: F401  (a sweep sets these per variant)

LAM_SCHEDULES = ("per_step", "episode_mean")
# Keys a learner's section held before the shared mixing section: each now lives there.
MOVED_TO_MIXING = {name: f"mixing.{name}" for name in (
    "lam_max", "lam_c", "lam_warmup", "warmup_episodes", "lam_floor", "lam_floor_episodes",
    "lam_schedule")}


@struct.dataclass
class Mixing:
    """The ``mixing:`` config section, shared by every learner: how λ is chosen.

    Fixed ``lam``, or (``adaptive``) the rule ``lam_max (1 - exp(-lam_c |td|))`` scheduled
    by :func:`step_lambda` / :func:`next_episode_lambda`: ``lam_warmup`` for the first
    ``warmup_episodes``, and never below ``lam_floor`` before episode
    ``lam_floor_episodes``. Every field but ``lam_schedule`` is a traced leaf (``[G]``
    across a sweep, where ``lam`` and ``adaptive`` come from the variants); each
    learner's struct holds one as its ``mixing`` field. Build it with :meth:`create`.
    """

    lam: float = 0.0  # fixed weight (unused when adaptive)
    adaptive: bool = False  # adaptive lambda, else fixed
    lam_max: float = 15.0  # adaptive lambda: lam_max * (1 - exp(-lam_c |td|))
    lam_c: float = 0.3
    lam_warmup: float = 10.0  # constant lambda at episode starts and during the warm-up
    warmup_episodes: int = 50
    lam_floor: float = 0.0  # adaptive lambda >= lam_floor while episode < lam_floor_episodes
    lam_floor_episodes: int = 0
    # per_step (the paper) | episode_mean (the original car/TORCS scripts; DDPG only)
    lam_schedule: str = fields.static("per_step")

    @classmethod
    def create(cls, prefix: str = "mixing", **section) -> Mixing:
        """The section checked and typed; errors name ``{prefix}.FIELD``."""
        m = cls(**fields.build_kwargs(cls, section, prefix))
        flags = fields.flag_names(cls)
        for name in cls.traced_names():
            if name not in flags:
                fields.positive(getattr(m, name), f"{prefix}.{name}", allow_zero=True)
        fields.choice(m.lam_schedule, LAM_SCHEDULES, f"{prefix}.lam_schedule")
        return m

    @classmethod
    def traced_names(cls) -> tuple[str, ...]:
        """The traced fields (all but ``lam_schedule``)."""
        return fields.traced_names(cls)


def mix_weights(lam: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(1/(1+lam), lam/(1+lam))``, the weights of the RL action and of the prior."""
    w_rl = 1.0 / (1.0 + lam)
    return w_rl, 1.0 - w_rl


def mix(u_rl: jax.Array, u_prior: jax.Array, lam: jax.Array) -> jax.Array:
    """Mixed action ``u_rl/(1+lam) + lam/(1+lam)*u_prior``.

    Args:
      u_rl: RL action, shape ``[A]`` (or any shape broadcasting with ``u_prior``).
      u_prior: prior action, same shape as ``u_rl``.
      lam: regularisation weight >= 0, a scalar (``inf`` gives ``u_prior``).

    Returns:
      The mixed action, shape of ``u_rl``. It is not clipped: the env saturates it.
    """
    u_rl = jnp.asarray(u_rl)
    u_prior = jnp.asarray(u_prior)
    if u_rl.shape != u_prior.shape:
        raise ValueError(f"mix: u_rl shape {u_rl.shape} != u_prior shape {u_prior.shape}")
    lam = jnp.asarray(lam)
    if lam.ndim != 0:
        raise ValueError(f"mix: lam must be a scalar (vmap to mix over many), got {lam.shape}")
    w_rl, w_prior = mix_weights(lam)  # lam = inf gives exactly (0, 1)
    return w_rl * u_rl + w_prior * u_prior


def adaptive_lambda(td_error: jax.Array, lam_max: jax.Array, c: jax.Array) -> jax.Array:
    """Paper eq. 9: ``lam_max * (1 - exp(-c * |td_error|))``, in ``[0, lam_max)``.

    A large TD error means the critic predicts poorly here, so lean on the prior.
    """
    return lam_max * (1.0 - jnp.exp(-c * jnp.abs(td_error)))


def _floored(hp: Mixing, lam: jax.Array, episode) -> jax.Array:
    return jnp.where(episode < hp.lam_floor_episodes, jnp.maximum(lam, hp.lam_floor), lam)


def step_lambda(hp: Mixing, td_prev: jax.Array, t, episode, lam_episode,
                schedule: str | None = None) -> tuple[jax.Array, jax.Array]:
    """The λ one step mixes with, and the rule's value there: ``(lam_t, rule_t)``.

    THE schedule of every learner (``schedule``, default ``hp.lam_schedule``, is static):

    - ``per_step`` (the paper, and the original cartpole script): the rule on the previous
      step's TD error ``td_prev``, but ``lam_warmup`` at each episode's first step
      (``t == 0``, no previous step) and while ``episode < warmup_episodes``;
    - ``episode_mean`` (the original car-following and TORCS scripts): the whole episode
      mixes with ``lam_episode``, the mean of the rule over the previous episode
      (:func:`next_episode_lambda`).

    Both floor the rule at ``lam_floor`` before episode ``lam_floor_episodes`` (the
    warm-up constant is used as it is). Fixed
    variants mix with ``hp.lam``. ``rule_t`` (the rule's value, whatever is mixed with) is
    what an episode-mean schedule averages.
    """
    schedule = hp.lam_schedule if schedule is None else schedule
    rule = adaptive_lambda(td_prev, hp.lam_max, hp.lam_c)
    if schedule == "per_step":
        warm = (t == 0) | (episode < hp.warmup_episodes)
        lam_adaptive = jnp.where(warm, hp.lam_warmup, _floored(hp, rule, episode))
    elif schedule == "episode_mean":
        lam_adaptive = lam_episode
    else:
        raise ValueError(f"lam_schedule: expected one of {list(LAM_SCHEDULES)}, got {schedule!r}")
    return jnp.where(hp.adaptive, lam_adaptive, hp.lam), rule


def next_episode_lambda(hp: Mixing, rule_mean: jax.Array, episode) -> jax.Array:
    """``episode_mean`` schedule: the λ of ``episode`` from the rule's mean over the one
    before (``lam_warmup`` while ``episode < warmup_episodes``), the rule floored as above."""
    return jnp.where(episode < hp.warmup_episodes, hp.lam_warmup,
                     _floored(hp, rule_mean, episode))
