"""CORE-RL with TD3 (Fujimoto et al. 2018), as pure functions of (state, hparams).

The off-policy loop is :class:`corerl_jax.learners.offpolicy.OffPolicy`'s (the one DDPG
runs: acting, mixing with the prior through the one λ schedule, the buffer, the episode
scan, the metrics); TD3 changes what DDPG learns:

* twin critics (:class:`corerl_jax.learners.twin.TwinCritic`), the target the ``min``
  over the twin TARGET critics at a smoothed target action
  ``a' = clip(mu'(s') + clip(policy_noise * half * eps, ±noise_clip * half))``, ``half``
  the action half-range ``(high - low)/2`` and ``eps ~ N(0, I)``;
* the actor (trained on the first critic) and the target networks updated every
  ``policy_delay`` critic updates only (or every ``policy_delay`` env steps of the loop,
  ``delay_clock: steps``: :meth:`TD3.delay_due`), a ``lax.cond``;
* exploration ``u_rl = clip(mu(s) + exploration_noise * half * eps)``, Gaussian, fresh
  each step (no OU state).

Noise scales are fractions of the half-range, as the TD3 paper's (its actions are in
``[-1, 1]``). ``train_on`` means what it means for DDPG: with ``executed`` the critic,
its smoothed target (mixed with the prior at ``s'`` and the stored λ) and the actor all
see the executed action. The adaptive λ's TD error is from ``min_i Q'_i(s, mu'(s))``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import struct

from corerl_jax import fields
from corerl_jax.learners import replay
from corerl_jax.learners.networks import Actor
from corerl_jax.learners.offpolicy import OffPolicy, Prior, check_section, where_tree
from corerl_jax.learners.twin import TwinCritic, first_critic, min_q, twin_mse
from corerl_jax.mixing import (
    LambdaState,
    Mixing,
    init_lambda_state,
    learner_struct,
)
from envs_jax.base import PureEnv

DELAY_CLOCKS = ("updates", "steps")


@struct.dataclass
class TD3Config:
    """TD3's settings: the ``td3:`` config section, its static sizes and its traced
    hyperparameters in one struct (as :class:`~corerl_jax.learners.ddpg.DDPGConfig`).

    ``policy_delay`` is traced, so it can be a grid axis under ``delay_clock: updates``
    (each run's own counter, which under the sweep's vmap makes the delayed step a
    select, computed at every update, whatever the delay); ``delay_clock: steps`` takes
    the config's one delay for the whole grid and skips the step for real
    (:meth:`TD3.delay_due`). Build it with :meth:`create`; docs/learners.md explains the
    fields.
    """

    # Static sizes and choices (part of the compiled program).
    hidden: tuple = fields.static((400, 300))
    buffer_size: int = fields.static(1_000_000)
    batch_size: int = fields.static(256)
    train_on: str = fields.static("u_rl")  # u_rl | executed (as DDPG's)
    time_limit: str = fields.static("bootstrap")  # bootstrap | terminal
    train_start: str = fields.static("batch")  # batch | more_than_batch
    # The critics' layer the action enters at: 2 (DDPG's critic) | 1 (the input, as the
    # TD3 and SAC papers, rejax and SB3): docs/learners.md, "Twin critics".
    critic_action_layer: int = fields.static(2)
    # The actor's and critics' output layers: small (uniform ±3e-3, DDPG's) | default
    # (flax's, rejax's): docs/learners.md, "Twin critics".
    last_layer_init: str = fields.static("small")
    # Env steps at the start of a run whose learner action is uniform in the bounds
    # (0: none; the TD3 paper's start steps): docs/learners.md, "The random phase".
    random_steps: int = fields.static(0)
    # What counts the policy delay: updates (the run's own critic updates) | steps (the
    # loop's env steps, one clock for a whole grid, so the delayed step is skipped for
    # every run at once): docs/learners.md, "TD3".
    delay_clock: str = fields.static("updates")
    # Traced hyperparameters (the TD3 paper's, CleanRL's defaults).
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    exploration_noise: float = 0.1  # std of the Gaussian exploration, x half-range
    policy_noise: float = 0.2  # std of the target smoothing noise, x half-range
    noise_clip: float = 0.5  # the smoothing noise clipped to ±noise_clip x half-range
    policy_delay: int = 2  # actor and targets updated every policy_delay critic updates
    mixing: Mixing = dataclasses.field(default_factory=Mixing)

    @classmethod
    def create(cls, prefix: str = "td3", **section) -> TD3Config:
        """The section checked and typed (errors name ``{prefix}.FIELD``); ``mixing`` may
        be a :class:`~corerl_jax.mixing.Mixing` or its mapping."""
        c = learner_struct(cls, section, prefix)
        check_section(c, prefix, positive=("actor_lr", "critic_lr", "policy_delay"),
                      non_negative=("exploration_noise", "policy_noise", "noise_clip"))
        fields.choice(c.delay_clock, DELAY_CLOCKS, f"{prefix}.delay_clock")
        return c


@struct.dataclass
class TD3State:
    """One TD3 run's training state (a pytree; ``[G, ...]`` leaves across a sweep).

    Actor, twin critic (parameters ``[2, ...]``) and their target copies, their Adam
    states, the replay buffer, the run's PRNG key, ``env_steps`` and ``n_updates`` (int32
    ``[]``: live training steps, critic updates taken) and this episode's λ under
    ``lam_schedule: episode_mean``.
    """

    actor: dict
    critic: dict
    target_actor: dict
    target_critic: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    buffer: replay.ReplayBuffer
    key: jax.Array
    env_steps: jax.Array
    n_updates: jax.Array
    lam: LambdaState  # the run's λ state: the episode's λ, the rules' states


class TD3(OffPolicy):
    """TD3 for one env with static sizes; its methods are pure and vmappable."""

    def __init__(self, env: PureEnv, config: TD3Config, *, eval_every: int = 10,
                 n_probe_states: int = 16):
        """``config`` (:meth:`TD3Config.create`) gives the static sizes; ``hp`` is the same
        struct, its traced leaves ``[G]`` under a sweep's vmap."""
        small = config.last_layer_init == "small"
        self.actor = Actor(hidden=tuple(config.hidden), action_size=env.action_size,
                           small_init=small)
        self.critic = TwinCritic(hidden=tuple(config.hidden),
                                 action_layer=config.critic_action_layer, small_init=small)
        super().__init__(env, config, eval_every=eval_every, n_probe_states=n_probe_states)
        self.half = 0.5 * (self.high - self.low)

    def init(self, key: jax.Array, hp: TD3Config) -> TD3State:
        """Fresh networks, optimiser states and an empty buffer for one run."""
        k_actor, k_critic, k_run = jax.random.split(key, 3)
        obs = jnp.zeros(self.env.observation_size, jnp.float32)
        act = jnp.zeros(self.env.action_size, jnp.float32)
        actor = self.actor.init(k_actor, obs, self.low, self.high)
        critic = self.critic.init(k_critic, obs, act)
        zero = jnp.zeros((), jnp.int32)
        return TD3State(
            actor=actor, critic=critic, target_actor=actor, target_critic=critic,
            actor_opt=optax.adam(hp.actor_lr).init(actor),
            critic_opt=optax.adam(hp.critic_lr).init(critic),
            buffer=self.empty_buffer(), key=k_run, env_steps=zero, n_updates=zero,
            lam=init_lambda_state(hp.mixing))

    # --- pieces ----------------------------------------------------------------------
    def policy(self, actor_params, obs):
        """Deterministic actor ``mu(s)`` in the action bounds; ``[..., O] -> [..., A]``."""
        return self.actor.apply(actor_params, obs, self.low, self.high)

    def target_value(self, ts: TD3State, obs):
        """``min_i Q'_i(s, mu'(s))`` with the target networks; ``[..., O] -> [...]``."""
        return min_q(self.critic.apply(ts.target_critic, obs, self.policy(ts.target_actor, obs)))

    def explore_action(self, ts, hp, obs, noise, key, explore: bool):
        """``(u_rl, noise)``: ``clip(mu(s) + exploration_noise * half * eps)`` (``explore``,
        static) or ``mu(s)``; the noise placeholder passes through."""
        mu = self.policy(ts.actor, obs)
        if not explore:
            return mu, noise
        eps = jax.random.normal(key, mu.shape, mu.dtype)
        return self.clip(mu + hp.exploration_noise * self.half * eps), noise

    def clip(self, a):
        """``a [..., A]`` clipped to the action bounds."""
        low, high = jnp.broadcast_to(self.low, a.shape), jnp.broadcast_to(self.high, a.shape)
        return jnp.clip(a, low, high)

    def target(self, ts: TD3State, hp: TD3Config, batch: replay.Transition, key,
               prior: Prior | None = None):
        """The critics' target ``y [B]``: ``r + gamma (1 - terminated) min_i Q'_i(s', a')``
        at the smoothed target action ``a'`` (module docstring); with ``train_on:
        executed`` ``a'`` is mixed with ``prior(s')`` at the stored λ and clipped."""
        a_next = self.policy(ts.target_actor, batch.next_obs)
        eps = jax.random.normal(key, a_next.shape, a_next.dtype)
        half = jnp.broadcast_to(self.half, a_next.shape)
        noise = jnp.clip(hp.policy_noise * half * eps, -hp.noise_clip * half,
                         hp.noise_clip * half)
        a_next = self.clip(a_next + noise)
        if self.config.train_on == "executed":
            a_next = self.executed_action(a_next, jax.vmap(prior)(batch.next_obs), batch.lam)
        q_next = min_q(self.critic.apply(ts.target_critic, batch.next_obs, a_next))
        return batch.reward + hp.gamma * (1.0 - batch.terminated) * q_next

    def critic_loss(self, critic_params, ts: TD3State, batch: replay.Transition, hp: TD3Config,
                    key, prior: Prior | None = None):
        """Both critics' squared error to :meth:`target` on a batch ``[B]``, summed over
        the twins: ``(loss [], Q [2, B])``, Q at ``u_rl`` (or the executed action)."""
        if self.config.train_on == "executed" and prior is None:
            raise ValueError("critic_loss: train_on 'executed' needs the prior")
        y = self.target(ts, hp, batch, key, prior)
        a_train = batch.u_rl if self.config.train_on == "u_rl" else batch.action
        q = self.critic.apply(critic_params, batch.obs, a_train)
        return twin_mse(q, y), q

    def actor_loss(self, actor_params, critic_params, batch: replay.Transition):
        """``-mean Q_1(s, a(s))`` on a batch (the first critic, as TD3): ``a = mu(s)``, or
        with ``train_on: executed`` ``clip(mix(mu(s), u_prior, lam))``."""
        action = self.policy(actor_params, batch.obs)
        if self.config.train_on == "executed":
            action = self.executed_action(action, batch.u_prior, batch.lam)
        return -jnp.mean(first_critic(self.critic, critic_params, batch.obs, action))

    def delay_due(self, ts: TD3State, hp: TD3Config, clock=None):
        """Whether this step takes the delayed actor step and target updates (bool ``[]``).

        ``delay_clock: updates``: when the run's critic-update counter is a multiple of
        ``hp.policy_delay`` (the first update included). Under a sweep's vmap each run's
        counter is its own, so the ``lax.cond`` on it is a select that computes the
        delayed step at every update. ``steps``: on every ``policy_delay``-th env step of
        the loop (``clock + 1``, the TD3 paper's ``t mod d``; the run's ``env_steps`` where
        no clock is given), the delay the static config's: the clock and the delay are
        the same for every run of a grid, so the cond is a real branch, taken once per
        ``policy_delay`` steps for the whole grid."""
        if self.config.delay_clock == "steps":
            step = ts.env_steps if clock is None else clock + 1
            return step % self.config.policy_delay == 0
        delay = jnp.maximum(jnp.round(hp.policy_delay).astype(jnp.int32), 1)
        return ts.n_updates % delay == 0

    def learn(self, ts: TD3State, hp: TD3Config, key, do_update, prior: Prior | None = None,
              clock=None):
        """One TD3 step where ``do_update``: the critics always, the actor and the soft
        target updates when :meth:`delay_due`. Returns ``(state, critic_loss, q_mean)``."""
        k_batch, k_smooth = jax.random.split(key)
        batch = replay.sample(ts.buffer, k_batch, self.config.batch_size)
        (c_loss, q), c_grad = jax.value_and_grad(self.critic_loss, has_aux=True)(
            ts.critic, ts, batch, hp, k_smooth, prior)
        c_upd, critic_opt = optax.adam(hp.critic_lr).update(c_grad, ts.critic_opt, ts.critic)
        critic = optax.apply_updates(ts.critic, c_upd)

        def delayed(_):
            a_grad = jax.grad(self.actor_loss)(ts.actor, critic, batch)
            a_upd, actor_opt = optax.adam(hp.actor_lr).update(a_grad, ts.actor_opt, ts.actor)
            actor = optax.apply_updates(ts.actor, a_upd)
            soft = lambda new, old: optax.incremental_update(new, old, hp.tau)  # noqa: E731
            return actor, actor_opt, soft(actor, ts.target_actor), soft(critic, ts.target_critic)

        def hold(_):
            return ts.actor, ts.actor_opt, ts.target_actor, ts.target_critic

        actor, actor_opt, t_actor, t_critic = jax.lax.cond(self.delay_due(ts, hp, clock),
                                                           delayed, hold, None)
        new = (actor, critic, t_actor, t_critic, actor_opt, critic_opt, ts.n_updates + 1)
        old = (ts.actor, ts.critic, ts.target_actor, ts.target_critic, ts.actor_opt,
               ts.critic_opt, ts.n_updates)
        actor, critic, t_actor, t_critic, actor_opt, critic_opt, n = where_tree(do_update, new,
                                                                                old)
        ts = ts.replace(actor=actor, critic=critic, target_actor=t_actor, target_critic=t_critic,
                        actor_opt=actor_opt, critic_opt=critic_opt, n_updates=n)
        return ts, c_loss, jnp.mean(q)
