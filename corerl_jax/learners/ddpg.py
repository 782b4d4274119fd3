"""CORE-RL with DDPG (Lillicrap et al. 2015), as pure functions of (state, hparams).

Every value a sweep may vary is a traced leaf of :class:`DDPGConfig`, so fixed-λ, λ = 0
and adaptive variants run in ONE compiled program under ``vmap``. Per step:
``u_rl = mu(s) + OU noise``; ``lam_t`` fixed or :func:`corerl_jax.mixing.step_lambda` of
the previous TD error from the TARGET networks; the env executes
``clip(mix(u_rl, u_prior(s), lam_t))``; the critic trains on ``u_rl`` (the prior is part
of the env) unless ``train_on: executed``; one gradient step per env step, soft target
updates. The loop is :mod:`.offpolicy`'s; docs/learners.md lists the options and the
original's choices.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import struct

from corerl_jax import fields
from corerl_jax.learners import replay
from corerl_jax.learners.networks import Actor, Critic
from corerl_jax.learners.noise import ou_step
from corerl_jax.learners.offpolicy import (
    TIME_LIMITS,
    TRAIN_ON,
    TRAIN_STARTS,
    OffPolicy,
    Prior,
    StepActions,
    where_tree,
)
from corerl_jax.mixing import (
    LambdaState,
    Mixing,
    init_lambda_state,
    learner_struct,
    next_episode_lambda,
)
from envs_jax.base import PureEnv

__all__ = ["DDPG", "NOISE_RESETS", "TIME_LIMITS", "TRAIN_ON", "TRAIN_STARTS", "DDPGConfig",
           "DDPGState", "StepActions"]

NOISE_RESETS = ("episode", "never")


@struct.dataclass
class DDPGConfig:
    """DDPG's settings: the ``ddpg:`` config section, its static sizes and its traced
    hyperparameters in one struct (as rejax's algorithms).

    Static fields (``pytree_node=False``) fix the compiled program; every other field is
    a pytree leaf (a scalar, ``[G]`` across a sweep, vmappable), and so is the shared
    :class:`~corerl_jax.mixing.Mixing` in ``mixing``. Build it with :meth:`create`;
    docs/learners.md explains the fields.
    """

    # Static sizes and choices (part of the compiled program).
    hidden: tuple = fields.static((400, 300))
    buffer_size: int = fields.static(1_000_000)
    batch_size: int = fields.static(64)
    # u_rl (reference: the prior is part of the env) | executed
    train_on: str = fields.static("u_rl")
    # How the loop runs (docs/learners.md, "Options of the DDPG loop"): the defaults are
    # this project's choices, the original's are in configs/*_reference_cpu.yaml.
    time_limit: str = fields.static("bootstrap")  # bootstrap | terminal (original: y = r)
    noise_reset: str = fields.static("episode")  # episode | never (the original's OU)
    train_start: str = fields.static("batch")  # batch (buffer >= batch) | more_than_batch
    random_steps: int = fields.static(0)  # first env steps acting uniformly (0: none)
    # Traced hyperparameters (may vary inside one compiled sweep).
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    gamma: float = 0.99
    tau: float = 0.001
    noise_sigma: float = 0.3  # OU noise, in action units (newtons for the cartpole)
    noise_theta: float = 0.15
    noise_dt: float = 0.01
    mixing: Mixing = dataclasses.field(default_factory=Mixing)

    @classmethod
    def create(cls, prefix: str = "ddpg", **section) -> DDPGConfig:
        """The section checked and typed (errors name ``{prefix}.FIELD``); ``mixing`` may
        be a :class:`~corerl_jax.mixing.Mixing` or its mapping."""
        c = learner_struct(cls, section, prefix)
        fields.layer_sizes(c.hidden, f"{prefix}.hidden")
        for name in ("buffer_size", "batch_size", "actor_lr", "critic_lr", "tau", "noise_dt"):
            fields.positive(getattr(c, name), f"{prefix}.{name}")
        for name in ("noise_sigma", "noise_theta", "random_steps"):
            fields.positive(getattr(c, name), f"{prefix}.{name}", allow_zero=True)
        for name, choices in (("train_on", TRAIN_ON), ("time_limit", TIME_LIMITS),
                              ("noise_reset", NOISE_RESETS), ("train_start", TRAIN_STARTS)):
            fields.choice(getattr(c, name), choices, f"{prefix}.{name}")
        fields.in_unit(c.gamma, f"{prefix}.gamma")
        fields.in_unit(c.tau, f"{prefix}.tau", open_low=True)
        if c.batch_size > c.buffer_size:
            raise fields.ConfigError(f"{prefix}.batch_size ({c.batch_size}) must not exceed"
                                     f" {prefix}.buffer_size ({c.buffer_size})")
        return c


@struct.dataclass
class DDPGState:
    """One DDPG run's training state (a pytree; ``[G, ...]`` leaves across a sweep).

    Actor, critic and their target copies, their Adam states, the replay buffer, the run's
    PRNG key and ``env_steps`` (int32 ``[]``, live training steps taken).
    """

    actor: dict
    critic: dict
    target_actor: dict
    target_critic: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    buffer: replay.ReplayBuffer
    key: jax.Array
    env_steps: jax.Array  # int32, environment steps taken in training
    ou: jax.Array  # [A], the OU noise state (carried across episodes with noise_reset never)
    lam: LambdaState  # the run's λ state: the episode's λ, the rules' states


class DDPG(OffPolicy):
    """DDPG for one env with static sizes; its methods are pure and vmappable."""

    def __init__(self, env: PureEnv, config: DDPGConfig, *, eval_every: int = 10,
                 n_probe_states: int = 16):
        """``config`` (:meth:`DDPGConfig.create`) gives the static sizes; the methods take
        the same struct as ``hp``, its traced leaves batched (``[G]``) under a sweep's vmap.
        ``eval_every`` (0: never) and ``n_probe_states`` are how the sweep runs it."""
        self.actor = Actor(hidden=tuple(config.hidden), action_size=env.action_size)
        self.critic = Critic(hidden=tuple(config.hidden))
        super().__init__(env, config, eval_every=eval_every, n_probe_states=n_probe_states)

    # --- set-up --------------------------------------------------------------------
    def init(self, key: jax.Array, hp: DDPGConfig) -> DDPGState:
        """Fresh networks, optimiser states and an empty buffer for one run."""
        k_actor, k_critic, k_run = jax.random.split(key, 3)
        obs = jnp.zeros(self.env.observation_size, jnp.float32)
        act = jnp.zeros(self.env.action_size, jnp.float32)
        actor = self.actor.init(k_actor, obs, self.low, self.high)
        critic = self.critic.init(k_critic, obs, act)
        return DDPGState(
            actor=actor,
            critic=critic,
            target_actor=actor,
            target_critic=critic,
            actor_opt=optax.adam(hp.actor_lr).init(actor),
            critic_opt=optax.adam(hp.critic_lr).init(critic),
            buffer=self.empty_buffer(),
            key=k_run,
            env_steps=jnp.zeros((), jnp.int32),
            ou=jnp.zeros(self.env.action_size, jnp.float32),
            lam=init_lambda_state(hp.mixing),
        )

    # --- pieces ----------------------------------------------------------------------
    def policy(self, actor_params, obs):
        """Deterministic actor ``mu(s)`` in the action bounds; ``[O] -> [A]``."""
        return self.actor.apply(actor_params, obs, self.low, self.high)

    def target_value(self, ts: DDPGState, obs):
        """``Q'(s, mu'(s))`` with the target networks; ``[..., O] -> [...]``."""
        return self.critic.apply(ts.target_critic, obs, self.policy(ts.target_actor, obs))

    def critic_loss(self, critic_params, ts: DDPGState, batch: replay.Transition, hp: DDPGConfig,
                    prior: Prior | None = None):
        """Mean squared TD error of the critic on a batch ``[B]``: ``(loss [], Q [B])``.

        Target ``y = r + gamma (1 - terminated) Q'(s', a')`` from the target networks (no
        gradient through it). ``train_on == "u_rl"``: Q is taken at ``u_rl`` and
        ``a' = mu'(s')``. ``"executed"``: Q is taken at the executed action and ``a'`` is
        the action that would be executed at ``s'``, ``clip(mix(mu'(s'), prior(s'), lam))``
        with the transition's stored ``lam``, so the critic is trained on the same kind of
        action it is evaluated at (``prior`` is then required).
        """
        if self.config.train_on == "executed" and prior is None:
            raise ValueError("critic_loss: train_on 'executed' needs the prior")
        a_next = self.policy(ts.target_actor, batch.next_obs)
        if self.config.train_on == "executed":
            a_next = self.executed_action(a_next, jax.vmap(prior)(batch.next_obs), batch.lam)
        q_next = self.critic.apply(ts.target_critic, batch.next_obs, a_next)
        y = batch.reward + hp.gamma * (1.0 - batch.terminated) * q_next
        a_train = batch.u_rl if self.config.train_on == "u_rl" else batch.action
        q = self.critic.apply(critic_params, batch.obs, a_train)
        return jnp.mean((q - jax.lax.stop_gradient(y)) ** 2), q

    def actor_loss(self, actor_params, critic_params, batch: replay.Transition):
        """The actor's loss ``-mean Q(s, a(s))`` on a batch ``[B]`` (scalar): ``a = mu(s)``,
        or with ``train_on == "executed"`` the executed ``clip(mix(mu(s), u_prior, lam))``
        (stored prior action and lambda; the gradient flows through ``mu``)."""
        action = self.policy(actor_params, batch.obs)
        if self.config.train_on == "executed":
            action = self.executed_action(action, batch.u_prior, batch.lam)
        return -jnp.mean(self.critic.apply(critic_params, batch.obs, action))

    def learn(self, ts: DDPGState, hp: DDPGConfig, key, do_update, prior: Prior | None = None):
        """One DDPG gradient step on a sampled batch, applied only where ``do_update``."""
        batch = replay.sample(ts.buffer, key, self.config.batch_size)
        (c_loss, q), c_grad = jax.value_and_grad(self.critic_loss, has_aux=True)(
            ts.critic, ts, batch, hp, prior
        )
        c_tx, a_tx = optax.adam(hp.critic_lr), optax.adam(hp.actor_lr)
        c_upd, critic_opt = c_tx.update(c_grad, ts.critic_opt, ts.critic)
        critic = optax.apply_updates(ts.critic, c_upd)
        a_grad = jax.grad(self.actor_loss)(ts.actor, critic, batch)
        a_upd, actor_opt = a_tx.update(a_grad, ts.actor_opt, ts.actor)
        actor = optax.apply_updates(ts.actor, a_upd)
        soft = lambda new, old: optax.incremental_update(new, old, hp.tau)  # noqa: E731
        new = (actor, critic, soft(actor, ts.target_actor), soft(critic, ts.target_critic),
               actor_opt, critic_opt)
        old = (ts.actor, ts.critic, ts.target_actor, ts.target_critic, ts.actor_opt, ts.critic_opt)
        actor, critic, t_actor, t_critic, actor_opt, critic_opt = where_tree(do_update, new, old)
        ts = ts.replace(actor=actor, critic=critic, target_actor=t_actor, target_critic=t_critic,
                        actor_opt=actor_opt, critic_opt=critic_opt)
        return ts, c_loss, jnp.mean(q)

    # --- one training step: the scan below and host loops (corerl_jax.torcs) share it --
    def episode_noise(self, ts: DDPGState):
        """The OU state a training episode starts from: zero, or with ``noise_reset:
        never`` the one carried on (the original creates its OU process once)."""
        return ts.ou if self.config.noise_reset == "never" else jnp.zeros_like(ts.ou)

    def idle_noise(self, ts: DDPGState):
        """The OU state of a PRIOR or EVAL rollout: zero (it explores nothing)."""
        return jnp.zeros_like(ts.ou)

    def explore_action(self, ts, hp, obs, ou, k_noise, explore: bool):
        """``(u_rl, ou)``: ``mu(s)`` plus the OU state stepped once (``explore``, static),
        or ``mu(s)`` and ``ou`` unchanged."""
        mu = self.policy(ts.actor, obs)
        if explore:
            ou = ou_step(ou, k_noise, hp.noise_sigma, hp.noise_theta, hp.noise_dt)
        u_rl = mu + ou if explore else mu
        return u_rl, ou

    def end_episode(self, ts, hp, ou, rule_mean, episode):
        """After training ``episode``: the OU state kept (``noise_reset: never``) and the
        next episode's λ (``lam_schedule: episode_mean``) from the rule's mean over it."""
        return ts.replace(ou=ou if self.config.noise_reset == "never" else ts.ou,
                          lam=next_episode_lambda(hp.mixing, ts.lam, rule_mean, episode + 1))
