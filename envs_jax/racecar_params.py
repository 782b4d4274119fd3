"""The racecar's constants, state and observation layout, and its car parameters.

**Cars** (``car``, :data:`CARS`): ``"generic"`` is the defaults above (flat torque,
8500 rpm, ratios 80/52/44 rpm per km/h, 50 Hz, rpm from the road speed), on which the
CPU configs and the reproduction report were built. ``"scr"`` (:data:`SCR_CAR`) is
TORCS' SCR car, car1-trb1, calibrated against a real TORCS 1.3.7 SCR server on CG
Speedway 1: its gear ratios, final drive and wheel radius (109/69/51 rpm per km/h in
gears 1-3), red line 9152 rpm, torque curve (100 N m at rest: it launches), TORCS'
engine brake, the SCR server's rpm signal (10 x rad/s, 4.7% above rpm) and its 21 ms
mean control period, the practice grid 100 m behind the line, tyre mu 1.6, and 0.6 of
the driven wheels' slip in the rpm signal. That last number is fitted: it makes the
PID prior's throttle pulse as in TORCS, and sets the lap (0.55: 91.1 s, 0.6: 90.0 s,
0.65: 87.9 s; from 0.7 the pulsing runs away and the car crashes; 0.4 or less and the
prior holds 2nd or 1st gear). With it the prior laps the JAX ``g-track-1`` in 97.6 s
from the grid and 90.0 s flying (TORCS: 96.3 and 90.8 s, 90.0 s in another run) at a
mean 81 km/h (TORCS 81); but it holds a near constant 82-84 km/h where TORCS' car
ranges over 61-107 km/h (docs/torcs.md).
"""

from __future__ import annotations

import dataclasses
import itertools
import math

from flax import struct

from envs_jax import track as track_lib

RANGE_FINDER_DEG = (-45.0, -19.0, -12.0, -7.0, -4.0, -2.5, -1.7, -1.0, -0.5, 0.0,
                    0.5, 1.0, 1.7, 2.5, 4.0, 7.0, 12.0, 19.0, 45.0)
N_RANGE = len(RANGE_FINDER_DEG)
RANGE_M = 200.0
WINDOW = 5  # the PID prior's window (steps)
N_ORIGINAL_OBS = 29
OBS_SIZE = N_ORIGINAL_OBS + 2 * WINDOW
ACTION_SIZE = 3  # steer [-1, 1], accel [0, 1], brake [0, 1]
DT = 0.02  # s, 50 Hz control
KMH = 3.6  # (km/h) / (m/s)

# Observation layout (indices into the [39] observation).
OBS_SPEED_X, OBS_ANGLE, OBS_TRACK_POS, OBS_SPEED_Y, OBS_SPEED_Z, OBS_RPM = range(6)
OBS_WHEELS = slice(6, 10)
OBS_TRACK = slice(10, 29)
OBS_TP_HIST = slice(29, 29 + WINDOW)  # trackPos at t-1 ... t-5
OBS_RPM_HIST = slice(29 + WINDOW, 29 + 2 * WINDOW)  # rpm/1e4 at t-1 ... t-5

# Physical state layout (pipeline_state, float32 [STATE_SIZE]).
S, N, XI, VX, VY, R, STEP = range(7)
TP_HIST = slice(7, 7 + WINDOW)
RPM_HIST = slice(12, 12 + WINDOW)  # rpm / 1e4
RPM = 17
WHEELS = slice(18, 22)  # rad/s: FR, FL, RR, RL
FROZEN = 22  # 1.0 once the episode terminated (the state then stays put)
STATE_SIZE = 23


@struct.dataclass
class Params:
    """Constants of the car, the track width, the rules and the initial states."""

    # chassis
    mass: float = 1150.0  # kg
    yaw_inertia: float = 2000.0  # kg m^2
    cg_to_front: float = 1.4  # m (a)
    cg_to_rear: float = 1.2  # m (b): 54% of the weight on the driven rear axle
    half_track: float = 0.8  # m, for the left/right wheel speeds
    wheel_radius: float = 0.33  # m
    # tyres
    mu: float = 1.2  # friction coefficient
    cornering_front: float = 90000.0  # N/rad, front axle
    # N/rad, rear axle. Understeer (a/C_r < b/C_f), K = 2.8e-3 rad/(m/s^2) = 1.6 deg/g:
    # with the original prior's gains and one-step lag the steering loop needs it; at
    # 150000 (K = 1.7e-3) the prior weaves and leaves the track in the first corner.
    cornering_rear: float = 200000.0
    slip_stiffness: float = 15.0  # longitudinal force per unit slip ratio, / F_z
    v_min_slip: float = 3.0  # m/s, see the module docstring
    # steering, engine, gearbox, brakes, resistances
    steer_lock: float = 0.366519  # rad at steer = 1 (TORCS' SCR car)
    torque_max: float = 450.0  # N m
    power_max: float = 250000.0  # W
    idle_rpm: float = 1000.0
    redline_rpm: float = 8500.0
    # engine rpm per km/h of speedX in gears 1..6 (wheel and final drive included)
    rpm_per_kmh: tuple = (80.0, 52.0, 44.0, 36.0, 30.0, 25.0)
    # a torque curve instead of min(torque_max, power_max / omega): N m at rpm points,
    # linearly interpolated (both empty: the flat curve); times drivetrain_efficiency
    torque_curve_rpm: tuple = ()
    torque_curve_nm: tuple = ()
    drivetrain_efficiency: float = 1.0
    # how much of the driven wheels' slip the engine's rpm sees: 0, rpm follows the road
    # speed; 1, it follows the rear wheels' spin (as in TORCS, where the rpm signal then
    # jumps with the throttle, see :func:`dynamics`)
    rpm_slip: float = 0.0
    spin_lag: float = 1.0  # see :func:`dynamics`
    engine_brake: float = 0.0  # TORCS' "brake coefficient" (0.33 by default there)
    engine_max_rpm: float = 10000.0  # TORCS' "revs maxi", where the engine brake is full
    # the rpm signal (observation, prior) per engine rpm: TORCS' SCR server reports
    # 10 x the engine's rad/s, i.e. rpm x 10 x 2 pi / 60 = 1.047 rpm
    rpm_signal_scale: float = 1.0
    shift_kmh: tuple = (50.0, 80.0, 110.0, 140.0, 170.0)  # upshift speeds
    brake_force: float = 14000.0  # N at brake = 1 (before the friction limit)
    brake_front: float = 0.6  # front share of the brake force
    drag_area: float = 0.7  # m^2, Cd * A
    air_density: float = 1.2  # kg/m^3
    rolling_coef: float = 0.015
    gravity: float = 9.81
    # integration: the control period (TORCS' SCR server: 20 and 22 ms in turn) and the
    # sub-steps of semi-implicit Euler within it
    dt: float = DT
    substeps: int = 4
    # track and rules
    track_width: float = track_lib.SPEEDWAY_WIDTH  # m
    judge_start_steps: int = 100
    off_track_reward: float = -200.0
    # initial state: s = 0, n ~ U(+-init_offset), xi ~ U(+-init_heading),
    # speed ~ U(0, init_speed_kmh)
    init_offset: float = 1.0  # m
    init_heading: float = 0.05  # rad
    init_speed_kmh: float = 0.0
    # where the car starts: arc length from the line (TORCS' practice grid: 100 m behind
    # it, -100); the first lap ends at the first crossing of the line after one lap
    start_s: float = 0.0


PARAM_NAMES = tuple(f.name for f in dataclasses.fields(Params))


def _scr_rpm_per_kmh(ratios, final_drive, wheel_radius):
    """Engine rpm per km/h: gear ratio x final drive x wheel rpm per km/h."""
    wheel_rpm = 60.0 / (2.0 * math.pi * wheel_radius) / KMH
    return tuple(round(g * final_drive * wheel_rpm, 2) for g in ratios)


# TORCS' SCR car (car1-trb1): gears 3.0/1.9/1.4/1.1/0.9/0.77 and a 4.5 final drive,
# wheels of 18-inch rims with 330 mm x 30% tyres (0.3276 m), red line 9152 rpm, idle
# 900 rpm, its torque curve, gearbox x differential efficiency 0.957 x 0.9625, drag
# Cx 0.35 x 1.92 m^2; the SCR server's 48 Hz ticks; the practice grid 100 m behind the
# line. The rpm signal sees the rear wheels' slip, as TORCS' does.
SCR_CAR = {
    "rpm_per_kmh": _scr_rpm_per_kmh((3.0, 1.9, 1.4, 1.1, 0.9, 0.77), 4.5, 0.3276),
    "wheel_radius": 0.3276,
    "redline_rpm": 9152.0,
    "idle_rpm": 900.0,
    "torque_curve_rpm": (0.0, 1000.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0, 7000.0,
                         8000.0, 9000.0, 10000.0),
    "torque_curve_nm": (100.0, 160.0, 190.0, 280.0, 350.0, 405.0, 443.0, 465.0, 483.0,
                        415.0, 360.0),
    "drivetrain_efficiency": 0.957 * 0.9625,
    "drag_area": 0.35 * 1.92,
    "dt": 0.021,
    "rpm_slip": 0.6,
    "engine_brake": 0.33,
    "engine_max_rpm": 10000.0,
    "rpm_signal_scale": 10.0 * 2.0 * math.pi / 60.0,
    "mu": 1.6,
    "start_s": -100.0,
}
CARS = {"generic": {}, "scr": SCR_CAR}
_INT_PARAMS = ("substeps", "judge_start_steps")
_SIGNED_PARAMS = ("off_track_reward", "start_s")
_NONNEG_PARAMS = ("init_offset", "init_heading", "init_speed_kmh", "rolling_coef",
                  "drag_area", "judge_start_steps", "rpm_slip")


def _check_tuple(name: str, value, n: int, increasing: bool) -> tuple:
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise ValueError(f"racecar: parameter {name!r} must be a list of {n} numbers,"
                         f" got {value!r}") from None
    ok = len(v) == n and all(math.isfinite(x) and x > 0 for x in v)
    pairs = list(itertools.pairwise(v))
    ok = ok and all((b > a) if increasing else (b < a) for a, b in pairs)
    if not ok:
        order = "increasing" if increasing else "decreasing"
        raise ValueError(f"racecar: parameter {name!r} must be {n} positive {order} numbers,"
                         f" got {value!r}")
    return v


def make_params(**overrides) -> Params:
    """``Params`` with some fields replaced; unknown names and bad values are errors."""
    unknown = sorted(set(overrides) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(
            f"racecar: unknown parameter(s) {unknown}; expected some of {list(PARAM_NAMES)}"
        )
    out = {}
    for name, value in overrides.items():
        if name == "rpm_per_kmh":
            out[name] = _check_tuple(name, value, 6, increasing=False)
            continue
        if name == "shift_kmh":
            out[name] = _check_tuple(name, value, 5, increasing=True)
            continue
        if name in ("torque_curve_rpm", "torque_curve_nm"):
            out[name] = _check_curve(name, value)
            continue
        if name in _INT_PARAMS:
            if isinstance(value, bool) or not isinstance(value, int) or value < 0 or (
                    name == "substeps" and value < 1):
                raise ValueError(f"racecar: parameter {name!r} must be an integer"
                                 f" {'>= 1' if name == 'substeps' else '>= 0'}, got {value!r}")
            out[name] = value
            continue
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"racecar: parameter {name!r} must be a number, got {value!r}"
                             ) from None
        if not math.isfinite(v):
            raise ValueError(f"racecar: parameter {name!r} must be finite, got {v}")
        if name not in _SIGNED_PARAMS and (v < 0 or (v == 0 and name not in _NONNEG_PARAMS)):
            what = ">= 0" if name in _NONNEG_PARAMS else "> 0"
            raise ValueError(f"racecar: parameter {name!r} must be {what}, got {v}")
        if name in ("brake_front", "drivetrain_efficiency") and v > 1:
            raise ValueError(f"racecar: parameter {name!r} must be in [0, 1], got {v}")
        if name == "brake_front" and v > 1:
            raise ValueError(f"racecar: parameter 'brake_front' must be in [0, 1], got {v}")
        out[name] = v
    n_rpm = len(out.get("torque_curve_rpm", ()))
    if n_rpm != len(out.get("torque_curve_nm", ())) or n_rpm == 1:
        raise ValueError("racecar: 'torque_curve_rpm' and 'torque_curve_nm' must be given"
                         f" together with as many numbers (>= 2), got {n_rpm} and"
                         f" {len(out.get('torque_curve_nm', ()))}")
    if n_rpm and any(b <= a for a, b in itertools.pairwise(out["torque_curve_rpm"])):
        raise ValueError("racecar: 'torque_curve_rpm' must be increasing, got"
                         f" {out['torque_curve_rpm']}")
    return Params(**out)


def _check_curve(name: str, value) -> tuple:
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise ValueError(f"racecar: parameter {name!r} must be a list of numbers, got"
                         f" {value!r}") from None
    if not all(math.isfinite(x) and x >= 0 for x in v):
        raise ValueError(f"racecar: parameter {name!r} must be numbers >= 0, got {value!r}")
    return v
