"""The PID-like control prior of the TORCS experiment (CORE-RL appendix E).

``Kp (target - o_{t-1}) + Ki sum_{j=t-5}^{t-1} (target - o_j) + Kd (o_{t-2} - o_{t-1})``
per action (steer on trackPos, accel on rpm/1e4; brake 0) with the reference gains; the
racecar observation carries the window, so the prior is a function of the observation.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from envs_jax import racecar

KINDS = ("pid",)
DEFAULT_OPTIONS = {
    "steer_kp": 0.97, "steer_ki": 0.05, "steer_kd": 49.98, "steer_target": 0.0,
    "accel_kp": 3.97, "accel_ki": 0.01, "accel_kd": 48.79, "accel_target": 0.46,
}


@struct.dataclass
class PIDPrior:
    """Two windowed PID laws: ``steer_gains``, ``accel_gains`` ``[3]`` (Kp, Ki, Kd) and targets."""

    steer_gains: jax.Array
    accel_gains: jax.Array
    steer_target: jax.Array
    accel_target: jax.Array

    def __call__(self, obs: jax.Array) -> jax.Array:
        return pid_action(self, obs)


def _pid(gains, target, window):
    err = target - window
    return gains[0] * err[0] + gains[1] * jnp.sum(err) + gains[2] * (window[1] - window[0])


def pid_action(prior: PIDPrior, obs: jax.Array) -> jax.Array:
    """``obs [39] -> [steer, accel, brake]`` (``[3]``); vmap for batches."""
    obs = jnp.asarray(obs)
    if obs.shape != (racecar.OBS_SIZE,):
        raise ValueError(f"PIDPrior: obs must have shape ({racecar.OBS_SIZE},) (vmap over a"
                         f" batch), got {obs.shape}")
    steer = _pid(prior.steer_gains, prior.steer_target, obs[racecar.OBS_TP_HIST])
    accel = _pid(prior.accel_gains, prior.accel_target, obs[racecar.OBS_RPM_HIST])
    return jnp.stack([jnp.clip(steer, -1.0, 1.0), jnp.clip(accel, 0.0, 1.0),
                      jnp.zeros_like(steer)]).astype(jnp.float32)


def make_racecar_prior(kind: str = "pid", **options: float) -> PIDPrior:
    """The racecar prior ``kind`` (only "pid"), gains overridable by name."""
    if kind not in KINDS:
        raise ValueError(f"racecar prior: unknown kind {kind!r}; expected one of {list(KINDS)}")
    unknown = sorted(set(options) - set(DEFAULT_OPTIONS))
    if unknown:
        raise ValueError(f"racecar prior: unknown option(s) {unknown}; expected some of"
                         f" {sorted(DEFAULT_OPTIONS)}")
    vals = dict(DEFAULT_OPTIONS)
    for name, value in options.items():
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"racecar prior: option {name!r} must be a number, got {value!r}"
                             ) from None
        if not math.isfinite(v):
            raise ValueError(f"racecar prior: option {name!r} must be finite, got {v}")
        vals[name] = v
    f32 = lambda *v: jnp.asarray(v if len(v) > 1 else v[0], jnp.float32)  # noqa: E731
    return PIDPrior(
        steer_gains=f32(vals["steer_kp"], vals["steer_ki"], vals["steer_kd"]),
        accel_gains=f32(vals["accel_kp"], vals["accel_ki"], vals["accel_kd"]),
        steer_target=f32(vals["steer_target"]),
        accel_target=f32(vals["accel_target"]),
    )


def prior_laps(env: racecar.RacecarEnv, prior: PIDPrior | None = None, laps: int = 2,
               seconds: float = 300.0, offset_m: float = 0.0) -> dict:
    """Drive ``prior`` from rest on ``env``'s start for up to ``seconds``.

    Returns ``{"laps": [s, ...], "top_speed_kmh", "mean_speed_kmh", "terminated", "steps"}``;
    lap times are between line crossings (the first from the grid, behind the line).
    """
    import numpy as np

    prior = make_racecar_prior() if prior is None else prior
    p, trk = env.params, env.track
    n_steps = round(seconds / p.dt)
    x0 = racecar.initial_state(p, p.start_s, offset_m, 0.0, 0.0)

    def body(x, _):
        x_next = racecar.dynamics(p, trk, x, prior(racecar.observe(p, trk, x)))
        return x_next, (x_next[racecar.S], x_next[racecar.VX], x_next[racecar.FROZEN])

    _, (s, vx, frozen) = jax.jit(lambda x: jax.lax.scan(body, x, None, n_steps))(x0)
    s, kmh = np.asarray(s, np.float64), np.asarray(vx, np.float64) * racecar.KMH
    length = float(trk.total_length)
    ends = []
    for k in range(1, laps + 1):  # crossing k: s reaches k lap lengths (start_s <= 0)
        i = int(np.argmax(s >= k * length))
        if s[i] < k * length:
            break
        frac = (k * length - s[i - 1]) / max(s[i] - s[i - 1], 1e-9)
        ends.append((i + frac) * p.dt)
    last = round(ends[-1] / p.dt) if ends else n_steps
    return {"laps": [float(t) for t in np.diff([0.0, *ends])],
            "top_speed_kmh": float(kmh[:last].max()),
            "mean_speed_kmh": float(kmh[:last].mean()),
            "terminated": bool(np.asarray(frozen)[:last].max() > 0.5), "steps": last}
