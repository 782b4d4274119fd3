"""The paper's continuous cartpole (CORE-RL appendix E) as pure JAX functions.

Gym's CartPole equations integrated with explicit Euler (tau = 0.02 s), a continuous
force clipped to +-10 N, 100-step episodes that never terminate on angle (the end of an
episode is a *truncation*), reward ``-100|theta| - 2 x^2`` and initial
``theta ~ U(-0.5, 0.5)``, ``x, x_dot, theta_dot ~ U(-0.01, 0.01)``.

State vector ``s = [x, x_dot, theta, theta_dot]`` (m, m/s, rad, rad/s); the observation
is the state itself, and the action is the force on the cart in newtons, shape ``[1]``.

Physical constants live in :class:`Params`, primitive constants only: derived
quantities (total mass, pole mass-length) are computed inside :func:`dynamics`, so the
true system and a prior's crude model are the same code with different parameters, and
``Params`` can be vmapped (e.g. over pole masses).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from envs_jax.base import PureEnv, computed_once

OBS_SIZE = 4
ACTION_SIZE = 1
EPISODE_STEPS = 100
# Names of the per-step quantities whose maximum over an episode the learners report
# (``max_<name>`` columns of results.csv), see :func:`deviation_metrics`.
DEVIATION_METRICS = ("abs_theta", "abs_x", "state_norm")


@struct.dataclass
class Params:
    """Physical constants of the cartpole (defaults: the true system of the paper)."""

    gravity: float = 9.8  # m/s^2
    masscart: float = 1.0  # kg
    masspole: float = 0.1  # kg
    length: float = 0.5  # m, HALF the pole length (gym convention)
    force_mag: float = 10.0  # N, force saturation
    tau: float = 0.02  # s, Euler step


PARAM_NAMES = tuple(f.name for f in dataclasses.fields(Params))


def make_params(**overrides: float) -> Params:
    """``Params`` with some fields replaced; unknown names and bad values are errors."""
    unknown = sorted(set(overrides) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(
            f"cartpole: unknown parameter(s) {unknown}; expected some of {list(PARAM_NAMES)}"
        )
    for name, value in overrides.items():
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(
                f"cartpole: parameter {name!r} must be a number, got {value!r}"
            ) from None
        if not jnp.isfinite(v) or (v <= 0 and name != "gravity"):
            raise ValueError(f"cartpole: parameter {name!r} must be finite and > 0, got {v}")
    return Params(**{k: float(v) for k, v in overrides.items()})


def continuous_dynamics(params: Params, s: jax.Array, force: jax.Array) -> jax.Array:
    """Time derivative ``ds/dt`` of the cartpole, shape ``[4]``, for an UNclipped force."""
    _, x_dot, theta, theta_dot = s[0], s[1], s[2], s[3]
    total_mass = params.masspole + params.masscart
    polemass_length = params.masspole * params.length
    sin_t, cos_t = jnp.sin(theta), jnp.cos(theta)
    temp = (force + polemass_length * theta_dot**2 * sin_t) / total_mass
    theta_acc = (params.gravity * sin_t - cos_t * temp) / (
        params.length * (4.0 / 3.0 - params.masspole * cos_t**2 / total_mass)
    )
    x_acc = temp - polemass_length * theta_acc * cos_t / total_mass
    return jnp.stack([x_dot, x_acc, theta_dot, theta_acc])


def dynamics(params: Params, x: jax.Array, u: jax.Array) -> jax.Array:
    """One explicit-Euler step ``x_next = x + tau * f(x, clip(u))``.

    Args:
      params: physical constants.
      x: state ``[x, x_dot, theta, theta_dot]``, shape ``[4]``.
      u: force in newtons, shape ``[1]`` or ``[]``; clipped to ``+-params.force_mag``.

    Returns:
      The next state, shape ``[4]``.
    """
    force = jnp.clip(jnp.reshape(u, ()), -params.force_mag, params.force_mag)
    return x + params.tau * continuous_dynamics(params, x, force)


def reward(x: jax.Array) -> jax.Array:
    """The paper's reward ``-100|theta| - 2 x^2`` of a state ``[4]`` (scalar)."""
    return -100.0 * jnp.abs(x[2]) - 2.0 * x[0] ** 2


def sample_initial_state(key: jax.Array) -> jax.Array:
    """``theta ~ U(-0.5, 0.5)``, the other three ``~ U(-0.01, 0.01)``; shape ``[4]``."""
    low = jnp.array([-0.01, -0.01, -0.5, -0.01])
    return computed_once(jax.random.uniform(key, (4,), minval=low, maxval=-low))


def deviation_metrics(x: jax.Array) -> dict[str, jax.Array]:
    """Per-step deviations from the upright equilibrium (their episode maxima are reported)."""
    return {"abs_theta": jnp.abs(x[2]), "abs_x": jnp.abs(x[0]), "state_norm": jnp.linalg.norm(x)}


@jax.jit
def linearize(params: Params) -> tuple[jax.Array, jax.Array]:
    """Discrete-time linear model ``x_next ~ A x + B u`` at the upright equilibrium.

    Computed with ``jax.jacfwd`` of :func:`dynamics` at ``x = 0, u = 0`` (the clip is
    inactive there), so it is the single source of (A, B) for the priors and the
    stability analysis. Returns ``A [4, 4]`` and ``B [4, 1]``. Jitted, because run op by op
    the Jacobians compile some 70 tiny programs at every set-up (the same A and B, bit for
    bit, for the true and the crude parameters).
    """
    x0 = jnp.zeros(OBS_SIZE)
    u0 = jnp.zeros(ACTION_SIZE)
    A = jax.jacfwd(dynamics, argnums=1)(params, x0, u0)
    B = jax.jacfwd(dynamics, argnums=2)(params, x0, u0)
    return A, B


class CartPoleEnv(PureEnv):
    """brax ``Env`` of the paper's cartpole; ``CartPoleEnv(**param_overrides)``."""

    name = "cartpole"
    obs_size = OBS_SIZE
    act_size = ACTION_SIZE
    episode_steps = EPISODE_STEPS

    def __init__(self, params: Params | None = None, **overrides: float):
        if params is not None and overrides:
            raise ValueError("cartpole: pass either params or keyword overrides, not both")
        super().__init__(params if params is not None else make_params(**overrides))

    def sample_initial_state(self, key):
        """:func:`sample_initial_state`: ``key -> x0 [4]``."""
        return sample_initial_state(key)

    def next_state(self, x, u):
        """:func:`dynamics`: ``x [4], u [1] -> x_next [4]``."""
        return dynamics(self.params, x, u)

    def reward(self, x, u, x_next):
        """:func:`reward` of ``x_next [4]`` (scalar); ``x`` and ``u`` are unused."""
        return reward(x_next)

    def deviation_metrics(self, x):
        """:func:`deviation_metrics` of ``x [4]`` (scalars)."""
        return deviation_metrics(x)

    @property
    def action_low(self):
        """Lowest force ``[1]``, ``-params.force_mag`` (N)."""
        return -jnp.full((ACTION_SIZE,), self.params.force_mag)

    @property
    def action_high(self):
        """Highest force ``[1]``, ``params.force_mag`` (N)."""
        return jnp.full((ACTION_SIZE,), self.params.force_mag)
