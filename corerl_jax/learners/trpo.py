"""CORE-RL with TRPO (Schulman et al. 2015): a natural-gradient step under a KL bound.

``F x = grad L`` by conjugate gradient on damped Fisher-vector products, scaled to
``sqrt(2 max_kl / x'Fx)``, then a backtracking line search within ``max_kl``; ``V`` is
fitted by Adam minibatch epochs.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import struct
from jax.flatten_util import ravel_pytree

from corerl_jax import fields
from corerl_jax.learners import onpolicy
from corerl_jax.learners.onpolicy import OnPolicyLearner, gaussian_kl, gaussian_log_prob
from corerl_jax.mixing import Mixing


@struct.dataclass
class TRPOConfig:
    """TRPO's settings: the ``trpo:`` section (defaults: the reference cartpole TRPO script's)."""

    # Static sizes and choices (part of the compiled program).
    hidden: tuple = fields.static((32, 32))
    value_hidden: tuple = fields.static((64, 64))
    activation: str = fields.static("relu")  # tanh | relu
    n_envs: int = fields.static(40)
    minibatch_size: int = fields.static(64)  # value-function minibatches
    epochs: int = fields.static(5)  # value-function passes per iteration
    normalize_obs: bool = fields.static(False)
    reward_scaling: bool = fields.static(False)
    cg_iters: int = fields.static(10)
    backtrack_iters: int = fields.static(18)  # the reference TRPO's num_backtracking
    # Traced hyperparameters.
    gamma: float = 0.995
    gae_lambda: float = 0.98
    max_kl: float = 0.006
    cg_damping: float = 0.1
    backtrack_coef: float = 0.5
    vf_lr: float = 1e-3
    init_log_std: float = 0.0
    mixing: Mixing = dataclasses.field(default_factory=Mixing)

    @classmethod
    def create(cls, prefix: str = "trpo", **section) -> TRPOConfig:
        """The section checked and typed (errors name ``{prefix}.FIELD``)."""
        c = onpolicy.create(cls, prefix, section)
        for name in ("max_kl", "vf_lr", "cg_iters", "backtrack_iters"):
            fields.positive(getattr(c, name), f"{prefix}.{name}")
        fields.positive(c.cg_damping, f"{prefix}.cg_damping", allow_zero=True)
        fields.in_unit(c.backtrack_coef, f"{prefix}.backtrack_coef", open_low=True,
                       open_high=True)
        return c


def conjugate_gradient(matvec, b, iters: int, curvature: bool = False):
    """Solve ``A x = b`` for SPD ``A`` (a ``matvec``) by ``iters`` steps of CG from 0.

    A fixed count compiles to a loop; a zero residual stops the updates. With ``curvature``
    it returns ``(x, x^T A x)``, ``A x`` taken by one more pass of the same loop so
    ``matvec`` (a double backward pass) is compiled once.
    """

    def body(i, c):
        x, r, p, rr, xax = c
        last = i == iters  # the extra pass (curvature only): A x, no CG update
        ap = matvec(jnp.where(last, x, p))
        pap = jnp.vdot(p, ap)
        alpha = jnp.where(pap > 0, rr / jnp.where(pap > 0, pap, 1.0), 0.0)
        x_new = x + alpha * p
        r_new = r - alpha * ap
        rr_new = jnp.vdot(r_new, r_new)
        beta = jnp.where(rr > 0, rr_new / jnp.where(rr > 0, rr, 1.0), 0.0)
        keep = lambda old, new: jnp.where(last, old, new)  # noqa: E731
        return (keep(x, x_new), keep(r, r_new), keep(p, r_new + beta * p), keep(rr, rr_new),
                jnp.where(last, jnp.vdot(x, ap), xax))

    x0 = jnp.zeros_like(b)
    start = (x0, b, b, jnp.vdot(b, b), jnp.zeros((), b.dtype))
    x, *_, xax = jax.lax.fori_loop(0, iters + int(curvature), body, start)
    return (x, xax) if curvature else x


def line_search(surrogate, kl, theta_old, full_step, max_kl, coef, iters: int):
    """First of ``theta_old + coef^k full_step`` (k < iters) that improves and keeps KL.

    Candidates are evaluated at once (vmap). Returns ``(theta, accepted fraction, gain,
    kl)``; gain and kl are 0 when none is accepted (the parameters stay).
    """
    fracs = coef ** jnp.arange(iters, dtype=jnp.float32)
    cands = theta_old[None] + fracs[:, None] * full_step[None]
    base = surrogate(theta_old)
    improve = jax.vmap(surrogate)(cands) - base
    kls = jax.vmap(kl)(cands)
    ok = (improve > 0) & (kls <= max_kl) & jnp.isfinite(improve)
    first = jnp.argmax(ok)
    found = jnp.any(ok)
    return (jnp.where(found, cands[first], theta_old), jnp.where(found, fracs[first], 0.0),
            jnp.where(found, improve[first], 0.0), jnp.where(found, kls[first], 0.0))


class TRPO(OnPolicyLearner):
    """TRPO for one env with static sizes; pure, vmappable methods."""

    algo = "trpo"
    update_metric_names = ("surrogate_gain", "approx_kl", "step_frac")

    def init_optimizer(self, policy, log_std, value, hp):
        """Adam state of the value function only."""
        return optax.adam(hp.vf_lr).init(value)

    def policy_step(self, ts, hp, data):
        """The natural-gradient step of the policy mean and log std on the whole batch."""
        theta0, unravel = ravel_pytree((ts.policy, ts.log_std))
        w = data["weight"]
        n = jnp.maximum(jnp.sum(w), 1.0)
        old_mean, old_log_std = data["mean"], ts.log_std

        def dist(theta):
            policy, log_std = unravel(theta)
            return self.policy_mean(policy, ts, data["obs"]), log_std

        def surrogate(theta):
            mean, log_std = dist(theta)
            ratio = jnp.exp(gaussian_log_prob(data["u_rl"], mean, log_std) - data["log_prob"])
            return jnp.sum(ratio * data["adv"] * w) / n

        def kl(theta):
            mean, log_std = dist(theta)
            return jnp.sum(gaussian_kl(old_mean, old_log_std, mean, log_std) * w) / n

        g = jax.grad(surrogate)(theta0)
        kl_grad = jax.grad(kl)

        def fvp(v):
            return jax.jvp(kl_grad, (theta0,), (v,))[1] + hp.cg_damping * v

        x, xfx = conjugate_gradient(fvp, g, self.config.cg_iters, curvature=True)
        full_step = jnp.sqrt(2.0 * hp.max_kl / jnp.maximum(xfx, 1e-12)) * x
        theta, frac, gain, kl_new = line_search(surrogate, kl, theta0, full_step, hp.max_kl,
                                                hp.backtrack_coef, self.config.backtrack_iters)
        policy, log_std = unravel(theta)
        return policy, log_std, {"surrogate_gain": gain, "approx_kl": kl_new, "step_frac": frac}

    def update(self, ts, hp, batch, adv, returns, key):
        """A natural-gradient policy step, then ``epochs`` Adam passes fitting ``V``."""
        data = self.flat_samples(batch, adv, returns)
        data["adv"] = self.normalize_advantages(data["adv"], data["weight"])
        policy, log_std, info = self.policy_step(ts, hp, data)
        tx = optax.adam(hp.vf_lr)

        def value_loss(value, mb):
            v = self.value(value, ts, mb["obs"])
            n = jnp.maximum(jnp.sum(mb["weight"]), 1.0)
            return 0.5 * jnp.sum(mb["weight"] * (v - mb["returns"]) ** 2) / n

        def body(carry, idx):
            value, opt = carry
            mb = jax.tree.map(lambda x: x[idx], data)
            loss, grads = jax.value_and_grad(value_loss)(value, mb)
            upd, opt = tx.update(grads, opt, value)
            return (optax.apply_updates(value, upd), opt), {"value_loss": loss}

        (value, opt), parts = self.minibatch_epochs(key, data["obs"].shape[0],
                                                    self.config.epochs, body, (ts.value, ts.opt))
        ts = ts.replace(policy=policy, log_std=log_std, value=value, opt=opt)
        metrics = {"value_loss": parts["value_loss"],
                   "value_mean": jnp.sum(data["value"] * data["weight"])
                   / jnp.maximum(jnp.sum(data["weight"]), 1.0), **info}
        return ts, metrics
