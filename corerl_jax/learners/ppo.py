"""CORE-RL with PPO (Schulman et al. 2017): clipped surrogate on the raw policy sample.

Adds the loss and the minibatch epochs to :mod:`corerl_jax.learners.onpolicy`. One Adam
trains mean, log std and value jointly on
``-surrogate + vf_coef * value_loss - ent_coef * entropy``.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
import optax
from flax import struct

from corerl_jax import fields
from corerl_jax.learners import onpolicy
from corerl_jax.learners.onpolicy import OnPolicyLearner, gaussian_entropy, gaussian_log_prob
from corerl_jax.mixing import Mixing


@struct.dataclass
class PPOConfig:
    """PPO's settings: the ``ppo:`` section (defaults: the reference cartpole PPO script's)."""

    # Static sizes and choices (part of the compiled program).
    hidden: tuple = fields.static((64, 64))  # policy mean network
    value_hidden: tuple = fields.static((64, 64))
    activation: str = fields.static("tanh")  # tanh | relu
    # episodes per update: 40 x 100 steps = the reference's 4000-step batch
    n_envs: int = fields.static(40)
    minibatch_size: int = fields.static(32)
    epochs: int = fields.static(10)  # passes over the batch
    # the networks see running-normalised states; the prior never
    normalize_obs: bool = fields.static(False)
    reward_scaling: bool = fields.static(True)  # rewards / running std, clipped to +-10
    # clip the value loss around the behaviour values by clip_eps
    clip_value: bool = fields.static(True)
    # Traced hyperparameters.
    lr: float = 1e-3
    gamma: float = 0.98
    gae_lambda: float = 0.95
    clip_eps: float = 0.1
    vf_coef: float = 1.0
    ent_coef: float = 0.0
    init_log_std: float = 0.0  # initial log std of the policy, in action units
    max_grad_norm: float = 0.0  # 0: no gradient clipping
    mixing: Mixing = dataclasses.field(default_factory=Mixing)
    # traced fields whose feature the learner compiles out where the struct it is built
    # on holds 0 (see PPO.__init__)
    ZERO_COMPILES_OUT: ClassVar[tuple[str, ...]] = ("max_grad_norm",)

    @classmethod
    def create(cls, prefix: str = "ppo", **section) -> PPOConfig:
        """The section checked and typed (errors name ``{prefix}.FIELD``)."""
        c = onpolicy.create(cls, prefix, section)
        for name in ("lr", "clip_eps"):
            fields.positive(getattr(c, name), f"{prefix}.{name}")
        for name in ("vf_coef", "ent_coef", "max_grad_norm"):
            fields.positive(getattr(c, name), f"{prefix}.{name}", allow_zero=True)
        return c


def ppo_loss(log_prob_new, log_prob_old, adv, value_new, value_old, returns, weight, log_std,
             clip_eps, vf_coef, ent_coef, clip_value: bool):
    """PPO's loss on a minibatch ``[M]`` and its parts.

    ``-min(ratio A, clip(ratio, 1 +- eps) A)`` with the ratio of RAW-sample
    log-probabilities, plus the (optionally clipped) value loss, minus the entropy bonus;
    means weighted by ``weight``.
    """
    n = jnp.maximum(jnp.sum(weight), 1.0)
    wmean = lambda x: jnp.sum(x * weight) / n  # noqa: E731
    ratio = jnp.exp(log_prob_new - log_prob_old)
    surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * adv)
    policy_loss = -wmean(surrogate)
    v_loss = (value_new - returns) ** 2
    if clip_value:
        v_clipped = value_old + jnp.clip(value_new - value_old, -clip_eps, clip_eps)
        v_loss = jnp.maximum(v_loss, (v_clipped - returns) ** 2)
    value_loss = 0.5 * wmean(v_loss)
    entropy = gaussian_entropy(log_std)
    total = policy_loss + vf_coef * value_loss - ent_coef * entropy
    parts = {"policy_loss": policy_loss, "value_loss": value_loss,
             "approx_kl": wmean((ratio - 1.0) - jnp.log(ratio)),
             "clip_frac": wmean((jnp.abs(ratio - 1.0) > clip_eps).astype(jnp.float32))}
    return total, parts


class PPO(OnPolicyLearner):
    """PPO for one env with static sizes; pure, vmappable methods."""

    algo = "ppo"
    update_metric_names = ("policy_loss", "approx_kl", "clip_frac")

    def __init__(self, env, config: PPOConfig, **kw):
        """Clipping is compiled in only where ``max_grad_norm > 0`` (at 0 it would only cost)."""
        super().__init__(env, config, **kw)
        self.clips_gradients = config.max_grad_norm > 0

    def optimizer(self, hp: PPOConfig):
        """Adam at ``hp.lr`` after global-norm clipping at ``hp.max_grad_norm`` (0: none).

        Without clipping compiled in, a run whose ``hp`` asks for it gets a NaN step and is
        reported diverged, never silently unclipped.
        """
        if self.clips_gradients:
            clip = optax.clip_by_global_norm(jnp.where(hp.max_grad_norm > 0, hp.max_grad_norm,
                                                       jnp.inf))
            lr = hp.lr
        else:
            clip, lr = optax.identity(), jnp.where(hp.max_grad_norm > 0, jnp.nan, hp.lr)
        return optax.chain(clip, optax.adam(lr))

    def init_optimizer(self, policy, log_std, value, hp):
        """The joint optimiser's state."""
        return self.optimizer(hp).init((policy, log_std, value))

    def minibatch_loss(self, params, ts, hp, mb):
        """:func:`ppo_loss` ``(total [], parts)`` on a minibatch of :meth:`flat_samples` rows."""
        policy, log_std, value = params
        mean = self.policy_mean(policy, ts, mb["obs"])
        log_prob = gaussian_log_prob(mb["u_rl"], mean, log_std)
        v = self.value(value, ts, mb["obs"])
        return ppo_loss(log_prob, mb["log_prob"], mb["adv"], v, mb["value"], mb["returns"],
                        mb["weight"], log_std, hp.clip_eps, hp.vf_coef, hp.ent_coef,
                        self.config.clip_value)

    def update(self, ts, hp, batch, adv, returns, key):
        """``epochs`` passes of Adam minibatch steps: ``(state, scalar metrics)``."""
        data = self.flat_samples(batch, adv, returns)
        data["adv"] = self.normalize_advantages(data["adv"], data["weight"])
        tx = self.optimizer(hp)

        def body(carry, idx):
            params, opt = carry
            mb = jax.tree.map(lambda x: x[idx], data)
            (_, parts), grads = jax.value_and_grad(self.minibatch_loss, has_aux=True)(
                params, ts, hp, mb)
            upd, opt = tx.update(grads, opt, params)
            return (optax.apply_updates(params, upd), opt), parts

        carry0 = ((ts.policy, ts.log_std, ts.value), ts.opt)
        ((policy, log_std, value), opt), parts = self.minibatch_epochs(
            key, data["obs"].shape[0], self.config.epochs, body, carry0)
        ts = ts.replace(policy=policy, log_std=log_std, value=value, opt=opt)
        metrics = {"value_loss": parts["value_loss"],
                   "value_mean": jnp.sum(data["value"] * data["weight"])
                   / jnp.maximum(jnp.sum(data["weight"]), 1.0),
                   "policy_loss": parts["policy_loss"], "approx_kl": parts["approx_kl"],
                   "clip_frac": parts["clip_frac"]}
        return ts, metrics
