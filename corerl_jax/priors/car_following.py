"""Control priors of the car-following task (CORE-RL appendix E), as jittable pytrees.

Both use ``g = Kp ds + Kd dv`` with ``ds = (s3 - s4) - (s4 - s5)``, ``dv = (v3 - v4) -
(v4 - v5)``, positive when car 4 should speed up. :class:`BangBangPrior` (the paper's,
fuel-costly) jumps between ``+2.5`` and ``-5``; :class:`PDPrior` saturates ``gain * g``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

OBS_SIZE = 6
KINDS = ("bang_bang", "pd")
DEFAULT_KP = 0.4
DEFAULT_KD = 0.5
DEFAULT_ACCEL_HIGH = 2.5  # m/s^2
DEFAULT_ACCEL_LOW = -5.0  # m/s^2


def _check_obs(obs: jax.Array, who: str) -> jax.Array:
    obs = jnp.asarray(obs)
    if obs.shape != (OBS_SIZE,):
        raise ValueError(f"{who}: obs must have shape ({OBS_SIZE},) (vmap over a batch),"
                         f" got {obs.shape}")
    return obs


def gap_balance_signal(obs: jax.Array, kp, kd) -> jax.Array:
    """``Kp ds + Kd dv`` of one observation ``[6]`` (scalar, m/s^2 for the default gains)."""
    ds = obs[2] - obs[4]  # (s3 - s4) - (s4 - s5)
    dv = (obs[1] - obs[3]) - (obs[3] - obs[5])  # (v3 - v4) - (v4 - v5)
    return kp * ds + kd * dv


@struct.dataclass
class BangBangPrior:
    """The paper's bang-bang prior: ``accel_high`` / ``accel_low`` / 0 by the sign of g."""

    kp: jax.Array
    kd: jax.Array
    accel_high: jax.Array
    accel_low: jax.Array

    def __call__(self, obs: jax.Array) -> jax.Array:
        g = gap_balance_signal(_check_obs(obs, "BangBangPrior"), self.kp, self.kd)
        a = jnp.where(g > 0, self.accel_high, jnp.where(g < 0, self.accel_low, 0.0))
        return jnp.reshape(a, (1,)).astype(jnp.float32)


@struct.dataclass
class PDPrior:
    """Smooth PD law ``clip(gain * g, accel_low, accel_high)``."""

    kp: jax.Array
    kd: jax.Array
    gain: jax.Array
    accel_high: jax.Array
    accel_low: jax.Array

    def __call__(self, obs: jax.Array) -> jax.Array:
        g = gap_balance_signal(_check_obs(obs, "PDPrior"), self.kp, self.kd)
        a = jnp.clip(self.gain * g, self.accel_low, self.accel_high)
        return jnp.reshape(a, (1,)).astype(jnp.float32)


_OPTIONS = {
    "bang_bang": {"kp": DEFAULT_KP, "kd": DEFAULT_KD, "accel_high": DEFAULT_ACCEL_HIGH,
                  "accel_low": DEFAULT_ACCEL_LOW},
    "pd": {"kp": DEFAULT_KP, "kd": DEFAULT_KD, "gain": 1.0, "accel_high": DEFAULT_ACCEL_HIGH,
           "accel_low": DEFAULT_ACCEL_LOW},
}


def _number(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"prior.options.{name}: expected a number, got {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(v):
        raise ValueError(f"prior.options.{name}: expected a finite number, got {value!r}")
    return v


def make_car_prior(kind: str, **options) -> BangBangPrior | PDPrior:
    """The car-following prior ``kind`` ("bang_bang" or "pd") with ``options`` overridden.

    Options ``kp``, ``kd`` (>= 0), ``accel_high`` (> 0), ``accel_low`` (< 0), and ``gain``
    (> 0, "pd"); errors name ``prior.kind`` / ``prior.options.<name>``.
    """
    if kind not in _OPTIONS:
        raise ValueError(f"prior.kind: expected one of {list(KINDS)} for car_following,"
                         f" got {kind!r}")
    unknown = sorted(set(options) - set(_OPTIONS[kind]))
    if unknown:
        raise ValueError(f"prior.options: unknown option(s) {unknown} for kind {kind!r};"
                         f" expected some of {sorted(_OPTIONS[kind])}")
    values = {**_OPTIONS[kind], **{k: _number(k, v) for k, v in options.items()}}
    for name in ("kp", "kd"):
        if values[name] < 0:
            raise ValueError(f"prior.options.{name}: expected a value >= 0, got {values[name]}")
    if values["accel_high"] <= 0 or values["accel_low"] >= 0:
        raise ValueError("prior.options: expected accel_low < 0 < accel_high, got"
                         f" {values['accel_low']}, {values['accel_high']}")
    if kind == "pd" and values["gain"] <= 0:
        raise ValueError(f"prior.options.gain: expected a value > 0, got {values['gain']}")
    leaves = {k: jnp.asarray(v, jnp.float32) for k, v in values.items()}
    return BangBangPrior(**leaves) if kind == "bang_bang" else PDPrior(**leaves)


def evaluate_prior(env, prior, keys: jax.Array) -> dict[str, jax.Array]:
    """The prior alone on episodes drawn by ``keys [E, 2]``: per-episode metrics ``[E]``."""
    from corerl_jax.learners import episode_stats
    from corerl_jax.learners.rollout import prior_rollout  # the learners' baseline rollout

    low = jnp.asarray(env.action_low, jnp.float32)
    high = jnp.asarray(env.action_high, jnp.float32)

    def one(key):
        ret, stats = prior_rollout(env, prior, env.sample_initial_state(key), low, high)
        return {"return": ret, **episode_stats.finalize(stats)}

    return jax.jit(jax.vmap(one))(keys)
