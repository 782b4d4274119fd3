"""The CORE-RL mixing rule, the λ schedule and the adaptive λ rules (:mod:`.rules`).

``u = u_rl / (1 + lam) + lam / (1 + lam) * u_prior`` (paper eq. 3): the prior acts as a
functional regulariser of weight ``lam`` on the RL policy. Both functions are pure and
elementwise, so they vmap over ``lam`` (a traced value, never a Python constant). The
``mixing:`` config section is :class:`Mixing`, validated by :meth:`Mixing.create` before
any program is built (a sweep's lambdas by :mod:`corerl_jax.config`); traced values
cannot be checked here.

An adaptive λ comes from a rule (:mod:`corerl_jax.mixing.rules`: ``paper``, ``scaled``,
``certified``, or a user's). A run carries ONE pytree for λ, :class:`LambdaState` (the
episode's λ and each rule's state), which :func:`step_lambda` and
:func:`next_episode_lambda` take and return, so a learner gets every rule without knowing
any. Which rules a sweep runs is :class:`RuleSet` in ``Mixing.rules``, set by the grid;
``None`` (the default) is the paper's rule alone, exactly as before rules were objects.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from corerl_jax import fields
from corerl_jax.mixing import rules as rules_lib
from corerl_jax.mixing.rules.paper import adaptive_lambda
from corerl_jax.variants import SET_BY_VARIANT

__all__ = ["LAM_SCHEDULES", "MOVED_TO_MIXING", "SET_BY_VARIANT", "LambdaState", "Mixing",
           "RuleSet", "adaptive_lambda", "episode_lambda", "freeze", "init_lambda_state",
           "mix", "mix_weights", "next_episode_lambda", "step_lambda", "thaw"]

LAM_SCHEDULES = ("per_step", "episode_mean")
# Keys a learner's section held before the shared mixing section: each now lives there.
MOVED_TO_MIXING = {name: f"mixing.{name}" for name in (
    "lam_max", "lam_c", "lam_warmup", "warmup_episodes", "lam_floor", "lam_floor_episodes",
    "lam_schedule")}


@struct.dataclass
class RuleSet:
    """The adaptive rules of one compiled program, in the grid's order.

    ``rules``: the rule objects (static); ``constants``: each rule's constants struct,
    leaves ``[G]`` across a sweep; ``index``: int32 ``[G]``, which rule a run's adaptive λ
    follows, present only with more than one rule (a fixed run's index is 0 and unused).
    """

    rules: tuple = fields.static(())
    constants: tuple = ()
    index: Any = None


@struct.dataclass
class LambdaState:
    """What a run carries for λ: ``lam_episode`` (``[]``, the episode's λ under
    ``lam_schedule: episode_mean``; None for a learner without that schedule) and one state
    per rule of ``Mixing.rules`` (``()`` for the paper's alone)."""

    lam_episode: Any
    rules: tuple = ()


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
    # the mixing.<rule>: sections as written (frozen, see freeze): rules' constants
    sections: tuple = fields.static(())
    rules: RuleSet | None = None  # the grid's rules (grid.hparams); None: the paper's alone

    @classmethod
    def create(cls, prefix: str = "mixing", **section) -> Mixing:
        """The section checked and typed; errors name ``{prefix}.FIELD``. A mapping under a
        rule's name (``scaled: {C: 1.0}``) is that rule's constants, checked where the rule
        is registered (a user's rule: when the sweep imports it)."""
        section = dict(section)
        frozen, rule_set = section.pop("sections", ()), section.pop("rules", None)
        if not isinstance(frozen, tuple) or not (rule_set is None
                                                 or isinstance(rule_set, RuleSet)):
            raise fields.ConfigError(f"{prefix}.sections/rules: not settings; write a rule's"
                                     f" constants as {prefix}.<rule>: {{...}}")
        sections = {**(thaw(frozen) if frozen else {}),
                    **{k: v for k, v in section.items() if isinstance(v, dict)}}
        section = {k: v for k, v in section.items() if k not in sections}
        for name in sections:
            if name in rules_lib.RULES:
                rules_lib.build_constants(name, sections)
        m = cls(**fields.build_kwargs(cls, section, prefix),
                sections=freeze(sections) if sections else (),
                rules=rule_set)
        flags = fields.flag_names(cls)
        for name in cls.traced_names():
            if name not in flags:
                fields.positive(getattr(m, name), f"{prefix}.{name}", allow_zero=True)
        fields.choice(m.lam_schedule, LAM_SCHEDULES, f"{prefix}.lam_schedule")
        return m

    @classmethod
    def traced_names(cls) -> tuple[str, ...]:
        """The traced scalar fields (all but ``lam_schedule``, ``sections`` and ``rules``)."""
        return tuple(n for n in fields.traced_names(cls) if n != "rules")

    def rule_sections(self) -> dict:
        """The ``mixing.<rule>:`` sections as mappings."""
        return thaw(self.sections) if self.sections else {}


def freeze(x):
    """A YAML value made hashable (a static field): mappings -> ``("{}", ((k, v), ...))``."""
    if isinstance(x, dict):
        return ("{}", tuple((str(k), freeze(v)) for k, v in sorted(x.items(), key=str)))
    if isinstance(x, list | tuple):
        return tuple(freeze(v) for v in x)
    return x


def thaw(x):
    """The inverse of :func:`freeze` (tuples come back as lists)."""
    if isinstance(x, tuple) and len(x) == 2 and x[0] == "{}":
        return {k: thaw(v) for k, v in x[1]}
    if isinstance(x, tuple):
        return [thaw(v) for v in x]
    return x


def learner_struct(cls, section: dict, prefix: str):
    """A learner's struct ``cls`` from its config section, its ``mixing`` entry (a
    :class:`Mixing` or its mapping) built as the shared section; errors name
    ``{prefix}.FIELD``, and a key that moved to ``mixing:`` says so."""
    section = dict(section)
    mixing = section.pop("mixing", None)
    return cls(**fields.build_kwargs(cls, section, prefix, skip=("mixing",),
                                     moved=MOVED_TO_MIXING),
               mixing=mixing if isinstance(mixing, Mixing) else Mixing.create(**mixing or {}))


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


def _floored(hp: Mixing, lam: jax.Array, episode) -> jax.Array:
    return jnp.where(episode < hp.lam_floor_episodes, jnp.maximum(lam, hp.lam_floor), lam)


def _rule_step(hp: Mixing, state: LambdaState, td_prev, t, valid):
    """``(rule value, new state, lower bound or None)`` of the grid's rules."""
    rs = hp.rules
    if rs is None:  # the paper's alone: today's program
        return adaptive_lambda(td_prev, hp.lam_max, hp.lam_c), state, None
    valid = jnp.asarray(valid) & (t > 0)
    outs = [r.update(s, td_prev, c, hp) for r, s, c in zip(rs.rules, state.rules, rs.constants,
                                                          strict=True)]
    new = tuple(jax.tree.map(lambda n, o: jnp.where(valid, n, o), out[1], s)
                for out, s in zip(outs, state.rules, strict=True))
    lowers = [jnp.asarray(r.lower(c) if getattr(r, "lower", None) else 0.0, jnp.float32)
              for r, c in zip(rs.rules, rs.constants, strict=True)]
    any_lower = any(getattr(r, "lower", None) for r in rs.rules)
    values = [out[0] for out in outs]
    if len(values) == 1:
        rule, lower = values[0], lowers[0]
    else:
        rule = jnp.select([rs.index == i for i in range(len(values))], values)
        lower = jnp.select([rs.index == i for i in range(len(values))], lowers)
    return rule, state.replace(rules=new), (lower if any_lower else None)


def step_lambda(hp: Mixing, state: LambdaState, td_prev: jax.Array, t, episode, valid=True,
                schedule: str | None = None) -> tuple[jax.Array, jax.Array, LambdaState]:
    """The λ one step mixes with, the rule's value there and the carried λ state:
    ``(lam_t, rule_t, state)``.

    THE schedule of every learner (``schedule``, default ``hp.lam_schedule``, is static):

    - ``per_step`` (the paper, and the original cartpole script): the rule on the previous
      step's TD error ``td_prev``, but ``lam_warmup`` at each episode's first step
      (``t == 0``, no previous step) and while ``episode < warmup_episodes``;
    - ``episode_mean`` (the original car-following and TORCS scripts): the whole episode
      mixes with ``state.lam_episode``, the mean of the rule over the previous episode
      (:func:`next_episode_lambda`).

    Both floor the rule at ``lam_floor`` before episode ``lam_floor_episodes`` (the
    warm-up constant is used as it is), and a rule with a ``lower`` bound (``certified``)
    is never mixed below it. Fixed variants mix with ``hp.lam``. ``rule_t`` (the rule's
    value, whatever is mixed with) is what an episode-mean schedule averages. The rules'
    states move only where ``valid & (t > 0)`` (``valid``: the episode still runs), so
    they see real TD errors only.
    """
    schedule = hp.lam_schedule if schedule is None else schedule
    rule, new_state, lower = _rule_step(hp, state, td_prev, t, valid)
    if schedule == "per_step":
        warm = (t == 0) | (episode < hp.warmup_episodes)
        lam_adaptive = jnp.where(warm, hp.lam_warmup, _floored(hp, rule, episode))
    elif schedule == "episode_mean":
        lam_adaptive = state.lam_episode
    else:
        raise ValueError(f"lam_schedule: expected one of {list(LAM_SCHEDULES)}, got {schedule!r}")
    if lower is not None:
        lam_adaptive = jnp.maximum(lam_adaptive, lower)
    return jnp.where(hp.adaptive, lam_adaptive, hp.lam), rule, new_state


def episode_lambda(hp: Mixing, rule_mean: jax.Array, episode) -> jax.Array:
    """``episode_mean`` schedule: the λ of ``episode`` from the rule's mean over the one
    before (``lam_warmup`` while ``episode < warmup_episodes``), the rule floored as above."""
    return jnp.where(episode < hp.warmup_episodes, hp.lam_warmup,
                     _floored(hp, rule_mean, episode))


def next_episode_lambda(hp: Mixing, state: LambdaState, rule_mean: jax.Array,
                        episode) -> LambdaState:
    """``state`` with the λ of ``episode`` (:func:`episode_lambda`) as its ``lam_episode``."""
    return state.replace(lam_episode=episode_lambda(hp, rule_mean, episode))


def init_lambda_state(hp: Mixing, episode_mean: bool = True) -> LambdaState:
    """A run's λ state before its first episode: episode 0's λ (None without
    ``episode_mean``: on-policy learners) and each rule's ``init``."""
    rs = hp.rules
    states = () if rs is None else tuple(r.init(c) for r, c in zip(rs.rules, rs.constants,
                                                                     strict=True))
    lam0 = episode_lambda(hp, jnp.zeros((), jnp.float32), 0) if episode_mean else None
    return LambdaState(lam0, states)
