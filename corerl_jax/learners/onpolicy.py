"""What PPO and TRPO share: Gaussian policy, batched episodic rollouts, GAE, normalisers.

One iteration runs ``n_envs`` envs for one whole episode each (steps after a termination
are masked padding) and updates on that batch: ``episode = iteration * n_envs + env``.
``u_rl ~ N(mu(s), sigma^2)`` (state-independent sigma), its log-probability always of
this RAW sample, never of the executed ``clip(mix(u_rl, u_prior(s), lam_t))``; an adaptive
``lam_t`` uses V's previous TD error in reward units. The prior sees the raw observation,
the networks may see a normalised one. A time-limit end bootstraps through ``V``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

from corerl_jax import fields
from corerl_jax.learners import episode as episode_lib
from corerl_jax.learners.networks import GaussianPolicy, ValueNet
from corerl_jax.learners.rollout import EVAL, PRIOR, TRAIN, batched_like, by_kind, run_kinds
from corerl_jax.mixing import (
    LambdaState,
    init_lambda_state,
    learner_struct,
    mix,
    step_lambda,
)
from envs_jax.base import PureEnv, normal_once

Prior = Callable[[jax.Array], jax.Array]
LOG_2PI = math.log(2.0 * math.pi)
REWARD_CLIP = 10.0


def _lead(x: jax.Array, ndim: int) -> jax.Array:
    return x.reshape((1,) * (ndim - x.ndim) + x.shape)


# --- running moments (observation and reward normalisation) -------------------------------
@struct.dataclass
class RunningMoments:
    """Mean and variance of everything seen so far (Chan et al.'s parallel update)."""

    count: jax.Array  # float32 []
    mean: jax.Array  # [...]
    var: jax.Array  # [...]


def moments_init(shape: tuple[int, ...]) -> RunningMoments:
    """Empty :class:`RunningMoments` for values of ``shape``."""
    return RunningMoments(jnp.zeros((), jnp.float32), jnp.zeros(shape, jnp.float32),
                          jnp.ones(shape, jnp.float32))


def moments_update(m: RunningMoments, x: jax.Array, weight: jax.Array) -> RunningMoments:
    """Fold a batch ``x [B, ...]`` with 0/1 weights ``[B]`` into the moments."""
    w = weight.reshape(weight.shape + (1,) * (x.ndim - 1)).astype(jnp.float32)
    n = jnp.sum(weight.astype(jnp.float32))
    safe_n = jnp.maximum(n, 1.0)
    b_mean = jnp.sum(w * x, axis=0) / safe_n
    b_var = jnp.sum(w * (x - _lead(b_mean, x.ndim)) ** 2, axis=0) / safe_n
    total = m.count + n
    delta = b_mean - m.mean
    mean = m.mean + delta * n / jnp.maximum(total, 1.0)
    # the initial var of 1 carries no weight: m.count = 0 makes it vanish
    var = (m.var * m.count + b_var * n + delta**2 * m.count * n / jnp.maximum(total, 1.0)) / (
        jnp.maximum(total, 1.0))
    keep = n == 0
    return RunningMoments(total, jnp.where(keep, m.mean, mean), jnp.where(keep, m.var, var))


def moments_std(m: RunningMoments, eps: float = 1e-8) -> jax.Array:
    """Standard deviation, 1 before anything was seen."""
    return jnp.where(m.count > 0, jnp.sqrt(m.var + eps), 1.0)


# --- Gaussian policy math ----------------------------------------------------------------
def gaussian_log_prob(x: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Log density of a diagonal Gaussian; ``x, mean [..., A], log_std [A] -> [...]``."""
    log_std = _lead(log_std, x.ndim)
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * LOG_2PI, axis=-1)


def gaussian_kl(mean0, log_std0, mean1, log_std1) -> jax.Array:
    """``KL(N0 || N1)`` of diagonal Gaussians, summed over the action axis; ``[...]``."""
    log_std0, log_std1 = _lead(log_std0, mean0.ndim), _lead(log_std1, mean0.ndim)
    var0, var1 = jnp.exp(2 * log_std0), jnp.exp(2 * log_std1)
    return jnp.sum(log_std1 - log_std0 + (var0 + (mean0 - mean1) ** 2) / (2 * var1) - 0.5,
                   axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """Entropy of a diagonal Gaussian with log std ``[A]``; ``[]``."""
    return jnp.sum(log_std + 0.5 * (LOG_2PI + 1.0))


# --- GAE ---------------------------------------------------------------------------------
def gae(rewards, values, next_values, terminated, episode_end, gamma, lam):
    """Generalised advantage estimates (Schulman et al. 2016) along time axis 0.

    All arrays ``[T, ...]``: ``next_values[t] = V(s_{t+1})`` before any reset,
    ``terminated`` 1 at a true end (no bootstrap), ``episode_end`` 1 where the trajectory
    stops (termination or truncation). Returns ``(advantages, returns = advantages + values)``.
    """
    deltas = rewards + gamma * (1.0 - terminated) * next_values - values

    def back(carry, inp):
        delta, end = inp
        adv = delta + gamma * lam * (1.0 - end) * carry
        return adv, adv

    _, adv = jax.lax.scan(back, jnp.zeros_like(deltas[0]), (deltas, episode_end), reverse=True)
    return adv, adv + values


# --- the learner skeleton ------------------------------------------------------------------
ACTIVATIONS = ("tanh", "relu")


def validate(c, prefix: str) -> None:
    """The checks PPO's and TRPO's structs share; raises ``ConfigError`` on ``{prefix}.FIELD``."""
    for name in ("hidden", "value_hidden"):
        fields.layer_sizes(getattr(c, name), f"{prefix}.{name}")
    fields.choice(c.activation, ACTIVATIONS, f"{prefix}.activation")
    for name in ("n_envs", "minibatch_size", "epochs"):
        fields.positive(getattr(c, name), f"{prefix}.{name}")
    for name in ("gamma", "gae_lambda"):
        fields.in_unit(getattr(c, name), f"{prefix}.{name}")
    if c.mixing.lam_schedule != "per_step":
        raise fields.ConfigError(f"mixing.lam_schedule: expected 'per_step' with {prefix}"
                                 " ('episode_mean' is implemented for ddpg only), got"
                                 f" {c.mixing.lam_schedule!r}")


def create(cls, prefix: str, section: dict):
    """``cls`` (``PPOConfig``/``TRPOConfig``) from a config section, typed and checked."""
    c = learner_struct(cls, section, prefix)
    validate(c, prefix)
    return c


@struct.dataclass
class OnPolicyState:
    """One PPO/TRPO run's training state (a pytree; ``[G, ...]`` leaves across a sweep)."""

    policy: dict  # mean network parameters
    log_std: jax.Array  # [A]
    value: dict
    opt: object  # optax state (PPO: policy+value; TRPO: value only)
    obs_moments: RunningMoments
    reward_moments: RunningMoments
    key: jax.Array
    env_steps: jax.Array  # int32
    lam: LambdaState  # the λ rules' states, one per env ([N] leaves; none for the paper's)


@struct.dataclass
class Batch:
    """One iteration's rollout, ``[T, N, ...]`` (time, env)."""

    obs: jax.Array  # raw observations [T, N, O]
    u_rl: jax.Array  # raw policy samples [T, N, A]
    log_prob: jax.Array  # of u_rl under the behaviour policy [T, N]
    mean: jax.Array  # behaviour policy mean [T, N, A]
    value: jax.Array  # V(s_t), scaled-reward units [T, N]
    reward: jax.Array  # raw rewards [T, N]
    terminated: jax.Array  # [T, N]
    done: jax.Array  # terminated or truncated [T, N]
    valid: jax.Array  # 1 while the episode is running (0: padding after its end) [T, N]
    final_obs: jax.Array  # observation after the last step [N, O]


class OnPolicyLearner(episode_lib.EpisodeMetrics):
    """Rollouts, GAE, metrics and the chunk loop; subclasses implement ``update``."""

    algo = ""
    update_metric_names: tuple[str, ...] = ()
    buffer_in_state = False  # the rollout batch lives inside the chunk only

    def __init__(self, env: PureEnv, config, *, eval_every: int = 10, n_probe_states: int = 16):
        """``config`` gives the static sizes; ``eval_every`` 0 never evaluates."""
        self.env = env
        self.config = config
        self.eval_every = eval_every
        self.n_probe_states = n_probe_states
        self.policy_net = GaussianPolicy(hidden=tuple(config.hidden),
                                         action_size=env.action_size,
                                         activation=config.activation)
        self.value_net = ValueNet(hidden=tuple(config.value_hidden), activation=config.activation)
        self.low = jnp.asarray(env.action_low, jnp.float32)
        self.high = jnp.asarray(env.action_high, jnp.float32)
        self.metric_names = (*episode_lib.HEAD_METRICS, "value_loss", "value_mean",
                             "policy_std", *self.update_metric_names,
                             *episode_lib.tail_metric_names(env))
        self.probe_states, self.probe_obs = episode_lib.probe_points(env, n_probe_states)

    # --- sizes -------------------------------------------------------------------------
    @property
    def batch_steps(self) -> int:
        """Steps in one iteration's batch, ``episode_steps * n_envs`` (padding included)."""
        return self.config.n_envs * self.env.episode_steps

    @property
    def n_minibatches(self) -> int:
        """Minibatches per epoch (at least 1)."""
        return max(self.batch_steps // self.config.minibatch_size, 1)

    def buffer_bytes(self) -> int:
        """Bytes of one iteration's rollout (the learner's largest per-run array)."""
        o, a = self.env.observation_size, self.env.action_size
        return self.batch_steps * 4 * (o + 2 * a + 6)

    # --- set-up ------------------------------------------------------------------------
    def init_networks(self, key, hp):
        """Fresh ``(policy, log_std [A], value)``."""
        k_pi, k_v = jax.random.split(key)
        obs = jnp.zeros(self.env.observation_size, jnp.float32)
        policy = self.policy_net.init(k_pi, obs, self.low, self.high)
        value = self.value_net.init(k_v, obs)
        log_std = jnp.full((self.env.action_size,), hp.init_log_std, jnp.float32)
        return policy, log_std, value

    def init(self, key, hp) -> OnPolicyState:
        """Fresh networks, optimiser state and empty normalisers for one run."""
        k_net, k_run = jax.random.split(key)
        policy, log_std, value = self.init_networks(k_net, hp)
        return OnPolicyState(
            policy=policy, log_std=log_std, value=value,
            opt=self.init_optimizer(policy, log_std, value, hp),
            obs_moments=moments_init((self.env.observation_size,)),
            reward_moments=moments_init(()),
            key=k_run, env_steps=jnp.zeros((), jnp.int32),
            lam=jax.tree.map(lambda x: jnp.broadcast_to(x, (self.config.n_envs, *x.shape)),
                             init_lambda_state(hp.mixing, episode_mean=False)),
        )

    def init_optimizer(self, policy, log_std, value, hp):
        """Subclasses: the optimiser state (PPO: policy, log std and value; TRPO: value only)."""
        raise NotImplementedError

    def update(self, ts: OnPolicyState, hp, batch: Batch, adv, returns, key):
        """Subclasses: new state and update metrics (scalars) from one batch."""
        raise NotImplementedError

    # --- pieces ------------------------------------------------------------------------
    def net_obs(self, ts: OnPolicyState, obs):
        """What the networks see: the raw observation, or normalised and clipped to +-10."""
        if not self.config.normalize_obs:
            return obs
        m = ts.obs_moments
        mean, std = _lead(m.mean, obs.ndim), _lead(moments_std(m), obs.ndim)
        return jnp.clip((obs - mean) / std, -10.0, 10.0)

    def policy_mean(self, policy_params, ts, obs):
        """Policy mean ``mu(s)`` in the action bounds; ``obs [..., O] -> [..., A]``."""
        return self.policy_net.apply(policy_params, self.net_obs(ts, obs), self.low, self.high)

    def value(self, value_params, ts, obs):
        """``V(s)`` in scaled-reward units; ``[..., O] -> [...]``."""
        return self.value_net.apply(value_params, self.net_obs(ts, obs))

    # --- rollout -----------------------------------------------------------------------
    def rollout(self, ts: OnPolicyState, hp, prior, x0s, keys, episodes, kind=TRAIN):
        """One episode in each of ``N`` envs from ``x0s [N, S]``, ``keys [T, N]``: ``(Batch, acc)``
        (:meth:`rollout_lam` also gives the λ state after it)."""
        return self.rollout_lam(ts, hp, prior, x0s, keys, episodes, kind)[:2]

    def rollout_lam(self, ts: OnPolicyState, hp, prior, x0s, keys, episodes, kind=TRAIN):
        """:meth:`rollout` and the envs' λ state after it: ``(Batch, acc, LambdaState)``.

        ``kind`` picks the actor: TRAIN the sample mixed with the prior, PRIOR the prior alone,
        EVAL the mean mixed. A Python int is static (training); a traced one selects per step,
        so the prior and evaluation runs share one body.
        """
        env = self.env
        reward_std = moments_std(ts.reward_moments)
        es0 = jax.vmap(env.reset_to)(x0s)
        zero = jnp.zeros(x0s.shape[:1], jnp.float32)
        acc0 = jax.vmap(lambda x0: episode_lib.init(env, x0, self.region))(x0s)
        v0 = self.value(ts.value, ts, es0.obs)
        carry0 = (es0, v0, zero, jnp.ones(x0s.shape[:1], bool), acc0, ts.lam)

        def env_step(es, prev_v, prev_r, alive, acc, lam_state, key, t, episode):
            obs = es.obs
            u_prior = prior(obs)
            mean = self.policy_mean(ts.policy, ts, obs)
            noise = normal_once(key, mean.shape)
            u_rl = by_kind(kind, TRAIN, mean + jnp.exp(ts.log_std) * noise, mean)
            log_prob = gaussian_log_prob(u_rl, mean, ts.log_std)
            v = self.value(ts.value, ts, obs)
            delta = prev_r + hp.gamma * reward_std * v - reward_std * prev_v
            lam, _, lam_state = step_lambda(hp.mixing, lam_state, delta, t, episode, alive,
                                            "per_step")
            action = by_kind(kind, PRIOR, jnp.clip(u_prior, self.low, self.high),
                             jnp.clip(mix(u_rl, u_prior, lam), self.low, self.high))
            es_next = env.step(es, action)
            m = alive.astype(jnp.float32)
            acc = episode_lib.update(
                acc, env, alive=alive, t=t, reward=es_next.reward, lam=lam, td=delta,
                lam_max=hp.mixing.lam_max, adaptive=hp.mixing.adaptive, u_rl=u_rl,
                u_prior=u_prior, low=self.low, high=self.high,
                state=es.pipeline_state, action=action, next_state=es_next.pipeline_state,
                    region=self.region)
            terminated = es_next.done * (1.0 - es_next.info["truncation"])
            out = (obs, u_rl, log_prob, mean, v, es_next.reward, terminated, es_next.done, m)
            return (es_next, v, es_next.reward, alive & (es_next.done == 0), acc, lam_state), out

        def step(carry, inp):
            es, prev_v, prev_r, alive, acc, lam_state = carry
            t, key_t = inp
            return jax.vmap(env_step, in_axes=(0, 0, 0, 0, 0, 0, 0, None, 0))(
                es, prev_v, prev_r, alive, acc, lam_state, key_t, t, episodes)

        steps = jnp.arange(env.episode_steps)
        (es_last, *_, acc, lam_state), out = jax.lax.scan(step, carry0, (steps, keys))
        batch = Batch(*out, final_obs=es_last.obs)
        return batch, acc, lam_state

    def _unset_acc(self, x0s):
        acc = jax.vmap(lambda x0: episode_lib.init(self.env, x0, self.region))(x0s)
        return jax.tree.map(lambda a: jnp.full_like(a, jnp.nan), acc)

    def advantages(self, ts: OnPolicyState, hp, batch: Batch):
        """Scaled rewards -> GAE advantages and value targets ``[T, N]``; new reward moments."""
        reward_moments = ts.reward_moments
        if self.config.reward_scaling:
            reward_moments = moments_update(reward_moments, batch.reward.reshape(-1),
                                            batch.valid.reshape(-1))
            reward = jnp.clip(batch.reward / moments_std(reward_moments), -REWARD_CLIP,
                              REWARD_CLIP)
        else:
            reward = batch.reward
        final_v = self.value(ts.value, ts, batch.final_obs)
        next_values = jnp.concatenate([batch.value[1:], final_v[None]], axis=0)
        end = jnp.maximum(batch.done, 1.0 - batch.valid)
        adv, returns = gae(reward, batch.value, next_values, batch.terminated, end, hp.gamma,
                           hp.gae_lambda)
        return adv * batch.valid, returns, reward_moments

    @staticmethod
    def normalize_advantages(adv, weight):
        """Advantages standardised by ``weight``-weighted moments (padding stays 0), ``[K]``."""
        n = jnp.maximum(jnp.sum(weight), 1.0)
        mean = jnp.sum(adv * weight) / n
        std = jnp.sqrt(jnp.sum(weight * (adv - mean) ** 2) / n)
        return (adv - mean) / jnp.maximum(std, 1e-6) * weight

    @staticmethod
    def flat_samples(batch: Batch, adv, returns) -> dict:
        """The update's samples ``[T * N, ...]`` (obs, u_rl, log_prob, mean, value, ...)."""
        flat = lambda x: x.reshape((-1, *x.shape[2:]))  # noqa: E731
        return {"obs": flat(batch.obs), "u_rl": flat(batch.u_rl),
                "log_prob": flat(batch.log_prob), "mean": flat(batch.mean),
                "value": flat(batch.value), "weight": flat(batch.valid),
                "adv": flat(adv), "returns": flat(returns)}

    def minibatch_epochs(self, key, n_samples: int, epochs: int, body, carry):
        """Scan ``body(carry, idx [M])`` over shuffled minibatches for ``epochs`` passes."""
        m = self.config.minibatch_size
        n_mb = max(n_samples // m, 1)
        m = min(m, n_samples)

        def epoch(carry, k):
            perm = jax.random.permutation(k, n_samples)[: n_mb * m].reshape(n_mb, m)
            return jax.lax.scan(body, carry, perm)

        carry, out = jax.lax.scan(epoch, carry, jax.random.split(key, epochs))
        return carry, jax.tree.map(lambda x: x[-1].mean(), out)  # last epoch's mean

    # --- one iteration -----------------------------------------------------------------
    def run_iteration(self, ts: OnPolicyState, hp, prior, episodes):
        """Roll out ``N = n_envs`` episodes (indices ``episodes [N]``), then update."""
        env, T, N = self.env, self.env.episode_steps, self.config.n_envs
        key, k_reset, k_roll, k_upd = jax.random.split(ts.key, 4)
        ts = ts.replace(key=key)
        x0s = jax.vmap(env.sample_initial_state)(jax.random.split(k_reset, N))
        keys = jax.random.split(k_roll, T * N).reshape(T, N, -1)
        # TRAIN in its own body (static kind), then PRIOR and EVAL (when due) through one
        # shared traced rollout; `episodes` is unbatched, so where the loop ends is a
        # plain bound under vmap. (TRAIN in the shared loop, its batch carried through it,
        # is slower: docs/performance.md.)
        every = self.eval_every
        eval_mask = ((episodes + 1) % every == 0) if every > 0 else jnp.zeros(N, bool)
        batch, acc, lam_state = self.rollout_lam(ts, hp, prior, x0s, keys, episodes, TRAIN)
        ts = ts.replace(lam=lam_state)  # PRIOR and EVAL below start from it too (unchanged)
        unset = batched_like(self._unset_acc(x0s), x0s)
        accs = run_kinds(lambda kind: self.rollout(ts, hp, prior, x0s, keys, episodes, kind)[1],
                         unset, (PRIOR, EVAL), last=jnp.where(jnp.any(eval_mask), 2, 1))
        acc_prior = accs[PRIOR]
        prior_ret, prior_stats = acc_prior["ret"], acc_prior["stats"]
        eval_ret = jnp.where(eval_mask, accs[EVAL]["ret"], jnp.nan)

        adv, returns, reward_moments = self.advantages(ts, hp, batch)
        ts = ts.replace(reward_moments=reward_moments)
        ts, upd = self.update(ts, hp, batch, adv, returns, k_upd)
        if self.config.normalize_obs:  # after the update: rollout and update saw the same
            ts = ts.replace(obs_moments=moments_update(
                ts.obs_moments, batch.obs.reshape(-1, batch.obs.shape[-1]),
                batch.valid.reshape(-1)))
        ts = ts.replace(env_steps=ts.env_steps + jnp.sum(batch.valid).astype(jnp.int32))

        lam_mean = acc["lam"] / jnp.maximum(acc["n"], 1.0)  # [N]
        lam_probe = jnp.where(hp.mixing.adaptive, jnp.mean(lam_mean), hp.mixing.lam)
        u_probe = episode_lib.probe_actions(self.policy_mean(ts.policy, ts, self.probe_obs),
                                            prior, self.probe_obs, lam_probe, self.low,
                                            self.high)
        params = (ts.policy, ts.log_std, ts.value)
        shared = jax.vmap(lambda a, pr, ps, ev: episode_lib.finalize(
            a, prior_return=pr, prior_stats=ps, eval_return=ev,
            is_diverged=episode_lib.diverged(params, a["ret"]),
            probe_u_mix=u_probe))(acc, prior_ret, prior_stats, eval_ret)  # [N] each
        metrics = {
            **shared,
            **{k: jnp.full((N,), v, jnp.float32) for k, v in upd.items()},
            "policy_std": jnp.full((N,), jnp.mean(jnp.exp(ts.log_std)), jnp.float32),
        }
        return ts, {k: metrics[k] for k in self.metric_names}

    def run_chunk(self, ts: OnPolicyState, hp, prior, episodes, n_episodes):
        """Train over ``episodes [C]`` (a multiple of ``n_envs``); from ``n_episodes`` on, NaN."""
        N = self.config.n_envs
        if episodes.shape[0] % N:
            raise ValueError(f"{self.algo}: a chunk of {episodes.shape[0]} episodes is not a"
                             f" multiple of n_envs = {N}")
        iters = episodes.reshape(-1, N)

        def body(ts, eps):
            def skip(ts):
                return ts, {k: jnp.full((N, *self.metric_shape(k)), jnp.nan, jnp.float32)
                            for k in self.metric_names}

            return jax.lax.cond(eps[0] < n_episodes,
                                lambda ts: self.run_iteration(ts, hp, prior, eps), skip, ts)

        ts, metrics = jax.lax.scan(body, ts, iters)
        return ts, jax.tree.map(lambda x: x.reshape((-1, *x.shape[2:])), metrics)

    def train(self, key, hp, prior: Prior, n_episodes: int):
        """A whole run in one call: ``(state, metrics [n_episodes])``."""
        ts = self.init(key, hp)
        return self.run_chunk(ts, hp, prior, jnp.arange(n_episodes), n_episodes)
