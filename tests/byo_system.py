"""A system and a prior written OUTSIDE the package, as a user would (tests/test_extending.py).

A torque-driven inverted pendulum, ``theta'' = (g / l) sin(theta) - b theta' + u / (m l^2)``
(explicit Euler, 0.05 s), torque clipped to ``+-max_torque``; reward
``-(theta^2 + 0.1 theta'^2)``; terminal when ``|theta| > 1``; 40-step episodes from
``theta ~ U(-0.3, 0.3)``, ``theta' ~ U(-0.1, 0.1)``. Its prior is a PD law
(:class:`PDPrior`, a ``flax.struct`` pytree) built by :func:`make_prior`. A config names
them as ``env.name: tests.byo_system:TorquePendulum`` and
``prior.kind: tests.byo_system:make_prior``; the rest of this module is deliberately
broken objects for the validation tests.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from envs_jax.base import PureEnv


@struct.dataclass
class Params:
    """Physical constants (the true system); ``mass``/``length`` are what a crude model gets
    wrong (``corerl_jax.priors.from_sim.crude_env`` scales fields by these names)."""

    mass: float = 1.0  # kg
    length: float = 1.0  # m
    gravity: float = 9.8
    damping: float = 0.1  # 1/s
    max_torque: float = 5.0  # N m
    dt: float = 0.05  # s


def dynamics(p: Params, x: jax.Array, u: jax.Array) -> jax.Array:
    """One Euler step of ``x = [theta, theta_dot]`` under the clipped torque ``u [1]``."""
    torque = jnp.clip(u[0], -p.max_torque, p.max_torque)
    acc = p.gravity / p.length * jnp.sin(x[0]) - p.damping * x[1] + torque / (
        p.mass * p.length**2)
    return x + p.dt * jnp.stack([x[1], acc])


class TorquePendulum(PureEnv):
    """The user's env: ``TorquePendulum(mass=..., length=...)`` overrides the true system."""

    name = "torque_pendulum"
    obs_size = 2
    act_size = 1
    episode_steps = 40

    def __init__(self, params: Params | None = None, **overrides: float):
        super().__init__(params if params is not None else Params(**overrides))

    def sample_initial_state(self, key):
        """``[theta, theta_dot]`` uniform in ``[-0.3, 0.3] x [-0.1, 0.1]``."""
        return jax.random.uniform(key, (2,), minval=jnp.array([-0.3, -0.1]),
                                  maxval=jnp.array([0.3, 0.1]))

    def next_state(self, x, u):
        """:func:`dynamics`."""
        return dynamics(self.params, x, u)

    def reward(self, x, u, x_next):
        """``-(theta^2 + 0.1 theta_dot^2)`` of ``x_next``."""
        return -(x_next[0] ** 2 + 0.1 * x_next[1] ** 2)

    def terminated(self, x_next):
        """Fallen: ``|theta| > 1``."""
        return (jnp.abs(x_next[0]) > 1.0).astype(jnp.float32)

    def deviation_metrics(self, x):
        """``abs_theta`` (episode maxima reported as ``max_abs_theta``)."""
        return {"abs_theta": jnp.abs(x[0])}

    @property
    def action_low(self):
        """``-max_torque``."""
        return -jnp.full((1,), self.params.max_torque)

    @property
    def action_high(self):
        """``+max_torque``."""
        return jnp.full((1,), self.params.max_torque)


@struct.dataclass
class PDPrior:
    """``u = clip(-kp theta - kd theta_dot, +-u_max)``; float leaves, so it is data."""

    kp: jax.Array
    kd: jax.Array
    u_max: jax.Array

    def __call__(self, obs):
        return jnp.clip(-self.kp * obs[:1] - self.kd * obs[1:2], -self.u_max, self.u_max)


def make_prior(env: TorquePendulum, options: dict) -> PDPrior:
    """Factory of ``prior.kind: tests.byo_system:make_prior`` (options ``kp``, ``kd``)."""
    unknown = sorted(set(options) - {"kp", "kd"})
    if unknown:
        raise ValueError(f"prior.options: unknown option(s) {unknown}; expected kp, kd")
    return PDPrior(kp=jnp.float32(options.get("kp", 20.0)),
                   kd=jnp.float32(options.get("kd", 5.0)),
                   u_max=jnp.float32(env.params.max_torque))


# --- broken objects (each must be a one-line config error) ------------------------------
class NotAnEnv:
    """Has the right name but is not a PureEnv."""


def closure_prior(env, options):
    """Returns a plain function: not a pytree of arrays (it could not be a sweep argument)."""
    return lambda obs: -obs[:1]


def wrong_shape_prior(env, options):
    """A valid pytree whose action has the wrong shape ([2] for a [1] action)."""
    return PDPrior(kp=jnp.ones(2), kd=jnp.ones(2), u_max=jnp.float32(1.0))


NOT_CALLABLE = 3.0


class ColumnStateEnv(TorquePendulum):
    """``next_state`` returns a column ``[2, 1]`` instead of the state ``[2]``."""

    def next_state(self, x, u):
        return dynamics(self.params, x, u)[:, None]


class PythonIfEnv(TorquePendulum):
    """``terminated`` branches in Python on a traced value (not jittable)."""

    def terminated(self, x_next):
        if jnp.abs(x_next[0]) > 1.0:
            return jnp.float32(1.0)
        return jnp.float32(0.0)


class VectorRewardEnv(TorquePendulum):
    """``reward`` returns ``[2]``, not a scalar."""

    def reward(self, x, u, x_next):
        return -(x_next**2)


class NaNStepEnv(TorquePendulum):
    """``next_state`` is NaN once ``theta`` leaves ``[-nan_above, nan_above]`` (default:
    always, so every run diverges); finite shapes, so only the run can tell."""

    nan_above = -1.0

    def next_state(self, x, u):
        x_next = dynamics(self.params, x, u)
        return jnp.where(jnp.abs(x_next[0]) > self.nan_above, jnp.nan, x_next)


class NaNBeyondHalfEnv(NaNStepEnv):
    """NaN only beyond ``|theta| > 0.5``: the prior never gets there, a lambda = 0 learner
    may."""

    nan_above = 0.5


class NaNAwayEnv(NaNStepEnv):
    """NaN beyond ``|theta| > 0.25``: finite at the equilibrium, not from every start of
    its own initial distribution (``|theta| <= 0.3``)."""

    nan_above = 0.25
