"""The paper's car-following task (CORE-RL section 6.2, appendix E) as pure JAX functions.

Five cars in a single lane, car 1 leading. The learner drives car 4; cars 1-3 replay
the recorded trajectories of the episode, car 5 replays its recording too
(``follower="replay"``, the paper) or is a human-driver model reacting to car 4
(``follower="reactive"``). Episodes come from a dataset ``[N, 100, 15]`` (10 Hz, layout
``x1, v1, a1, ..., x5, v5, a5``; see :mod:`envs_jax.car_data`), held in :class:`Params`.

Step ``t -> t + 1`` (as the original's ``car_dat.py``), with ``dt = 0.1``:

1. the other cars move to their recorded row ``t + 1`` (car 5 in reactive mode: one
   Euler step of the follower model from its own state);
2. the random push (``random_push``, on by default): with the headways of car 4's
   current position to the others' new positions, ``a -= N(2, 1)`` when the front
   headway is <= 6 m and ``a += N(2, 1)`` when the back headway is <= 6 m;
3. saturation ``a in [-7, 3]`` m/s^2;
4. car 4: ``x += v dt`` (old velocity), then ``v += a dt`` (no clamp at 0, as the original);
5. reward on the new state (appendix E as implemented): ``-|v4| a`` if ``a > 0`` (fuel),
   ``-50`` per headway < 2 m (collision), ``-100/|headway|`` per headway < 10 m.

An episode is the 99 transitions between the 100 samples of a recording (the original
ends at ``count == L - 1``), so ``episode_steps = 99``: 9.9 s of driving.

Observation (6): ``[s2 - s3, v3, s3 - s4, v4, s4 - s5, v5]``, headways relative to the
car in front (m) and speeds (m/s). Action (1): car 4's acceleration, m/s^2.

Physical state ``x`` (``pipeline_state``, float32 ``[9]``, see ``S_*``)::

    [episode index, step t, x4, v4, a4, x5, v5, a5, noise seed]

Integer-valued entries are exact in float32 below 2^24. ``a4`` is the acceleration
applied on the last step (the recorded one at t = 0), which the reward needs. The push
noise of step ``t`` is ``normal(fold_in(PRNGKey(seed), t), (2,))``: a function of the
state, so ``env.step`` needs no key, and the mixed policy and the prior alone started
from the same initial state see the same pushes (common random numbers).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from envs_jax import car_data
from envs_jax.base import PureEnv, computed_once, normal_once
from envs_jax.car_data import column

OBS_SIZE = 6
ACTION_SIZE = 1
STATE_SIZE = 9
EPISODE_STEPS = car_data.EPISODE_ROWS - 1  # transitions between 100 samples
S_EPISODE, S_STEP, S_X4, S_V4, S_A4, S_X5, S_V5, S_A5, S_SEED = range(STATE_SIZE)
SEED_RANGE = 2**24  # seeds (and episode indices) stay exact in float32
FOLLOWERS = ("reactive", "replay")
OBS_NAMES = ("s2-s3", "v3", "s3-s4", "v4", "s4-s5", "v5")
DEVIATION_METRICS = ("abs_gap_imbalance", "abs_accel")
STEP_STAT_REDUCTIONS = {
    "collisions": "sum",  # headways < collision_headway, front and back, per step
    "min_front_headway": "min",
    "min_back_headway": "min",
    "fuel": "sum",  # |v4| max(a, 0) dt-free, as the reward's fuel term
}

_X2, _X3, _V3 = column(2, "x"), column(3, "x"), column(3, "v")
_X4, _V4, _A4 = column(4, "x"), column(4, "v"), column(4, "a")
_X5, _V5, _A5 = column(5, "x"), column(5, "v"), column(5, "a")


@struct.dataclass
class Params:
    """The episodes and the constants of the task (defaults: the paper's / the original's).

    ``episodes`` is a float32 ``[N, 100, 15]`` array (a pytree leaf: closing over an env
    bakes it into the compiled program as a constant). Flags are floats (1.0 on, 0.0
    off) so that every field can be vmapped.
    """

    episodes: jax.Array
    dt: float = 0.1  # s (the data are 10 Hz)
    accel_min: float = -7.0  # m/s^2, action saturation
    accel_max: float = 3.0
    random_push: float = 1.0  # 1.0: the original's random push when a headway <= 6 m
    push_headway: float = 6.0  # m
    push_mean: float = 2.0  # m/s^2, the push is N(push_mean, push_std^2)
    push_std: float = 1.0
    collision_headway: float = 2.0  # m, below: collision (penalty, counted)
    collision_penalty: float = 50.0
    near_headway: float = 10.0  # m, below: -near_penalty / |headway|
    near_penalty: float = 100.0
    headway_floor: float = 0.01  # m, |headway| in the near penalty is at least this
    reactive_follower: float = 0.0  # 1.0: car 5 is the follower model below, not replayed
    # Reactive car 5: OVM with range policy, no delay (Cui et al. 2017 values).
    follower_alpha: float = 0.6  # 1/s
    follower_beta: float = 0.9  # 1/s
    follower_h_stop: float = 5.0  # m
    follower_h_go: float = 35.0  # m
    follower_v_max: float = 30.0  # m/s
    follower_accel_max: float = 2.5  # m/s^2
    follower_brake_max: float = 8.0  # m/s^2


PARAM_NAMES = tuple(f.name for f in dataclasses.fields(Params) if f.name != "episodes")
# Options set through their own keyword (data=, follower=, random_push=), not overrides.
_OPTION_FIELDS = ("random_push", "reactive_follower")
_MAY_BE_ZERO_OR_NEGATIVE = ("accel_min", "push_mean", "push_std", "near_penalty",
                            "collision_penalty", "collision_headway", "push_headway")


def make_params(episodes, *, follower: str = "replay", random_push: bool = True,
                **overrides: float) -> Params:
    """Validated :class:`Params`; errors name the option and what was expected."""
    if follower not in FOLLOWERS:
        raise ValueError(f"car_following: follower: expected one of {list(FOLLOWERS)},"
                         f" got {follower!r}")
    if not isinstance(random_push, bool):
        raise ValueError(f"car_following: random_push: expected true or false,"
                         f" got {random_push!r}")
    settable = [n for n in PARAM_NAMES if n not in _OPTION_FIELDS]
    unknown = sorted(set(overrides) - set(settable))
    if unknown:
        options = ["data", "data_seed", "driving", "follower", "random_push", *settable]
        raise ValueError(f"car_following: unknown parameter(s) {unknown}; expected some of"
                         f" {options}")
    values = {}
    for name, value in overrides.items():
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(
                f"car_following: parameter {name!r} must be a number, got {value!r}"
            ) from None
        if not jnp.isfinite(v) or (v <= 0 and name not in _MAY_BE_ZERO_OR_NEGATIVE):
            raise ValueError(f"car_following: parameter {name!r} must be finite and > 0,"
                             f" got {v}")
        values[name] = v
    p = Params(episodes=jnp.asarray(episodes, jnp.float32),
               random_push=float(random_push),
               reactive_follower=float(follower == "reactive"), **values)
    if not p.accel_min < 0 < p.accel_max:
        raise ValueError(f"car_following: expected accel_min < 0 < accel_max, got"
                         f" {p.accel_min}, {p.accel_max}")
    if p.episodes.shape[0] >= SEED_RANGE:
        raise ValueError(f"car_following: at most {SEED_RANGE - 1} episodes")
    return p


# =====================================================================================
# Pure functions of (params, state)
# =====================================================================================
def _row(params: Params, x: jax.Array, offset: int = 0) -> jax.Array:
    """Recorded row ``[15]`` of the state's episode at step ``t + offset`` (clamped)."""
    ep = x[S_EPISODE].astype(jnp.int32)
    t = jnp.minimum(x[S_STEP].astype(jnp.int32) + offset, car_data.EPISODE_ROWS - 1)
    return params.episodes[ep, t]


def headways(params: Params, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Car 4's front (``s3 - s4``) and back (``s4 - s5``) headways in state ``x`` (m)."""
    row = _row(params, x)
    return row[_X3] - x[S_X4], x[S_X4] - x[S_X5]


def observe(params: Params, x: jax.Array) -> jax.Array:
    """The 6-number observation ``[s2 - s3, v3, s3 - s4, v4, s4 - s5, v5]`` of ``x``."""
    row = _row(params, x)
    return jnp.stack([row[_X2] - row[_X3], row[_V3], row[_X3] - x[S_X4], x[S_V4],
                      x[S_X4] - x[S_X5], x[S_V5]])


def follower_accel(params: Params, gap, v, v_front):
    """Reactive car 5: OVM with range policy (no delay), saturated; scalars -> scalar."""
    frac = jnp.clip((gap - params.follower_h_stop)
                    / (params.follower_h_go - params.follower_h_stop), 0.0, 1.0)
    v_opt = 0.5 * params.follower_v_max * (1.0 - jnp.cos(jnp.pi * frac))
    a = params.follower_alpha * (v_opt - v) + params.follower_beta * (v_front - v)
    return jnp.clip(a, -params.follower_brake_max, params.follower_accel_max)


def next_follower(params: Params, x: jax.Array) -> jax.Array:
    """Car 5's next ``[x5, v5, a5]``: its recording (replay) or one model step (reactive).

    Reactive: Euler like car 4 (``x += v dt`` then ``v += a dt``), speed kept >= 0, and
    ``a5`` the acceleration actually applied.
    """
    replay = _row(params, x, 1)[jnp.array([_X5, _V5, _A5])]
    x5, v5 = x[S_X5], x[S_V5]
    a5 = follower_accel(params, x[S_X4] - x5, v5, x[S_V4])
    v5_next = jnp.maximum(v5 + a5 * params.dt, 0.0)
    reactive = jnp.stack([x5 + v5 * params.dt, v5_next, (v5_next - v5) / params.dt])
    return jnp.where(params.reactive_follower > 0.5, reactive, replay)


def push(params: Params, x: jax.Array, front_headway, back_headway) -> jax.Array:
    """The original's random push of step ``t`` (scalar, m/s^2; 0 when switched off).

    ``-N(2, 1)`` when the front headway <= 6 m, ``+N(2, 1)`` when the back one is; the
    normals come from ``fold_in(PRNGKey(seed), t)``.
    """
    key = jax.random.fold_in(jax.random.PRNGKey(x[S_SEED].astype(jnp.int32)),
                             x[S_STEP].astype(jnp.int32))
    z = params.push_mean + params.push_std * normal_once(key, (2,))
    front = (front_headway <= params.push_headway).astype(jnp.float32)
    back = (back_headway <= params.push_headway).astype(jnp.float32)
    return params.random_push * (back * z[1] - front * z[0])


def dynamics(params: Params, x: jax.Array, u: jax.Array) -> jax.Array:
    """One 0.1 s step of the chain: state ``[9]``, action ``[1]`` or ``[]`` -> state ``[9]``."""
    follower = next_follower(params, x)
    front = _row(params, x, 1)[_X3] - x[S_X4]  # car 4 not moved yet, as the original
    back = x[S_X4] - follower[0]
    a = jnp.reshape(u, ()) + push(params, x, front, back)
    a = jnp.clip(a, params.accel_min, params.accel_max)
    x4_next = x[S_X4] + x[S_V4] * params.dt  # position first, with the old velocity
    v4_next = x[S_V4] + a * params.dt
    return jnp.stack([x[S_EPISODE], x[S_STEP] + 1.0, x4_next, v4_next, a,
                      follower[0], follower[1], follower[2], x[S_SEED]])


def headway_penalties(params: Params, h) -> jax.Array:
    """``-50 [h < 2] - 100/|h| [h < 10]`` of one headway (scalar); ``|h|`` floored."""
    collision = (h < params.collision_headway).astype(jnp.float32)
    near = (h < params.near_headway).astype(jnp.float32)
    return (-params.collision_penalty * collision
            - near * params.near_penalty / jnp.maximum(jnp.abs(h), params.headway_floor))


def fuel(x_next: jax.Array) -> jax.Array:
    """``|v4| max(a, 0)`` of the new state (the reward's fuel term with its sign flipped)."""
    return jnp.abs(x_next[S_V4]) * jnp.maximum(x_next[S_A4], 0.0)


def reward(params: Params, x_next: jax.Array) -> jax.Array:
    """Appendix E's reward as the original computes it, on the new state (scalar)."""
    front, back = headways(params, x_next)
    return -fuel(x_next) + headway_penalties(params, front) + headway_penalties(params, back)


def sample_initial_state(params: Params, key: jax.Array) -> jax.Array:
    """A uniformly drawn episode at t = 0 and a push seed; state ``[9]``."""
    k_ep, k_seed = jax.random.split(key)
    ep = jax.random.randint(k_ep, (), 0, params.episodes.shape[0])
    seed = jax.random.randint(k_seed, (), 0, SEED_RANGE)
    ep_f, seed_f = computed_once(jnp.stack([ep, seed]).astype(jnp.float32))  # exact: < 2^24
    row = params.episodes[ep_f.astype(jnp.int32), 0]
    zero = jnp.zeros((), jnp.float32)
    return jnp.stack([ep_f, zero, row[_X4], row[_V4], row[_A4], row[_X5], row[_V5], row[_A5],
                      seed_f])


def deviation_metrics(params: Params, x: jax.Array) -> dict[str, jax.Array]:
    """How far car 4 is from the middle of its gap, and how hard it accelerates."""
    front, back = headways(params, x)
    return {"abs_gap_imbalance": jnp.abs(front - back), "abs_accel": jnp.abs(x[S_A4])}


def step_stats(params: Params, x_next: jax.Array) -> dict[str, jax.Array]:
    """Per-step statistics of the new state, reduced as :data:`STEP_STAT_REDUCTIONS`."""
    front, back = headways(params, x_next)
    collisions = ((front < params.collision_headway).astype(jnp.float32)
                  + (back < params.collision_headway).astype(jnp.float32))
    return {"collisions": collisions, "min_front_headway": front, "min_back_headway": back,
            "fuel": fuel(x_next)}


# =====================================================================================
# The env
# =====================================================================================
class CarFollowingEnv(PureEnv):
    """brax ``Env`` of the car-following task.

    ``CarFollowingEnv(data="generated", follower="replay", random_push=True, data_seed=0,
    driving="both", data_path=None, **param_overrides)`` loads the episodes (see
    :func:`envs_jax.car_data.load_episodes`; ``driving`` picks human, ACC or both OpenACC
    files; ``data_path`` is the folder of ``data: openacc`` or ``mat`` without a PATH)
    and keeps what the source reported as ``data_report``; ``CarFollowingEnv(params=p)``
    wraps given params (``data_report`` is then ``None``).
    """

    name = "car_following"
    obs_size = OBS_SIZE
    act_size = ACTION_SIZE
    episode_steps = EPISODE_STEPS
    state_size = STATE_SIZE
    step_stat_reductions = STEP_STAT_REDUCTIONS
    data_fields = ("episodes",)  # [N, 100, 15]: an input of the sweep's programs

    def __init__(self, params: Params | None = None, *, data: str = "generated",
                 follower: str = "replay", random_push: bool = True, data_seed: int = 0,
                 driving: str = "both", data_path: str | None = None, **overrides: float):
        self.data_report = None
        if params is None:
            if isinstance(data_seed, bool) or not isinstance(data_seed, int) or data_seed < 0:
                raise ValueError(f"car_following: data_seed: expected an integer >= 0,"
                                 f" got {data_seed!r}")
            if follower not in FOLLOWERS:  # checked before the (slow) data loading
                raise ValueError(f"car_following: follower: expected one of"
                                 f" {list(FOLLOWERS)}, got {follower!r}")
            try:
                episodes, self.data_report = car_data.load_episodes(
                    data, seed=data_seed, driving=driving, data_path=data_path)
            except ValueError as e:
                raise ValueError(f"car_following: {e}") from None
            params = make_params(episodes, follower=follower, random_push=random_push,
                                 **overrides)
        super().__init__(params)

    @property
    def n_data_episodes(self) -> int:
        """Number ``N`` of recorded episodes, ``params.episodes [N, 100, 15]``."""
        return int(self.params.episodes.shape[0])

    def sample_initial_state(self, key):
        """:func:`sample_initial_state`: ``key -> x0 [9]``."""
        return sample_initial_state(self.params, key)

    def next_state(self, x, u):
        """:func:`dynamics`: ``x [9], u [1] -> x_next [9]``."""
        return dynamics(self.params, x, u)

    def reward(self, x, u, x_next):
        """:func:`reward` of ``x_next [9]`` (scalar); ``x`` and ``u`` are unused."""
        return reward(self.params, x_next)

    def observe(self, x):
        """:func:`observe`: ``x [9] -> obs [6]``."""
        return observe(self.params, x)

    def deviation_metrics(self, x):
        """:func:`deviation_metrics` of ``x [9]`` (scalars)."""
        return deviation_metrics(self.params, x)

    def step_stats(self, x, u, x_next):
        """:func:`step_stats` of ``x_next [9]`` (scalars; ``x``, ``u`` unused)."""
        return step_stats(self.params, x_next)

    @property
    def action_low(self):
        """Car 4's lowest acceleration ``[1]``, ``params.accel_min`` (m/s^2)."""
        return jnp.full((ACTION_SIZE,), self.params.accel_min, jnp.float32)

    @property
    def action_high(self):
        """Car 4's highest acceleration ``[1]``, ``params.accel_max`` (m/s^2)."""
        return jnp.full((ACTION_SIZE,), self.params.accel_max, jnp.float32)
