"""Reload an exported run as a jitted deterministic CORE-RL policy (:class:`Policy`).

The structures (learner state, hyper-parameters, prior) are rebuilt from the exported
config by the sweep's own builders; the numbers are the file's. The action is the
learner's step of :mod:`corerl_jax.policies.step`, the one the sweep's evaluation takes.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from corerl_jax.policies import step as step_lib
from corerl_jax.sweep.export import POLICIES_FILE, find_run, read_meta, strip


class Policy:
    """One run's deterministic CORE-RL policy: ``policy(obs) -> action`` (jitted).

    ``clip(mix(u_rl(obs), prior(obs), lam_t))`` with the learner's deterministic action
    (DDPG, TD3: the actor; SAC: tanh of the mean; PPO, TRPO: the mean). A fixed λ (or an
    adaptive one held for the episode, ``lam_schedule: episode_mean``) makes it a pure
    function of ``obs`` (:attr:`stateless`, :meth:`act`). A per-step adaptive λ follows
    the previous step's TD error, as in the sweep's evaluation: call :meth:`reset` at an
    episode's start and pass each step the previous step's ``reward``.
    """

    def __init__(self, agent, ts, hp, prior, episode: int, record: dict, lam_schedule: str):
        self.agent, self.record = agent, record
        self.variant, self.seed = record["variant"], record["seed"]
        self.lam = record["lam"]  # None: adaptive
        self.stateless = record["lam_mode"] != "adaptive" or lam_schedule == "episode_mean"
        self._args = (ts, hp, prior, jnp.int32(episode))
        self._step = jax.jit(partial(step_lib.step_fn(agent), agent))
        self._carry0 = step_lib.initial_carry(agent, ts)
        self.carry = self._carry0

    def step(self, carry, obs, reward=0.0):
        """The pure step ``(carry, obs, reward) -> (carry, action)`` (jitted)."""
        return self._step(*self._args, carry, jnp.asarray(obs, jnp.float32),
                          jnp.float32(reward))

    def act(self, obs):
        """The action at ``obs`` from an episode's start (all of a stateless policy)."""
        return self.step(self._carry0, obs)[1]

    def reset(self) -> None:
        """Start an episode (the adaptive λ's carry back to its initial value)."""
        self.carry = self._carry0

    def __call__(self, obs, reward=0.0):
        if self.stateless:
            return self.act(obs)
        self.carry, u = self.step(self.carry, obs, reward)
        return u

    def __repr__(self):
        lam = "adaptive" if self.lam is None else f"lam={self.lam:g}"
        return f"Policy({self.agent.__class__.__name__}, {self.variant!r}, seed {self.seed}, {lam})"


def _row(tree, i: int):
    return jax.tree.map(lambda x: np.asarray(x)[i], tree)


def _fill(template, stored):
    """``template``'s structure with ``stored``'s arrays, dtypes checked."""
    out = serialization.from_state_dict(template, stored)
    return jax.tree.map(lambda t, x: jnp.asarray(x, t.dtype), template, out)


class Export:
    """The exported runs of an output folder; :meth:`policy` builds one."""

    def __init__(self, out_dir: str | Path):
        from corerl_jax import config as config_lib

        self.out_dir = Path(out_dir)
        self.meta = read_meta(self.out_dir)
        self.cfg = config_lib.from_dict(self.meta["config"])
        self._built = None
        self._arrays = None

    def _build(self):
        from corerl_jax import grid as grid_lib
        from corerl_jax.sweep.build import make_agent, make_env, make_prior, make_priors

        if self._built is None:
            cfg = self.cfg
            env = make_env(cfg)
            points = grid_lib.axis_points(cfg)
            priors = make_priors(cfg, env, points)
            prior = priors[0] if priors is not None else make_prior(cfg, env)
            agent = make_agent(cfg, env)
            hp = grid_lib.hparams(cfg, grid_lib.variants(cfg))
            self._built = (agent, hp, prior)
        if self._arrays is None:
            self._arrays = serialization.msgpack_restore(
                (self.out_dir / POLICIES_FILE).read_bytes())
        return self._built

    def policy(self, variant: str, seed: int, point: int | None = None) -> Policy:
        """The :class:`Policy` of run ``(variant, seed)``; ValueError naming what exists."""
        rec = find_run(self.meta, variant, seed, point, where=f"{self.out_dir}: ")
        agent, hp_all, prior_t = self._build()
        i = rec["index"]
        hp_t = _row(hp_all, i)
        ts_t = strip(jax.eval_shape(agent.init, jax.random.PRNGKey(0), hp_t))
        arrays = self._arrays
        ts = _fill(ts_t, _row(arrays["state"], i))
        hp = _fill(hp_t, _row(arrays["hp"], i))
        prior = _fill(prior_t, _row(arrays["prior"], i))
        return Policy(agent, ts, hp, prior, self.meta["episode"], rec,
                      self.meta["lam_schedule"])
