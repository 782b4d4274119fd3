"""One deterministic CORE-RL step of a trained run, as the sweep's evaluation takes it.

The sweep's EVAL rollout (``OffPolicy._rollout``, ``OnPolicyLearner.rollout_lam`` with the
EVAL kind) mixes the learner's deterministic action with the prior at the λ of
:func:`corerl_jax.mixing.step_lambda`. A fixed λ is a constant; an adaptive λ reads the
previous step's TD error (the learner's value of the previous and this observation, the
previous reward), so an exported adaptive policy carries ``(previous obs, t, λ state)``
from step to step. These steps call the learner's own functions, not copies of them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from corerl_jax.mixing import mix, step_lambda


@struct.dataclass
class Carry:
    """What a policy carries between steps: the previous observation (off-policy) or its
    value (on-policy) in ``prev``, the step index ``t`` and the run's λ state."""

    prev: jax.Array
    t: jax.Array
    lam: object


def is_on_policy(agent) -> bool:
    """PPO and TRPO (a Gaussian mean and a value net), not DDPG, TD3 or SAC."""
    return hasattr(agent, "policy_mean")


def initial_carry(agent, ts) -> Carry:
    """The carry before an episode's first step (its ``prev`` is replaced at ``t == 0``)."""
    lam = ts.lam
    if is_on_policy(agent):  # one λ state per env of the batch: the first env's
        lam = jax.tree.map(lambda x: x[0], lam)
        prev = jnp.zeros((), jnp.float32)
    else:
        prev = jnp.zeros(agent.env.observation_size, jnp.float32)
    return Carry(prev, jnp.zeros((), jnp.int32), lam)


def off_policy_step(agent, ts, hp, prior, episode, carry: Carry, obs, reward):
    """DDPG, TD3, SAC: ``(carry, clip(mix(policy(obs), prior(obs), lam_t)))``, ``reward``
    being the previous step's (unused at ``t == 0``); the action of ``agent.act`` with
    ``explore=False``, the call the EVAL rollout makes."""
    first = carry.t == 0
    prev_obs = jnp.where(first, obs, carry.prev)
    prev_r = jnp.where(first, 0.0, reward).astype(jnp.float32)
    a = agent.act(ts.replace(lam=carry.lam), hp, prior, obs, prev_obs, prev_r,
                  agent.idle_noise(ts), carry.t, episode, jax.random.PRNGKey(0),
                  explore=False, alive=True)
    return Carry(obs, carry.t + 1, a.lam_state), a.mixed


def on_policy_step(agent, ts, hp, prior, episode, carry: Carry, obs, reward):
    """PPO, TRPO: the mean ``mu(s)`` mixed as the EVAL rollout does (the TD error of ``V``
    in reward units, ``V(s_0)`` as the previous value at ``t == 0``)."""
    from corerl_jax.learners.onpolicy import moments_std

    reward_std = moments_std(ts.reward_moments)
    mean = agent.policy_mean(ts.policy, ts, obs)
    v = agent.value(ts.value, ts, obs)
    first = carry.t == 0
    prev_v = jnp.where(first, v, carry.prev)
    prev_r = jnp.where(first, 0.0, reward).astype(jnp.float32)
    delta = prev_r + hp.gamma * reward_std * v - reward_std * prev_v
    lam, _, lam_state = step_lambda(hp.mixing, carry.lam, delta, carry.t, episode, True,
                                    "per_step")
    action = jnp.clip(mix(mean, prior(obs), lam), agent.low, agent.high)
    return Carry(v, carry.t + 1, lam_state), action


def step_fn(agent):
    """The learner's step: ``(ts, hp, prior, episode, carry, obs, reward) -> (carry, u)``."""
    return on_policy_step if is_on_policy(agent) else off_policy_step
