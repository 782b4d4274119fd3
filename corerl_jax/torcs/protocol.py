"""The SCR ("Simulated Car Racing") text protocol and the racecar's NumPy twins.

ASCII over UDP: ``SCR(init ...)``, then per tick ``(name v1 v2 ...)`` sensor groups
answered by an action message (``meta 1`` asks for a restart). Observation, reward and
termination are :mod:`envs_jax.racecar`'s, in NumPy.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence

import numpy as np

from envs_jax import racecar

IDENTIFIED = "***identified***"
SHUTDOWN = "***shutdown***"
RESTART = "***restart***"
DEFAULT_ID = "SCR"
ACTION_KEYS = ("accel", "brake", "gear", "steer", "clutch", "focus", "meta")
SHIFT_KMH = racecar.Params().shift_kmh  # the racecar's automatic gearbox
# The server calls the robot every 0.02 s of simulated time on a 0.002 s clock, which in
# floating point gives ticks of 10 and 11 sim steps in turn: 20 and 22 ms, 48 Hz.
CONTROL_PERIOD_S = 0.021
# A car standing still reads a small negative speedX (-0.0067 km/h on CG Speedway 1);
# below this speed it is at rest, not moving backwards (the no-progress rule).
REST_KMH = 0.1
NEUTRAL_ACTION = (0.0, 0.0, 0.0)  # steer, accel, brake during the start hold
OBSERVATION_LAYOUT = racecar.OBSERVATION_LAYOUT  # the SCR sensors' scalings
_GROUP = re.compile(r"\(([^()\s]+)((?:\s+[^()\s]+)*)\s*\)")


def init_message(angles: Sequence[float] = racecar.RANGE_FINDER_DEG, sid: str = DEFAULT_ID) -> str:
    """``SCR(init -45 -19 ... 45)``: the identification string with 19 sensor angles."""
    if len(angles) != racecar.N_RANGE:
        raise ValueError(f"init_message: expected {racecar.N_RANGE} angles, got {len(angles)}")
    if not sid or any(c.isspace() or c in "()" for c in sid):
        raise ValueError(f"init_message: bad client id {sid!r}")
    return f"{sid}(init {' '.join(f'{float(a):g}' for a in angles)})"


def parse_sensors(message: str) -> dict[str, float | list[float]]:
    """``"(angle 0.1)(track 1 2)"`` -> ``{"angle": 0.1, "track": [1.0, 2.0]}``; else ValueError."""
    out: dict[str, float | list[float]] = {}
    for name, rest in _GROUP.findall(message):
        try:
            vals = [float(v) for v in rest.split()]
        except ValueError:
            raise ValueError(f"SCR sensor {name!r}: not numbers: {rest.strip()!r}") from None
        out[name] = vals[0] if len(vals) == 1 else vals
    if not out:
        raise ValueError(f"not an SCR sensor message: {message[:80]!r}")
    return out


def format_action(action: Mapping[str, float]) -> str:
    """An action dict as an SCR message; missing keys are 0 (gear 1), unknown keys raise."""
    unknown = sorted(set(action) - set(ACTION_KEYS))
    if unknown:
        raise ValueError(f"SCR action: unknown key(s) {unknown}; expected {list(ACTION_KEYS)}")
    parts = []
    for key in ACTION_KEYS:
        v = action.get(key, 1 if key == "gear" else 0)
        v = int(v) if key in ("gear", "meta") else float(v)
        parts.append(f"({key} {v:g})" if isinstance(v, float) else f"({key} {v})")
    return "".join(parts)


def gear_for_speed(speed_kmh: float, shifts: Sequence[float] = SHIFT_KMH) -> int:
    """Gear 1..6 of the automatic gearbox (upshift at 50/80/110/140/170 km/h)."""
    return 1 + sum(speed_kmh > s for s in shifts)


def torcs_action(u: Sequence[float], speed_kmh: float, restart: bool = False) -> dict:
    """An action ``[steer, accel, brake]`` as an SCR action dict (clipped, gear by speed)."""
    u = np.asarray(u, np.float64)
    if u.shape != (racecar.ACTION_SIZE,) or not np.all(np.isfinite(u)):
        raise ValueError(f"action must be 3 finite numbers [steer, accel, brake], got {u}")
    return {"accel": float(np.clip(u[1], 0, 1)), "brake": float(np.clip(u[2], 0, 1)),
            "gear": gear_for_speed(speed_kmh), "steer": float(np.clip(u[0], -1, 1)),
            "clutch": 0.0, "focus": 0, "meta": int(restart)}


def _vector(sensors: Mapping, name: str, n: int) -> np.ndarray:
    if name not in sensors:
        raise ValueError(f"SCR sensors: {name!r} missing")
    v = np.atleast_1d(np.asarray(sensors[name], np.float64))
    if v.shape != (n,):
        raise ValueError(f"SCR sensors: {name!r} must have {n} values, got {v.size}")
    return v


def original_observation(sensors: Mapping) -> np.ndarray:
    """The original's 29 scaled values (``[29]`` float32) from parsed SCR sensors."""
    parts = [_vector(sensors, name, n) / scale
             for name, n, scale in OBSERVATION_LAYOUT[:8]]  # the window is the env's
    return np.concatenate(parts).astype(np.float32)


class Window:
    """The PID prior's window: trackPos and rpm/1e4 of the previous 5 steps, newest first."""

    def __init__(self):
        self.tp = np.zeros(racecar.WINDOW, np.float32)
        self.rpm = np.zeros(racecar.WINDOW, np.float32)

    def reset(self, obs29: np.ndarray) -> None:
        """Fill the window with ``obs29 [29]``'s trackPos and rpm/1e4."""
        self.tp[:] = obs29[racecar.OBS_TRACK_POS]
        self.rpm[:] = obs29[racecar.OBS_RPM]

    def push(self, obs29: np.ndarray) -> None:
        """Shift in ``obs29 [29]``'s values as the newest."""
        self.tp = np.concatenate([[obs29[racecar.OBS_TRACK_POS]], self.tp[:-1]]).astype(np.float32)
        self.rpm = np.concatenate([[obs29[racecar.OBS_RPM]], self.rpm[:-1]]).astype(np.float32)

    def observation(self, obs29: np.ndarray) -> np.ndarray:
        """The racecar's ``[39]`` observation: the 29 values then the window."""
        return np.concatenate([obs29, self.tp, self.rpm]).astype(np.float32)


def in_start_hold(sensors: Mapping) -> bool:
    """True before the start signal, while ``curLapTime < 0`` (about 48 ticks)."""
    return float(sensors.get("curLapTime", 0.0)) < 0.0


class LapClock:
    """Completed laps and race time; the first lap starts behind the line, from rest."""

    def __init__(self):
        self.laps: list[float] = []
        self._cur = None

    def update(self, sensors: Mapping) -> None:
        """Take the next sensor message into account."""
        cur = float(sensors.get("curLapTime", 0.0))
        if self._cur is not None and cur < self._cur - 1e-3:  # the clock restarted
            last = float(sensors.get("lastLapTime", 0.0))
            self.laps.append(last if last > 0 else self._cur)
        self._cur = cur

    @property
    def first(self) -> float:
        """The first completed lap (s, from the grid), NaN if none."""
        return self.laps[0] if self.laps else math.nan

    @property
    def best(self) -> float:
        """The fastest completed lap (s), NaN if none."""
        return min(self.laps) if self.laps else math.nan

    @property
    def race_time(self) -> float:
        """Seconds since the start signal (0 during the start hold)."""
        return sum(self.laps) + max(self._cur or 0.0, 0.0)


def progress_reward(sensors: Mapping) -> float:
    """``V cos(angle) - V |sin(angle)| - V |trackPos|`` with V = speedX (km/h)."""
    v, a, tp = float(sensors["speedX"]), float(sensors["angle"]), float(sensors["trackPos"])
    return v * math.cos(a) - abs(v * math.sin(a)) - v * abs(tp)


def reward_and_termination(sensors: Mapping, prev_damage: float, steps_before: int,
                           judge_start_steps: int = 100) -> tuple[float, bool, str]:
    """The original's reward and end rules: ``(reward, terminated, reason)``.

    Damage growth -1; after ``judge_start_steps`` off-track is -200 and ends, negative
    progress ends; facing backwards ends at any step. A car at rest (``|speedX| < REST_KMH``)
    makes no negative progress, as in the JAX racecar.
    """
    r = progress_reward(sensors)
    if float(sensors.get("damage", 0.0)) - prev_damage > 0:
        r = -1.0
    judged = steps_before > judge_start_steps
    if judged and abs(float(sensors["trackPos"])) > 1.0:
        return -200.0, True, "off_track"
    at_rest = abs(float(sensors["speedX"])) < REST_KMH
    if judged and not at_rest and progress_reward(sensors) < 0:
        return r, True, "no_progress"
    if math.cos(float(sensors["angle"])) < 0:
        return r, True, "backwards"
    return r, False, ""
