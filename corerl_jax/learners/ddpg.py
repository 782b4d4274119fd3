"""CORE-RL with DDPG (Lillicrap et al. 2015), as pure functions of (state, hparams).

Every value a sweep may vary is a traced leaf of :class:`DDPGConfig`, so fixed-λ, λ = 0
and adaptive variants run in ONE compiled program under ``vmap``. Per step:
``u_rl = mu(s) + OU noise``; ``lam_t`` fixed or :func:`corerl_jax.mixing.step_lambda` of
the previous TD error from the TARGET networks; the env executes
``clip(mix(u_rl, u_prior(s), lam_t))``; the critic trains on ``u_rl`` (the prior is part
of the env) unless ``train_on: executed``; one gradient step per env step, soft target
updates. docs/learners.md lists the options and the original's choices.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

from corerl_jax import fields
from corerl_jax.learners import episode as episode_lib
from corerl_jax.learners import replay
from corerl_jax.learners.networks import Actor, Critic
from corerl_jax.learners.noise import ou_step
from corerl_jax.learners.rollout import EVAL, PRIOR, TRAIN, batched_like, by_kind, run_kinds
from corerl_jax.mixing import MOVED_TO_MIXING, Mixing, mix, next_episode_lambda, step_lambda
from envs_jax.base import PureEnv

Prior = Callable[[jax.Array], jax.Array]


TRAIN_ON = ("u_rl", "executed")
TIME_LIMITS = ("bootstrap", "terminal")
NOISE_RESETS = ("episode", "never")
TRAIN_STARTS = ("batch", "more_than_batch")


@struct.dataclass
class DDPGConfig:
    """DDPG's settings: the ``ddpg:`` section, static sizes and traced leaves (docs/learners.md)."""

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
        """The section checked and typed (errors name ``{prefix}.FIELD``)."""
        mixing = section.pop("mixing", None)
        c = cls(**fields.build_kwargs(cls, section, prefix, skip=("mixing",),
                                      moved=MOVED_TO_MIXING),
                mixing=mixing if isinstance(mixing, Mixing) else Mixing.create(**mixing or {}))
        fields.layer_sizes(c.hidden, f"{prefix}.hidden")
        for name in ("buffer_size", "batch_size", "actor_lr", "critic_lr", "tau", "noise_dt"):
            fields.positive(getattr(c, name), f"{prefix}.{name}")
        for name in ("noise_sigma", "noise_theta"):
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
    """One DDPG run's training state (a pytree; ``[G, ...]`` leaves across a sweep)."""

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
    lam_episode: jax.Array  # [], this episode's lambda under lam_schedule episode_mean


@struct.dataclass
class StepActions:
    """One step's actions before the env moves (:meth:`DDPG.act`)."""

    u_prior: jax.Array
    u_rl: jax.Array
    ou: jax.Array
    td: jax.Array
    lam: jax.Array
    rule: jax.Array
    mixed: jax.Array


def _where_tree(pred, new, old):
    return jax.tree.map(lambda n, o: jnp.where(pred, n, o), new, old)


class DDPG:
    """DDPG for one env with static sizes; its methods are pure and vmappable."""

    buffer_in_state = True  # the replay buffer is part of DDPGState

    def __init__(self, env: PureEnv, config: DDPGConfig, *, eval_every: int = 10,
                 n_probe_states: int = 16):
        """``config`` gives the static sizes; ``eval_every`` 0 never evaluates."""
        self.env = env
        self.config = config
        self.eval_every = eval_every
        self.n_probe_states = n_probe_states  # fixed states where the mixed policy is recorded
        self.actor = Actor(hidden=tuple(config.hidden), action_size=env.action_size)
        self.critic = Critic(hidden=tuple(config.hidden))
        self.low = jnp.asarray(env.action_low, jnp.float32)
        self.high = jnp.asarray(env.action_high, jnp.float32)
        self.metric_names = (*episode_lib.HEAD_METRICS, "critic_loss", "q_mean",
                             *episode_lib.tail_metric_names(env))
        self.probe_states, self.probe_obs = episode_lib.probe_points(env, n_probe_states)

    def metric_shape(self, name: str) -> tuple[int, ...]:
        """Per-episode shape of a metric: ``()`` except ``probe_u_mix [P, A]``."""
        if name == "probe_u_mix":
            return (self.n_probe_states, self.env.action_size)
        return ()

    # --- set-up --------------------------------------------------------------------
    def buffer_bytes(self) -> int:
        """Bytes of one run's replay buffer."""
        return replay.nbytes(self.example_transition(), self.config.buffer_size)

    def example_transition(self) -> replay.Transition:
        """A zero one-step :class:`~.replay.Transition` that shapes the buffer."""
        obs = jnp.zeros(self.env.observation_size, jnp.float32)
        act = jnp.zeros(self.env.action_size, jnp.float32)
        zero = jnp.zeros((), jnp.float32)
        return replay.Transition(obs, act, act, act, zero, obs, zero, zero)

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
            buffer=replay.init(self.example_transition(), self.config.buffer_size),
            key=k_run,
            env_steps=jnp.zeros((), jnp.int32),
            ou=jnp.zeros(self.env.action_size, jnp.float32),
            lam_episode=next_episode_lambda(hp.mixing, jnp.zeros((), jnp.float32), 0),
        )

    # --- pieces ----------------------------------------------------------------------
    def policy(self, actor_params, obs):
        """Deterministic actor ``mu(s)`` in the action bounds; ``[O] -> [A]``."""
        return self.actor.apply(actor_params, obs, self.low, self.high)

    def target_value(self, ts: DDPGState, obs):
        """``Q'(s, mu'(s))`` with the target networks; ``[..., O] -> [...]``."""
        return self.critic.apply(ts.target_critic, obs, self.policy(ts.target_actor, obs))

    def td_error(self, ts, hp, obs, prev_obs, prev_reward):
        """The previous step's TD error from the target networks, scalar."""
        v = self.target_value(ts, jnp.stack([prev_obs, obs]))
        return prev_reward + hp.gamma * v[1] - v[0]

    def executed_action(self, u_rl, u_prior, lam):
        """``clip(mix(u_rl, u_prior, lam))`` over a batch: ``[B, A], [B, A], [B] -> [B, A]``."""
        return jax.vmap(lambda u, p, l: jnp.clip(mix(u, p, l), self.low, self.high))(
            u_rl, u_prior, lam)

    def critic_loss(self, critic_params, ts: DDPGState, batch: replay.Transition, hp: DDPGConfig,
                    prior: Prior | None = None):
        """Mean squared TD error on a batch ``[B]``: ``(loss [], Q [B])``.

        ``y = r + gamma (1 - terminated) Q'(s', a')``, no gradient through it. With
        ``train_on == "executed"`` Q and ``a'`` are the executed (mixed, clipped) actions, with
        the stored ``lam``, so the critic learns the action it is evaluated at (``prior`` required).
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
        """``-mean Q(s, a(s))`` on a batch ``[B]`` (``a`` executed under ``"executed"``)."""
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
        actor, critic, t_actor, t_critic, actor_opt, critic_opt = _where_tree(do_update, new, old)
        ts = ts.replace(actor=actor, critic=critic, target_actor=t_actor, target_critic=t_critic,
                        actor_opt=actor_opt, critic_opt=critic_opt)
        return ts, c_loss, jnp.mean(q)

    # --- one training step: the scan below and host loops (corerl_jax.torcs) share it --
    def episode_noise(self, ts: DDPGState):
        """The OU state a training episode starts from (carried on with ``noise_reset: never``)."""
        return ts.ou if self.config.noise_reset == "never" else jnp.zeros_like(ts.ou)

    def act(self, ts, hp, prior, obs, prev_obs, prev_r, ou, t, episode, k_noise,
            explore: bool = True) -> StepActions:
        """One step's actions before the env moves (``explore``, static: OU noise added)."""
        u_prior = prior(obs)
        mu = self.policy(ts.actor, obs)
        if explore:
            ou = ou_step(ou, k_noise, hp.noise_sigma, hp.noise_theta, hp.noise_dt)
        u_rl = mu + ou if explore else mu
        td = self.td_error(ts, hp, obs, prev_obs, prev_r)
        lam, rule = step_lambda(hp.mixing, td, t, episode, ts.lam_episode,
                                self.config.mixing.lam_schedule)
        mixed = jnp.clip(mix(u_rl, u_prior, lam), self.low, self.high)
        return StepActions(u_prior, u_rl, ou, td, lam, rule, mixed)

    def transition(self, obs, a: StepActions, action, reward, next_obs, done, truncation):
        """The stored transition of a step that executed ``action`` (``done`` etc. 0./1.)."""
        terminated = done if self.config.time_limit == "terminal" else done * (1.0 - truncation)
        return replay.Transition(obs, a.u_rl, a.u_prior, action, reward, next_obs, terminated,
                                 a.lam)

    def store_and_learn(self, ts, hp, prior, tr: replay.Transition, alive, key):
        """Add ``tr`` where ``alive``, then learn: ``(state, critic_loss, q_mean, updated)``."""
        st = self.config
        min_size = st.batch_size + (1 if st.train_start == "more_than_batch" else 0)
        ts = ts.replace(buffer=replay.add(ts.buffer, tr, alive),
                        env_steps=ts.env_steps + jnp.asarray(alive).astype(jnp.int32))
        can = alive & (ts.buffer.size >= min_size)
        ts, closs, q = self.learn(ts, hp, key, can, prior)
        return ts, closs, q, can

    def end_episode(self, ts, hp, ou, rule_mean, episode):
        """The OU state kept and the next episode's λ (``lam_schedule: episode_mean``)."""
        return ts.replace(ou=ou if self.config.noise_reset == "never" else ts.ou,
                          lam_episode=next_episode_lambda(hp.mixing, rule_mean, episode + 1))

    # --- episodes --------------------------------------------------------------------
    def _rollout(self, ts, hp, prior, x0, keys, episode, kind):
        """One episode from ``x0``: ``(state, accumulators)``.

        TRAIN (a Python int) learns; a traced PRIOR or EVAL shares one body without learning,
        so the program holds one env step for both (learning behind a branch would be slower).
        """
        env = self.env
        learn = isinstance(kind, int) and kind == TRAIN  # static
        es0 = env.reset_to(x0)
        zero = jnp.zeros((), jnp.float32)
        acc0 = self._acc_init(x0)
        ou0 = self.episode_noise(ts) if learn else jnp.zeros_like(ts.ou)
        carry0 = batched_like((ts, es0, ou0, es0.obs, zero, jnp.array(True), acc0), x0)

        def step(carry, inputs):
            ts, es, ou, prev_obs, prev_r, alive, acc = carry
            t, key = inputs
            k_noise, k_sample = jax.random.split(key)
            obs = es.obs
            a = self.act(ts, hp, prior, obs, prev_obs, prev_r, ou, t, episode, k_noise,
                         explore=learn)
            u_prior, u_rl, ou, td, lam, rule = a.u_prior, a.u_rl, a.ou, a.td, a.lam, a.rule
            action = by_kind(kind, PRIOR, jnp.clip(u_prior, self.low, self.high), a.mixed)
            es_next = env.step(es, action)
            closs = q = zero
            do = zero
            if learn:
                tr = self.transition(obs, a, action, es_next.reward, es_next.obs, es_next.done,
                                     es_next.info["truncation"])
                ts, closs, q, can = self.store_and_learn(ts, hp, prior, tr, alive, k_sample)
                do = can.astype(jnp.float32)
            acc = {
                "ep": episode_lib.update(
                    acc["ep"], env, alive=alive, t=t, reward=es_next.reward, lam=lam, td=td,
                    lam_max=hp.mixing.lam_max, adaptive=hp.mixing.adaptive, u_rl=u_rl,
                    u_prior=u_prior, low=self.low,
                    high=self.high, state=es.pipeline_state, action=action,
                    next_state=es_next.pipeline_state),
                "closs": acc["closs"] + do * closs,
                "q": acc["q"] + do * q,
                "n_upd": acc["n_upd"] + do,
                "rule": acc["rule"] + alive * (t > 0) * rule,
            }
            alive = alive & (es_next.done == 0)
            return (ts, es_next, ou, obs, es_next.reward, alive, acc), None

        steps = jnp.arange(env.episode_steps)
        (ts, _, ou, *_, acc), _ = jax.lax.scan(step, carry0, (steps, keys))
        if learn:
            rule_mean = acc["rule"] / jnp.maximum(acc["ep"]["n_td"], 1.0)
            ts = self.end_episode(ts, hp, ou, rule_mean, episode)
        return ts, acc

    def _acc_init(self, x0):
        zero = jnp.zeros((), jnp.float32)
        return {"ep": episode_lib.init(self.env, x0), "closs": zero, "q": zero,
                "n_upd": zero, "rule": zero}

    def run_episode(self, ts: DDPGState, hp: DDPGConfig, prior: Prior, episode):
        """Train one episode, then PRIOR from its start and EVAL when due: ``(state, metrics)``."""
        key, k_reset, k_steps = jax.random.split(ts.key, 3)
        ts = ts.replace(key=key)
        x0 = self.env.sample_initial_state(k_reset)
        keys = jax.random.split(k_steps, self.env.episode_steps)
        ts, acc = self._rollout(ts, hp, prior, x0, keys, episode, TRAIN)
        every = self.eval_every
        due = (episode + 1) % every == 0 if every > 0 else False
        unset = jax.tree.map(lambda a: jnp.full_like(a, jnp.nan), self._acc_init(x0))
        accs = run_kinds(lambda kind: self._rollout(ts, hp, prior, x0, keys, episode, kind)[1],
                         batched_like(unset, x0), (PRIOR, EVAL), last=jnp.where(due, 2, 1))
        acc_prior, acc_eval = accs[PRIOR], accs[EVAL]
        prior_ret, prior_stats = acc_prior["ep"]["ret"], acc_prior["ep"]["stats"]
        eval_ret = acc_eval["ep"]["ret"]  # NaN unless evaluated this episode
        n_upd = jnp.maximum(acc["n_upd"], 1.0)
        no_upd = acc["n_upd"] == 0
        ep = acc["ep"]
        mx = hp.mixing
        lam_probe = jnp.where(mx.adaptive, ep["lam"] / jnp.maximum(ep["n"], 1.0), mx.lam)
        metrics = {
            **episode_lib.finalize(
                ep, prior_return=prior_ret, prior_stats=prior_stats, eval_return=eval_ret,
                is_diverged=episode_lib.diverged((ts.actor, ts.critic), ep["ret"]),
                # deterministic mixed action at the probe states after this episode, [P, A]
                # (adaptive: at the episode's mean lambda)
                probe_u_mix=episode_lib.probe_actions(self.policy(ts.actor, self.probe_obs), prior,
                                                  self.probe_obs, lam_probe, self.low,
                                                  self.high)),
            "critic_loss": jnp.where(no_upd, jnp.nan, acc["closs"] / n_upd),
            "q_mean": jnp.where(no_upd, jnp.nan, acc["q"] / n_upd),
        }
        return ts, metrics

    def run_chunk(self, ts: DDPGState, hp: DDPGConfig, prior: Prior, episodes, n_episodes):
        """Train over unbatched ``episodes [C]``; those >= ``n_episodes`` skipped (NaN metrics)."""

        def body(ts, episode):
            def skip(ts):
                return ts, {k: jnp.full(self.metric_shape(k), jnp.nan, jnp.float32)
                            for k in self.metric_names}

            return jax.lax.cond(
                episode < n_episodes,
                lambda ts: self.run_episode(ts, hp, prior, episode),
                skip,
                ts,
            )

        return jax.lax.scan(body, ts, episodes)

    def train(self, key, hp: DDPGConfig, prior: Prior, n_episodes: int):
        """A whole run in one call (tests, small experiments): ``(state, metrics [E])``."""
        ts = self.init(key, hp)
        return self.run_chunk(ts, hp, prior, jnp.arange(n_episodes), n_episodes)
