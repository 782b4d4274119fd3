"""Energy swing-up + LQR switching prior for a torque-limited pendulum (Playground's).

The torque is a fifth of ``m g l``, so only a swing-up reaches the top: pump
``E = I w^2 / 2 + m g l cos(angle)`` towards ``m g l``, then near the top the LQR law of
:func:`~corerl_jax.priors.from_sim.synthesize`. The target energy scales as
``1 / (1 + model_error)``, hence the default 0.1 (benchmarks/reports/playground_tasks.md).
"""

from __future__ import annotations

import dataclasses
import math
import sys

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from corerl_jax.priors import from_sim

OPTIONS = ("model_error", "energy_gain", "switch_angle", "state_weight", "control_weight",
           "check_states", "horizon", "seed", "require_stable")
UPRIGHT_COS = 0.99  # "upright at the end": cos(angle) above this (8.1 degrees) ...
UPRIGHT_RATE = 0.1  # ... and |rate| below this (rad/s)


@struct.dataclass
class EnergyLQRPrior:
    """Energy pumping far from the top, the LQR law near it (observation ``[sin, cos, rate]``).

    Float32 ``K [1, 3]``, ``obs0 [3]``, ``u0 [1]``, ``low``/``high [1]``; ``inertia``,
    ``mgl``, ``energy_gain`` and ``switch_cos`` (LQR where ``cos(angle) > switch_cos``) ``[]``.
    """

    K: jax.Array
    obs0: jax.Array
    u0: jax.Array
    low: jax.Array
    high: jax.Array
    inertia: jax.Array
    mgl: jax.Array
    energy_gain: jax.Array
    switch_cos: jax.Array

    def __call__(self, obs: jax.Array) -> jax.Array:
        cos, rate = obs[1], obs[2]
        energy = 0.5 * self.inertia * rate**2 + self.mgl * cos
        pump = self.energy_gain * (self.mgl - energy) * rate
        lqr = self.u0 + jnp.matmul(self.K, obs - self.obs0,
                                   precision=jax.lax.Precision.HIGHEST)  # no TF32
        u = jnp.where(cos > self.switch_cos, lqr, pump * jnp.ones_like(self.u0))
        return jnp.clip(u, self.low, self.high)


@dataclasses.dataclass(frozen=True)
class SwingUpReport:
    """The prior alone on the TRUE pendulum from the task's initial states."""

    n_states: int
    n_upright: int  # cos(angle) > UPRIGHT_COS and |rate| < UPRIGHT_RATE at the horizon
    horizon: int
    mean_return: float  # over the first episode (episode_steps)

    @property
    def ok(self) -> bool:
        """Every initial state ends upright and at rest."""
        return self.n_upright == self.n_states

    def summary(self) -> str:
        """One line for a config's log."""
        verdict = "swings up and stabilizes" if self.ok else "does NOT swing up"
        return (f"{verdict} the true pendulum: {self.n_upright}/{self.n_states} initial states"
                f" upright and at rest after {self.horizon} steps; prior return"
                f" {self.mean_return:.1f}")


def _pendulum_constants(model) -> tuple[float, float]:
    """``(I about the hinge, m g l)`` of an MJX pendulum model."""
    body = 1
    m = float(model.body_mass[body])
    d = float(np.linalg.norm(np.asarray(model.body_ipos[body])))
    g = float(np.linalg.norm(np.asarray(model.opt.gravity)))
    inertia = float(np.asarray(model.body_inertia[body]).max()) + m * d**2
    return inertia, m * g * d


DEFAULT_MODEL_ERROR = 0.1


def design(env, *, model_error: float = DEFAULT_MODEL_ERROR, energy_gain: float = 5.0,
           switch_angle: float = 0.5, state_weight=None, control_weight: float = 1.0,
           check_states: int = from_sim.CHECK_STATES, horizon: int | None = None,
           seed: int = 0) -> tuple[EnergyLQRPrior, SwingUpReport]:
    """The switching prior from a crude model of ``env``, and its check on ``env`` itself."""
    if getattr(env, "task", None) != "PendulumSwingup":
        raise ValueError(f"prior pendulum_energy_lqr: only for playground_pendulum_swingup,"
                         f" got env {getattr(env, 'name', env)!r}")
    for name, v, lo in (("energy_gain", energy_gain, 0.0), ("switch_angle", switch_angle, 0.0)):
        if not (isinstance(v, int | float) and math.isfinite(v) and v > lo):
            raise ValueError(f"prior.options.{name}: expected a number > {lo}, got {v!r}")
    if switch_angle >= math.pi:
        raise ValueError(f"prior.options.switch_angle: expected < pi, got {switch_angle!r}")
    lin = from_sim.synthesize(env, "lqr", model_error=model_error,
                              equilibrium={"state": np.zeros(env.physical_state_size)},
                              state_weight=state_weight, control_weight=control_weight,
                              check_states=2, horizon=env.episode_steps, seed=seed)
    crude = from_sim.crude_env(env, float(model_error), float(model_error))
    inertia, mgl = _pendulum_constants(crude.params)
    f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    prior = EnergyLQRPrior(K=lin.prior.K, obs0=lin.prior.obs0, u0=lin.prior.u0,
                           low=lin.prior.low, high=lin.prior.high, inertia=f32(inertia),
                           mgl=f32(mgl), energy_gain=f32(energy_gain),
                           switch_cos=f32(math.cos(switch_angle)))
    return prior, check(env, prior, n_states=check_states, horizon=horizon, seed=seed)


def check(env, prior, *, n_states: int = from_sim.CHECK_STATES, horizon: int | None = None,
          seed: int = 0) -> SwingUpReport:
    """Run ``prior`` alone on ``env``; upright by ``cos(angle)`` and rate (the top may be 2 pi)."""
    horizon = max(5 * env.episode_steps, 500) if horizon is None else int(horizon)
    tmpl = from_sim._template(env)
    x0s = from_sim._initial_states(tmpl, env.params, jax.random.PRNGKey(seed), n_states)
    _, x_h, _, ret = from_sim._rollouts(tmpl, env.params, prior, x0s, horizon)
    x_h = np.asarray(x_h, np.float64)
    up = (np.cos(x_h[:, 0]) > UPRIGHT_COS) & (np.abs(x_h[:, 1]) < UPRIGHT_RATE)
    return SwingUpReport(n_states=n_states, n_upright=int(up.sum()), horizon=horizon,
                         mean_return=float(np.mean(np.asarray(ret))))


def pendulum_energy_lqr(env, options: dict) -> EnergyLQRPrior:
    """Factory of ``prior.kind: pendulum_energy_lqr`` (options :data:`OPTIONS`)."""
    options, require = from_sim.checked_options(options, OPTIONS, "pendulum_energy_lqr")
    prior, report = design(env, **options)
    line = f"prior: pendulum_energy_lqr on {env.name} {report.summary()}"
    if require and not report.ok:
        raise ValueError(f"{line}; change prior.options (energy_gain, switch_angle) or set"
                         " require_stable: false")
    print(line, file=sys.stderr)
    return prior
