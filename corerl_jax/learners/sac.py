"""CORE-RL with SAC (Haarnoja et al. 2018), as pure functions of (state, hparams).

The off-policy loop is :class:`corerl_jax.learners.offpolicy.OffPolicy`'s (the one DDPG
and TD3 run); SAC brings a stochastic actor:

* a tanh-squashed Gaussian (:mod:`corerl_jax.learners.squashed`); while training the
  executed action is the CORE-RL mix of its SAMPLE ``u_rl`` and the prior's,
  ``clip(mix(u_rl, u_prior(s), lam))``; at evaluation and at the probe states the
  sample is replaced by the mean action ``tanh(mean(s))``, scaled to the bounds;
* twin critics, the soft target
  ``y = r + gamma (1 - terminated) (min_i Q'_i(s', a') - alpha log pi(a'|s'))``,
  ``a' ~ pi(.|s')``, the actor minimising ``alpha log pi(a|s) - min_i Q_i(s, a)``;
* the temperature learned as ``log alpha`` against the target entropy
  ``target_entropy_per_dim * A`` (default ``-A``), or fixed at ``alpha``
  (``learn_alpha: false``).

What the critic trains on (``train_on``, as DDPG's) and why the entropy is always that
of ``pi`` (of ``u_rl``), never of the mixed action: docs/learners.md, "SAC". The
adaptive λ's TD error is from ``min_i Q'_i(s, mean action)``, deterministic.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import struct

from corerl_jax import fields
from corerl_jax.learners import replay, squashed
from corerl_jax.learners.offpolicy import OffPolicy, Prior, check_section, where_tree
from corerl_jax.learners.twin import TwinCritic, min_q, twin_mse
from corerl_jax.mixing import (
    LambdaState,
    Mixing,
    init_lambda_state,
    learner_struct,
)
from envs_jax.base import PureEnv

ALPHA_LOSSES = ("log_alpha", "alpha")
UPDATE_ORDERS = ("critic_first", "actor_first")
LOG_STDS = ("tanh", "clip")


@struct.dataclass
class SACConfig:
    """SAC's settings: the ``sac:`` config section, its static sizes and its traced
    hyperparameters in one struct (as :class:`~corerl_jax.learners.ddpg.DDPGConfig`).

    ``learn_alpha`` is static (a fixed temperature compiles the temperature's update
    out); ``alpha`` is the fixed temperature, or the learned one's initial value.
    Build it with :meth:`create`; docs/learners.md explains the fields.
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
    learn_alpha: bool = fields.static(True)  # learn log alpha, else alpha stays fixed
    # The temperature's loss: log_alpha, -log a (log pi + H) (SB3's, CleanRL's) | alpha,
    # -a (log pi + H) (the SAC paper's eq. 18, rejax's): docs/learners.md, "SAC".
    alpha_loss: str = fields.static("log_alpha")
    # critic_first (the critics' step, then the actor's on the updated critics; SB3's,
    # CleanRL's) | actor_first (the actor's step on the critics before theirs, whose
    # target then samples the updated actor; rejax's): docs/learners.md, "SAC".
    update_order: str = fields.static("critic_first")
    # The log std's head kept in [log_std_min, 2]: tanh (squashed, CleanRL's) | clip
    # (SB3's, rejax's): docs/learners.md, "SAC".
    log_std: str = fields.static("tanh")
    log_std_min: float = fields.static(squashed.LOG_STD_MIN)
    # Traced hyperparameters (SB3's, CleanRL's defaults).
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    alpha: float = 1.0  # the temperature (fixed), or its initial value (learned)
    target_entropy_per_dim: float = -1.0  # target entropy = this x action size
    mixing: Mixing = dataclasses.field(default_factory=Mixing)

    @classmethod
    def create(cls, prefix: str = "sac", **section) -> SACConfig:
        """The section checked and typed (errors name ``{prefix}.FIELD``); ``mixing`` may
        be a :class:`~corerl_jax.mixing.Mixing` or its mapping."""
        c = learner_struct(cls, section, prefix)
        check_section(c, prefix, positive=("actor_lr", "critic_lr", "alpha_lr", "alpha"))
        fields.choice(c.alpha_loss, ALPHA_LOSSES, f"{prefix}.alpha_loss")
        fields.choice(c.update_order, UPDATE_ORDERS, f"{prefix}.update_order")
        fields.choice(c.log_std, LOG_STDS, f"{prefix}.log_std")
        if not c.log_std_min < squashed.LOG_STD_MAX:
            raise fields.ConfigError(f"{prefix}.log_std_min: expected a value below"
                                     f" {squashed.LOG_STD_MAX}, got {c.log_std_min}")
        return c


@struct.dataclass
class SACState:
    """One SAC run's training state (a pytree; ``[G, ...]`` leaves across a sweep).

    Actor, twin critic (parameters ``[2, ...]``) and its target copy, their Adam states,
    ``log_alpha`` (``[]``) and its Adam state, the replay buffer, the run's PRNG key,
    ``env_steps`` (int32 ``[]``) and this episode's λ under ``lam_schedule: episode_mean``.
    """

    actor: dict
    critic: dict
    target_critic: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    log_alpha: jax.Array
    alpha_opt: optax.OptState
    buffer: replay.ReplayBuffer
    key: jax.Array
    env_steps: jax.Array
    lam: LambdaState  # the run's λ state: the episode's λ, the rules' states


class SAC(OffPolicy):
    """SAC for one env with static sizes; its methods are pure and vmappable."""

    update_metrics = ("critic_loss", "q_mean", "alpha", "entropy")

    def __init__(self, env: PureEnv, config: SACConfig, *, eval_every: int = 10,
                 n_probe_states: int = 16):
        """``config`` (:meth:`SACConfig.create`) gives the static sizes; ``hp`` is the same
        struct, its traced leaves ``[G]`` under a sweep's vmap."""
        small = config.last_layer_init == "small"
        self.actor = squashed.SquashedGaussianActor(
            hidden=tuple(config.hidden), action_size=env.action_size, small_init=small,
            log_std=config.log_std, log_std_min=config.log_std_min)
        self.critic = TwinCritic(hidden=tuple(config.hidden),
                                 action_layer=config.critic_action_layer, small_init=small)
        super().__init__(env, config, eval_every=eval_every, n_probe_states=n_probe_states)

    def init(self, key: jax.Array, hp: SACConfig) -> SACState:
        """Fresh networks, optimiser states, ``log alpha = log(alpha)`` and an empty buffer."""
        k_actor, k_critic, k_run = jax.random.split(key, 3)
        obs = jnp.zeros(self.env.observation_size, jnp.float32)
        act = jnp.zeros(self.env.action_size, jnp.float32)
        actor = self.actor.init(k_actor, obs)
        critic = self.critic.init(k_critic, obs, act)
        log_alpha = jnp.log(jnp.asarray(hp.alpha, jnp.float32))
        return SACState(
            actor=actor, critic=critic, target_critic=critic,
            actor_opt=optax.adam(hp.actor_lr).init(actor),
            critic_opt=optax.adam(hp.critic_lr).init(critic),
            log_alpha=log_alpha, alpha_opt=optax.adam(hp.alpha_lr).init(log_alpha),
            buffer=self.empty_buffer(), key=k_run, env_steps=jnp.zeros((), jnp.int32),
            lam=init_lambda_state(hp.mixing))

    # --- pieces ----------------------------------------------------------------------
    def policy(self, actor_params, obs):
        """The deterministic (mean) action ``tanh(mean(s))`` in the bounds;
        ``[..., O] -> [..., A]``."""
        mean, _ = self.actor.apply(actor_params, obs)
        return squashed.to_bounds(jnp.tanh(mean), self.low, self.high)

    def sample_action(self, actor_params, obs, key):
        """A reparameterised action in the bounds and its log-probability (of the policy
        in ``(-1, 1)^A``): ``[..., O] -> ([..., A], [...])``."""
        mean, log_std = self.actor.apply(actor_params, obs)
        y, logp = squashed.sample(key, mean, log_std)
        return squashed.to_bounds(y, self.low, self.high), logp

    def target_value(self, ts: SACState, obs):
        """``min_i Q'_i(s, mean action)``: the adaptive λ's value; ``[..., O] -> [...]``."""
        return min_q(self.critic.apply(ts.target_critic, obs, self.policy(ts.actor, obs)))

    def networks(self, ts):
        """The parameters the ``diverged`` metric checks: actor, critics, ``log alpha``."""
        return (ts.actor, ts.critic, ts.log_alpha)

    def alpha(self, ts: SACState, hp: SACConfig):
        """The temperature in use: ``exp(log_alpha)``, or ``hp.alpha`` when fixed."""
        return jnp.exp(ts.log_alpha) if self.config.learn_alpha else hp.alpha

    def target_entropy(self, hp: SACConfig):
        """``target_entropy_per_dim * A`` (default ``-A``)."""
        return hp.target_entropy_per_dim * self.env.action_size

    def explore_action(self, ts, hp, obs, noise, key, explore: bool):
        """``(u_rl, noise)``: a sample of the policy (``explore``, static) or its mean
        action; the noise placeholder passes through."""
        if not explore:
            return self.policy(ts.actor, obs), noise
        return self.sample_action(ts.actor, obs, key)[0], noise

    def target(self, ts: SACState, hp: SACConfig, batch: replay.Transition, key,
               prior: Prior | None = None):
        """The soft target ``y [B]`` (module docstring), ``a' ~ pi(.|s')``; with
        ``train_on: executed`` the critic sees ``a'`` mixed with ``prior(s')`` at the
        stored λ and clipped, the entropy term is ``pi``'s log-probability of ``a'``."""
        a_next, logp_next = self.sample_action(ts.actor, batch.next_obs, key)
        if self.config.train_on == "executed":
            a_next = self.executed_action(a_next, jax.vmap(prior)(batch.next_obs), batch.lam)
        q_next = min_q(self.critic.apply(ts.target_critic, batch.next_obs, a_next))
        soft = q_next - self.alpha(ts, hp) * logp_next
        return batch.reward + hp.gamma * (1.0 - batch.terminated) * soft

    def critic_loss(self, critic_params, ts: SACState, batch: replay.Transition, hp: SACConfig,
                    key, prior: Prior | None = None):
        """Both critics' squared error to :meth:`target`, summed over the twins:
        ``(loss [], Q [2, B])``, Q at ``u_rl`` (or the executed action)."""
        if self.config.train_on == "executed" and prior is None:
            raise ValueError("critic_loss: train_on 'executed' needs the prior")
        y = self.target(ts, hp, batch, key, prior)
        a_train = batch.u_rl if self.config.train_on == "u_rl" else batch.action
        q = self.critic.apply(critic_params, batch.obs, a_train)
        return twin_mse(q, y), q

    def actor_loss(self, actor_params, critic_params, batch: replay.Transition, alpha, key):
        """``mean(alpha log pi(a|s) - min_i Q_i(s, a))``, ``a ~ pi(.|s)`` reparameterised
        (mixed with the stored prior action and λ under ``train_on: executed``):
        ``(loss [], log pi [B])``."""
        action, logp = self.sample_action(actor_params, batch.obs, key)
        if self.config.train_on == "executed":
            action = self.executed_action(action, batch.u_prior, batch.lam)
        q = min_q(self.critic.apply(critic_params, batch.obs, action))
        return jnp.mean(alpha * logp - q), logp

    def alpha_loss(self, log_alpha, logp, target_entropy):
        """The temperature's loss ``-log_alpha (mean log pi + target_entropy)``, or with
        ``alpha_loss: alpha`` ``-exp(log_alpha) (...)`` (``logp`` carries no gradient):
        either way alpha grows while the entropy ``-mean log pi`` is below the target and
        shrinks above it; the second's step in ``log_alpha`` scales with alpha."""
        gap = jnp.mean(jax.lax.stop_gradient(logp)) + target_entropy
        scale = jnp.exp(log_alpha) if self.config.alpha_loss == "alpha" else log_alpha
        return -scale * gap

    def learn(self, ts: SACState, hp: SACConfig, key, do_update, prior: Prior | None = None):
        """One SAC step where ``do_update``: the critics, the actor (on the updated
        critics; ``update_order: actor_first``: the actor on the critics before their
        step, and the critics' target from the updated actor), the temperature (on the
        actor's samples, at the step's starting alpha), the soft target update.
        Returns ``(state, critic_loss, q_mean, alpha, entropy)``."""
        k_batch, k_next, k_actor = jax.random.split(key, 3)
        batch = replay.sample(ts.buffer, k_batch, self.config.batch_size)
        alpha = self.alpha(ts, hp)

        def critic_step(actor):
            (c_loss, q), c_grad = jax.value_and_grad(self.critic_loss, has_aux=True)(
                ts.critic, ts.replace(actor=actor), batch, hp, k_next, prior)
            c_upd, opt = optax.adam(hp.critic_lr).update(c_grad, ts.critic_opt, ts.critic)
            return optax.apply_updates(ts.critic, c_upd), opt, c_loss, q

        def actor_step(critic):
            (_, logp), a_grad = jax.value_and_grad(self.actor_loss, has_aux=True)(
                ts.actor, critic, batch, alpha, k_actor)
            a_upd, opt = optax.adam(hp.actor_lr).update(a_grad, ts.actor_opt, ts.actor)
            return optax.apply_updates(ts.actor, a_upd), opt, logp

        if self.config.update_order == "critic_first":
            critic, critic_opt, c_loss, q = critic_step(ts.actor)
            actor, actor_opt, logp = actor_step(critic)
        else:
            actor, actor_opt, logp = actor_step(ts.critic)
            critic, critic_opt, c_loss, q = critic_step(actor)
        log_alpha, alpha_opt = ts.log_alpha, ts.alpha_opt
        if self.config.learn_alpha:
            al_grad = jax.grad(self.alpha_loss)(ts.log_alpha, logp, self.target_entropy(hp))
            al_upd, alpha_opt = optax.adam(hp.alpha_lr).update(al_grad, ts.alpha_opt)
            log_alpha = optax.apply_updates(ts.log_alpha, al_upd)
        t_critic = optax.incremental_update(critic, ts.target_critic, hp.tau)
        new = (actor, critic, t_critic, actor_opt, critic_opt, log_alpha, alpha_opt)
        old = (ts.actor, ts.critic, ts.target_critic, ts.actor_opt, ts.critic_opt,
               ts.log_alpha, ts.alpha_opt)
        actor, critic, t_critic, actor_opt, critic_opt, log_alpha, alpha_opt = where_tree(
            do_update, new, old)
        ts = ts.replace(actor=actor, critic=critic, target_critic=t_critic, actor_opt=actor_opt,
                        critic_opt=critic_opt, log_alpha=log_alpha, alpha_opt=alpha_opt)
        return ts, c_loss, jnp.mean(q), jnp.asarray(alpha, jnp.float32), -jnp.mean(logp)

