"""A TORCS-like racecar (CORE-RL section 6.3, appendix E) as pure JAX functions.

**Vehicle**: a dynamic single-track ("bicycle") model, rear-wheel drive, in the track's
curvilinear frame (arc length ``s``, lateral offset ``n``, heading error ``xi``):

    v_x' = (F_xf cos d - F_yf sin d + F_xr - F_drag - F_roll) / m + v_y r
    v_y' = (F_xf sin d + F_yf cos d + F_yr) / m - v_x r
    r'   = (a (F_xf sin d + F_yf cos d) - b F_yr) / I_z
    s'   = (v_x cos xi - v_y sin xi) / (1 - n kappa(s))
    n'   = v_x sin xi + v_y cos xi
    xi'  = r - kappa(s) s'

with steering angle ``d = steer * steer_lock``. Tyres: lateral force
``F_y = -F_max tanh(C alpha / F_max)`` (linear, ``-C alpha``, for small slip angles
``alpha``; saturating at ``F_max``), where the friction circle leaves
``F_max = sqrt((mu F_z)^2 - F_x^2)`` to cornering after the longitudinal force ``F_x``
(itself clipped to ``mu F_z``); static axle loads. Drive: engine torque (flat
``torque_max`` up to the power limit ``power_max / omega``, nothing above the red line)
(or a torque curve) times accelerator through an automatic gearbox that picks the gear from speedX
(upshifts at 50/80/110/140/170 km/h, as the original's client does); brakes share
``brake_front`` of ``brake_force`` on the front axle; aerodynamic drag
``0.5 rho CdA v_x^2``; rolling resistance ``c_rr m g``. No reverse gear: ``v_x >= 0``.
Integrated with semi-implicit Euler in ``substeps`` sub-steps of the control step
(``dt``: 0.02 s, 50 Hz; the SCR car 0.021 s): at 5 ms the fastest (low-speed lateral)
mode is well inside the stability region.

Why not more: wheel rotation is quasi-static (slip ratio ``F_x / (c_slip F_z)``), since
wheel-spin dynamics are two orders faster than the chassis' and would need a much
smaller step; it shapes the ``wheelSpinVel`` signals and, by ``rpm_slip``, the rpm
signal (see :func:`dynamics`). Below
``v_min_slip`` the slip angles use ``v_min_slip`` as denominator and lateral forces fade
out with speed, the usual fix for the bicycle model's singularity at rest.

**Cars** (``car``): see :mod:`envs_jax.racecar_params`.

**Observation** ``[39]``: the original's 29 values with its scalings,
``speedX/300, angle/pi, trackPos, speedY/300, speedZ/300 (0), rpm/1e4,
wheelSpinVel[4]/100 (FR, FL, RR, RL), track[19]/200`` (speeds in km/h; range finders at
:data:`RANGE_FINDER_DEG`, negative to the left as in TORCS, 200 m range, all ``-1``
when off the track), then the PID prior's window: ``trackPos`` and ``rpm/1e4`` of the
previous 5 steps (newest first, padded with the first observation). The original's
prior reads that window from its own history; here it is in the observation so that a
prior is a function of the observation alone (:mod:`corerl_jax.priors.racecar`).
TORCS conventions: ``angle = track heading - car yaw`` (so ``-xi``), ``trackPos =
n / (width/2)`` (+1 at the left edge), steer > 0 turns left.

**Reward and termination** (the original's ``gym_torcs``): reward
``V cos(angle) - V |sin(angle)| - V |trackPos|`` with ``V`` = speedX in km/h. After the
first ``judge_start_steps`` steps (the original tests ``100 < time_step`` before
counting the step): off the track (``|trackPos| > 1``) ends the episode with reward
-200; a negative reward ends it; at any step ``cos(angle) < 0`` (facing backwards)
ends it. (The original's -1 on damage has no counterpart: nothing here is damaged.)
A terminated state is frozen, so the physics stays finite on masked steps.

**Episode statistics** (``step_stat_reductions``): ``lap_time`` (s, interpolated to
the crossing of the start line; NaN if no lap was completed), ``progress_m`` (arc
length driven), ``off_track_steps`` and ``top_speed_kmh``.

**Track** (``track``): ``"speedway"`` (default, about 2050 m, a CG-Speedway-like lap
the prior drives in about 77 s) or ``"short"`` (about 654 m of a straight and two left
curves of radius 110 and 90 m, repeated; the prior laps it in about 27.5 s), both 15 m
wide, or ``"g-track-1"``, CG Speedway 1 read from TORCS' own track file when TORCS' data
is installed (2057.6 m, 15 m; flat: no elevation or banking) (:mod:`envs_jax.track`).

**Episode length**: ``max_seconds`` (default 150 s, the paper's lap time-out, 7500
steps). Each step of a DDPG episode costs a gradient step, so CPU configs shorten it
and use the short track with an episode just longer than the prior's lap (below the
prior's lap time no lap is completed and ``lap_time`` is NaN; the reward, speed along
the track, still measures progress).
"""

from __future__ import annotations

import math
from typing import ClassVar

import jax
import jax.numpy as jnp

from envs_jax import track as track_lib
from envs_jax.base import PureEnv, computed_once
from envs_jax.racecar_params import (  # noqa: F401  (the env's constants, re-exported)
    ACTION_SIZE,
    CARS,
    DT,
    FROZEN,
    KMH,
    N_ORIGINAL_OBS,
    N_RANGE,
    OBS_ANGLE,
    OBS_RPM,
    OBS_RPM_HIST,
    OBS_SIZE,
    OBS_SPEED_X,
    OBS_SPEED_Y,
    OBS_SPEED_Z,
    OBS_TP_HIST,
    OBS_TRACK,
    OBS_TRACK_POS,
    OBS_WHEELS,
    PARAM_NAMES,
    RANGE_FINDER_DEG,
    RANGE_M,
    RPM,
    RPM_HIST,
    SCR_CAR,
    STATE_SIZE,
    STEP,
    TP_HIST,
    VX,
    VY,
    WHEELS,
    WINDOW,
    XI,
    N,
    Params,
    R,
    S,
    make_params,
)

# The observation entry by entry: (SCR sensor, values, divisor), as :func:`observe` builds
# it; corerl_jax.torcs maps a real server's sensors by the same table.
OBSERVATION_LAYOUT = (
    ("speedX", 1, 300.0), ("angle", 1, math.pi), ("trackPos", 1, 1.0), ("speedY", 1, 300.0),
    ("speedZ", 1, 300.0), ("rpm", 1, 1e4), ("wheelSpinVel", 4, 100.0),
    ("track", N_RANGE, RANGE_M),
    ("trackPos of the previous steps", WINDOW, 1.0),
    ("rpm of the previous steps", WINDOW, 1e4),
)


# --- powertrain ------------------------------------------------------------------------
def gear_index(p: Params, vx: jax.Array) -> jax.Array:
    """Gear 0..5 (first..sixth) of the automatic gearbox at ``vx`` m/s (int32 scalar)."""
    shifts = jnp.asarray(p.shift_kmh, jnp.float32)
    return jnp.sum(vx * KMH > shifts).astype(jnp.int32)


def engine_rpm(p: Params, wheel_speed: jax.Array, gear: jax.Array) -> jax.Array:
    """Engine rpm for a driven-wheel surface speed (m/s) in ``gear``; at least idle."""
    k = jnp.asarray(p.rpm_per_kmh, jnp.float32)[gear]
    return jnp.clip(wheel_speed * KMH * k, p.idle_rpm, p.redline_rpm)


def drive_force(p: Params, vx: jax.Array, accel: jax.Array) -> jax.Array:
    """Force demanded at the rear wheels (N) for accelerator ``accel`` in [0, 1].

    Engine torque is ``min(torque_max, power_max / omega_engine)`` below the red line
    and 0 at it; the total ratio engine/wheel is ``rpm_per_kmh * 3.6 * 2 pi / 60 * r_w``,
    so force = torque * ratio / r_w and the wheel radius cancels.
    """
    g = gear_index(p, vx)
    rpm = engine_rpm(p, vx, g)
    torque = engine_torque(p, rpm)
    # TORCS' engine brake: torque * (accel (1 + K) - K), K growing from 0 at idle to
    # engine_brake at engine_max_rpm (0 by default: no engine brake)
    k_brake = p.engine_brake * jnp.clip((rpm - p.idle_rpm) / (p.engine_max_rpm - p.idle_rpm),
                                        0.0, 1.0)
    k = jnp.asarray(p.rpm_per_kmh, jnp.float32)[g]
    throttle = accel * (1.0 + k_brake) - k_brake
    return throttle * torque * p.drivetrain_efficiency * k * KMH * 2.0 * jnp.pi / 60.0


def engine_torque(p: Params, rpm: jax.Array) -> jax.Array:
    """Full-throttle engine torque (N m) at ``rpm``; 0 at and above the red line.

    The torque curve when one is given (linear between its points), else the flat
    ``min(torque_max, power_max / omega)``.
    """
    if p.torque_curve_rpm:
        torque = jnp.interp(rpm, jnp.asarray(p.torque_curve_rpm, jnp.float32),
                            jnp.asarray(p.torque_curve_nm, jnp.float32))
    else:
        torque = jnp.minimum(p.torque_max, p.power_max / (rpm * 2.0 * jnp.pi / 60.0))
    return jnp.where(rpm >= p.redline_rpm, 0.0, torque)


# --- tyres and body --------------------------------------------------------------------
def axle_loads(p: Params) -> tuple[jax.Array, jax.Array]:
    """Static normal loads (N) on the front and rear axles."""
    wheelbase = p.cg_to_front + p.cg_to_rear
    weight = p.mass * p.gravity
    return weight * p.cg_to_rear / wheelbase, weight * p.cg_to_front / wheelbase


def lateral_force(c_alpha, alpha, f_max):
    """Saturating tyre: ``-f_max tanh(c_alpha alpha / f_max)`` (``-c_alpha alpha`` if small)."""
    f_safe = jnp.maximum(f_max, 1e-3)
    return -f_safe * jnp.tanh(c_alpha * alpha / f_safe)


def tyre_forces(p: Params, vx, vy, r, delta, accel, brake):
    """Axle forces in the wheel frames and the slip ratios.

    Returns ``(fx_front, fy_front, fx_rear, fy_rear, slip_front, slip_rear)`` (N, N, N,
    N, -, -); each ``fx`` is clipped to ``mu F_z`` and each ``fy`` to what the friction
    circle leaves.
    """
    fz_f, fz_r = axle_loads(p)
    rolling = jnp.tanh(vx / 0.3)  # brakes and rolling resistance vanish at rest
    fb = brake * p.brake_force * rolling
    fx_f_dem = -p.brake_front * fb
    fx_r_dem = drive_force(p, vx, accel) - (1.0 - p.brake_front) * fb
    lim_f, lim_r = p.mu * fz_f, p.mu * fz_r
    fx_f = jnp.clip(fx_f_dem, -0.99 * lim_f, 0.99 * lim_f)
    fx_r = jnp.clip(fx_r_dem, -0.99 * lim_r, 0.99 * lim_r)
    fy_max_f = jnp.sqrt(lim_f**2 - fx_f**2)
    fy_max_r = jnp.sqrt(lim_r**2 - fx_r**2)
    v_slip = jnp.maximum(vx, p.v_min_slip)
    alpha_f = jnp.arctan2(vy + p.cg_to_front * r, v_slip) - delta
    alpha_r = jnp.arctan2(vy - p.cg_to_rear * r, v_slip)
    fade = jnp.clip(jnp.hypot(vx, vy) / p.v_min_slip, 0.0, 1.0)
    fy_f = fade * lateral_force(p.cornering_front, alpha_f, fy_max_f)
    fy_r = fade * lateral_force(p.cornering_rear, alpha_r, fy_max_r)
    slip_f = jnp.clip(fx_f_dem / (p.slip_stiffness * fz_f), -1.0, 1.0)
    slip_r = jnp.clip(fx_r_dem / (p.slip_stiffness * fz_r), -1.0, 1.0)
    return fx_f, fy_f, fx_r, fy_r, slip_f, slip_r


def body_accelerations(p: Params, vx, vy, r, delta, fx_f, fy_f, fx_r, fy_r):
    """``(v_x', v_y', r')`` of the single-track model for given axle forces."""
    cos_d, sin_d = jnp.cos(delta), jnp.sin(delta)
    fx = fx_f * cos_d - fy_f * sin_d + fx_r
    fy = fx_f * sin_d + fy_f * cos_d
    drag = 0.5 * p.air_density * p.drag_area * vx * jnp.abs(vx)
    roll = p.rolling_coef * p.mass * p.gravity * jnp.tanh(vx / 0.3)
    dvx = (fx - drag - roll) / p.mass + vy * r
    dvy = (fy + fy_r) / p.mass - vx * r
    dr = (p.cg_to_front * fy - p.cg_to_rear * fy_r) / p.yaw_inertia
    return dvx, dvy, dr


def understeer_gradient(p: Params) -> float:
    """``K = m/L (b/C_f - a/C_r)`` (rad per m/s^2): steady state ``d = L/R + K a_y``."""
    wheelbase = p.cg_to_front + p.cg_to_rear
    return p.mass / wheelbase * (p.cg_to_rear / p.cornering_front
                                 - p.cg_to_front / p.cornering_rear)


def wheel_spins(p: Params, vx, r, slip_f, slip_r) -> jax.Array:
    """Wheel angular speeds (rad/s), ``[4]`` in TORCS' order FR, FL, RR, RL."""
    side = jnp.array([1.0, -1.0, 1.0, -1.0])  # right wheels are at -y: speed vx + r t
    ground = vx + side * p.half_track * r
    slip = jnp.array([1.0, 1.0, 0.0, 0.0]) * slip_f + jnp.array([0.0, 0.0, 1.0, 1.0]) * slip_r
    # slip ratio of the surface speed, at least 1 m/s of slip speed scale (spin at rest)
    return jnp.maximum(ground + slip * jnp.maximum(vx, 1.0), 0.0) / p.wheel_radius


# --- one control step ------------------------------------------------------------------
def _substep(p: Params, trk: track_lib.Track, q, controls, h):
    """Semi-implicit Euler sub-step of ``q = (s, n, xi, vx, vy, r)`` (a tuple of scalars)."""
    s, n, xi, vx, vy, r = q
    delta, accel, brake = controls
    fx_f, fy_f, fx_r, fy_r, slip_f, slip_r = tyre_forces(p, vx, vy, r, delta, accel, brake)
    dvx, dvy, dr = body_accelerations(p, vx, vy, r, delta, fx_f, fy_f, fx_r, fy_r)
    vx = jnp.maximum(vx + h * dvx, 0.0)  # no reverse gear
    vy = vy + h * dvy
    r = r + h * dr
    kappa = track_lib.curvature(trk, s)
    # 1 - n kappa > 0 on the track (width/2 < radius); the clip only guards far run-offs
    ds = (vx * jnp.cos(xi) - vy * jnp.sin(xi)) / jnp.maximum(1.0 - n * kappa, 0.1)
    s = s + h * ds
    n = n + h * (vx * jnp.sin(xi) + vy * jnp.cos(xi))
    xi = xi + h * (r - kappa * ds)
    xi = jnp.mod(xi + jnp.pi, 2 * jnp.pi) - jnp.pi
    return (s, n, xi, vx, vy, r), (slip_f, slip_r)


def track_pos(p: Params, x: jax.Array) -> jax.Array:
    """TORCS' trackPos: lateral offset over half the width (+1 at the left edge)."""
    return x[N] / (0.5 * p.track_width)


def speed_x_kmh(x: jax.Array) -> jax.Array:
    """TORCS' speedX: the longitudinal speed ``v_x`` of state ``x [23]`` in km/h (scalar)."""
    return x[VX] * KMH


def progress_reward(p: Params, x: jax.Array) -> jax.Array:
    """``V cos(angle) - V |sin(angle)| - V |trackPos|`` (V = speedX in km/h) at ``x``."""
    v = speed_x_kmh(x)
    return v * jnp.cos(x[XI]) - v * jnp.abs(jnp.sin(x[XI])) - v * jnp.abs(track_pos(p, x))


def _judging(p: Params, x: jax.Array) -> jax.Array:
    # x[STEP] counts the steps taken including the last one; the original judges once
    # time_step (steps taken BEFORE the current one) exceeds judge_start_steps.
    return x[STEP] - 1.0 > p.judge_start_steps


def off_track_end(p: Params, x: jax.Array) -> jax.Array:
    """Bool: the off-track rule ends the episode at ``x`` (reward -200)."""
    return _judging(p, x) & (jnp.abs(track_pos(p, x)) > 1.0)


def termination(p: Params, x: jax.Array) -> jax.Array:
    """Bool: some rule of the original ends the episode at state ``x``."""
    backwards = jnp.cos(x[XI]) < 0.0
    no_progress = _judging(p, x) & (progress_reward(p, x) < 0.0)
    return off_track_end(p, x) | no_progress | backwards


def dynamics(p: Params, trk: track_lib.Track, x: jax.Array, u: jax.Array) -> jax.Array:
    """One 50 Hz step: ``x [23], u [3] -> x_next [23]``; a terminated ``x`` stays put.

    The action is clipped to steer [-1, 1], accel [0, 1], brake [0, 1]. Besides the
    motion, the step shifts the prior's window (trackPos and rpm of ``x`` become the
    newest entries), counts the step and flags a termination.
    """
    u = jnp.asarray(u, jnp.float32)
    controls = (jnp.clip(u[0], -1.0, 1.0) * p.steer_lock, jnp.clip(u[1], 0.0, 1.0),
                jnp.clip(u[2], 0.0, 1.0))
    h = p.dt / p.substeps

    def body(_, carry):
        q, _slips = carry
        return _substep(p, trk, q, controls, h)

    q0 = (x[S], x[N], x[XI], x[VX], x[VY], x[R])
    zero = jnp.zeros((), jnp.float32)
    q, (slip_f, slip_r) = jax.lax.fori_loop(0, p.substeps, body, (q0, (zero, zero)))
    s, n, xi, vx, vy, r = q
    spins = wheel_spins(p, vx, r, slip_f, slip_r)
    # the driven wheels spin up towards their slip speed with a lag (their inertia):
    # spin_lag of the way per step (1: at once, the quasi-static slip)
    spins = spins.at[2:].set(x[WHEELS][2:] + p.spin_lag * (spins[2:] - x[WHEELS][2:]))
    # the rpm signal: the road speed through the gearbox plus rpm_slip of the driven
    # wheels' slip. Without it (rpm_slip 0) the prior's rpm loop is smooth; with it the
    # throttle moves rpm at once and the prior's derivative gain on rpm (48.79) makes
    # the throttle pulse, as it does in TORCS
    rear = 0.5 * (spins[2] + spins[3]) * p.wheel_radius
    rpm = p.rpm_signal_scale * engine_rpm(p, vx + p.rpm_slip * (rear - vx), gear_index(p, vx))
    tp_hist = jnp.concatenate([track_pos(p, x)[None], x[TP_HIST][:-1]])
    rpm_hist = jnp.concatenate([(x[RPM] / 1e4)[None], x[RPM_HIST][:-1]])
    head = jnp.stack([s, n, xi, vx, vy, r, x[STEP] + 1.0])
    x_next = jnp.concatenate([head, tp_hist, rpm_hist, rpm[None], spins, zero[None]])
    x_next = x_next.at[FROZEN].set(termination(p, x_next).astype(jnp.float32))
    return jnp.where(x[FROZEN] > 0.5, x, x_next)


# --- observation, reward, statistics ---------------------------------------------------
def range_finders(p: Params, trk: track_lib.Track, x: jax.Array) -> jax.Array:
    """The 19 range finders (m), ``[19]``; all -1 when the car is off the track."""
    pos, yaw = track_lib.pose(trk, x[S], x[N], x[XI])
    # TORCS' sensor angles grow clockwise (to the right); ours counter-clockwise
    rel = -jnp.deg2rad(jnp.asarray(RANGE_FINDER_DEG, jnp.float32))
    dist = track_lib.cast_rays(trk, pos, yaw + rel, RANGE_M)
    return jnp.where(jnp.abs(track_pos(p, x)) > 1.0, -1.0, dist)


def observe(p: Params, trk: track_lib.Track, x: jax.Array) -> jax.Array:
    """The ``[39]`` observation of state ``x`` (layout in the module docstring)."""
    angle = -x[XI]  # TORCS: track heading minus car yaw
    head = jnp.stack([
        speed_x_kmh(x) / 300.0,
        angle / jnp.pi,
        track_pos(p, x),
        x[VY] * KMH / 300.0,
        jnp.zeros((), jnp.float32),  # speedZ: the track is flat
        x[RPM] / 1e4,
    ])
    return jnp.concatenate([
        head, x[WHEELS] / 100.0, range_finders(p, trk, x) / RANGE_M, x[TP_HIST], x[RPM_HIST],
    ]).astype(jnp.float32)


def reward(p: Params, x: jax.Array, x_next: jax.Array) -> jax.Array:
    """The original's reward at ``x_next``: -200 off the track once judged, else progress.

    A step from an already terminated (frozen) state earns 0.
    """
    r = jnp.where(off_track_end(p, x_next), p.off_track_reward, progress_reward(p, x_next))
    return jnp.where(x[FROZEN] > 0.5, 0.0, r)


def step_stats(p: Params, trk: track_lib.Track, x, x_next) -> dict[str, jax.Array]:
    """Per-step statistics (see ``RacecarEnv.step_stat_reductions``)."""
    lap = trk.total_length
    s0, s1 = x[S], x_next[S]
    crossed = (s0 < lap) & (s1 >= lap) & (x[FROZEN] < 0.5)
    frac = (lap - s0) / jnp.maximum(s1 - s0, 1e-6)
    lap_time = jnp.where(crossed, (x[STEP] + frac) * p.dt, jnp.inf)
    return {
        "lap_time": lap_time,
        "progress_m": s1,
        "off_track_steps": (jnp.abs(track_pos(p, x_next)) > 1.0).astype(jnp.float32),
        "top_speed_kmh": speed_x_kmh(x_next),
    }


def initial_state(p: Params, s=0.0, n=0.0, xi=0.0, speed_kmh=0.0) -> jax.Array:
    """A state at rest or rolling straight at ``speed_kmh``; the window holds its values."""
    vx = jnp.asarray(speed_kmh, jnp.float32) / KMH
    rpm = p.rpm_signal_scale * engine_rpm(p, vx, gear_index(p, vx))
    head = jnp.stack([jnp.asarray(v, jnp.float32) for v in (s, n, xi)] + [
        vx, jnp.zeros(()), jnp.zeros(()), jnp.zeros(())])
    tp = jnp.asarray(n, jnp.float32) / (0.5 * p.track_width)
    spins = jnp.full((4,), 1.0) * vx / p.wheel_radius
    return jnp.concatenate([
        head, jnp.full((WINDOW,), 1.0) * tp, jnp.full((WINDOW,), 1.0) * rpm / 1e4, rpm[None],
        spins, jnp.zeros((1,)),
    ]).astype(jnp.float32)


def sample_initial_state(p: Params, key: jax.Array) -> jax.Array:
    """On the start line (``s = 0``) with small random offset, heading and speed."""
    k1, k2, k3 = jax.random.split(key, 3)
    n = jax.random.uniform(k1, (), minval=-p.init_offset, maxval=p.init_offset)
    xi = jax.random.uniform(k2, (), minval=-p.init_heading, maxval=p.init_heading)
    v = jax.random.uniform(k3, (), minval=0.0, maxval=p.init_speed_kmh)
    n, xi, v = computed_once(jnp.stack([n, xi, v]))  # not re-drawn in every kernel
    return initial_state(p, p.start_s, n, xi, v)


class RacecarEnv(PureEnv):
    """brax ``Env`` of the TORCS-like racecar.

    ``RacecarEnv(max_seconds=150.0, track="speedway", car=None, **param_overrides)``;
    ``max_seconds`` sets ``episode_steps = round(max_seconds / params.dt)``; ``track`` is
    ``"speedway"`` (about 2050 m, the paper's CG Speedway stand-in), ``"short"`` (about
    654 m, for CPU budgets: the prior laps it in about 27.5 s) or ``"g-track-1"`` (the
    real CG Speedway 1, read from the installed TORCS data), see
    :data:`envs_jax.track.TRACK_NAMES`. ``car`` picks a set of parameter overrides from
    :data:`CARS`: ``"generic"`` (the defaults) or ``"scr"`` (TORCS' SCR car,
    :data:`SCR_CAR`); None: ``"scr"`` on a TORCS track, else ``"generic"``. Keyword
    overrides apply on top of the car's.
    """

    name = "racecar"
    obs_size = OBS_SIZE
    act_size = ACTION_SIZE
    state_size = STATE_SIZE
    episode_steps = round(150.0 / DT)
    step_stat_reductions: ClassVar[dict[str, str]] = {
        "lap_time": "min", "progress_m": "max", "off_track_steps": "sum", "top_speed_kmh": "max",
    }

    def __init__(self, params: Params | None = None, max_seconds: float = 150.0,
                 track: str = "speedway", car: str | None = None, **overrides):
        if params is not None and overrides:
            raise ValueError("racecar: pass either params or keyword overrides, not both")
        if car is None:  # TORCS' own tracks come with TORCS' car
            car = "scr" if track in track_lib.TORCS_TRACKS else "generic"
        if car not in CARS:
            raise ValueError(f"racecar: unknown car {car!r}; expected one of {list(CARS)}")
        if params is None:
            overrides = {**CARS[car], **overrides}
        try:
            seconds = float(max_seconds)
        except (TypeError, ValueError):
            raise ValueError(f"racecar: max_seconds must be a number, got {max_seconds!r}"
                             ) from None
        if not math.isfinite(seconds) or seconds < DT:
            raise ValueError(f"racecar: max_seconds must be finite and >= {DT}, got {seconds}")
        if track not in track_lib.TRACK_NAMES:
            raise ValueError(f"racecar: unknown track {track!r}; expected one of"
                             f" {list(track_lib.TRACK_NAMES)}")
        super().__init__(params if params is not None else make_params(**overrides))
        self.max_seconds = seconds
        self.track_name = track
        self.episode_steps = round(seconds / self.params.dt)
        self.track = track_lib.by_name(track, float(self.params.track_width))

    def sample_initial_state(self, key):
        """:func:`sample_initial_state`: ``key -> x0 [23]``."""
        return sample_initial_state(self.params, key)

    def next_state(self, x, u):
        """:func:`dynamics` on ``self.track``: ``x [23], u [3] -> x_next [23]``."""
        return dynamics(self.params, self.track, x, u)

    def observe(self, x):
        """:func:`observe` on ``self.track``: ``x [23] -> obs [39]``."""
        return observe(self.params, self.track, x)

    def reward(self, x, u, x_next):
        """:func:`reward`: ``x [23], x_next [23] -> []`` (``u`` unused)."""
        return reward(self.params, x, x_next)

    def terminated(self, x_next):
        """The ``FROZEN`` flag of ``x_next [23]`` (1.0: a rule of :func:`termination` hit)."""
        return x_next[FROZEN]

    def step_stats(self, x, u, x_next):
        """:func:`step_stats` of ``x -> x_next`` (``[23]`` each; scalars, ``u`` unused)."""
        return step_stats(self.params, self.track, x, x_next)

    @property
    def action_low(self):
        """Lowest ``[steer, accel, brake]``, ``[-1, 0, 0]`` (``[3]``)."""
        return jnp.array([-1.0, 0.0, 0.0], jnp.float32)

    @property
    def action_high(self):
        """Highest ``[steer, accel, brake]``, ``[1, 1, 1]`` (``[3]``)."""
        return jnp.array([1.0, 1.0, 1.0], jnp.float32)
