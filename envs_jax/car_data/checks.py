"""Checks every car-following data source passes: the layout, and the kinematics.

The kinematic check is the physics a gap must obey: the gap between two cars changes at
the speed difference of the SAME two cars, ``d gap_c / dt = v_c - v_{c+1}``. A recording
whose gap columns belong to another pair of cars (the mistake this check exists for)
fails it at once: its residual is as large as the speed differences themselves.
"""

from __future__ import annotations

import numpy as np

from envs_jax.car_data.layout import (
    CONTROLLED_CAR,
    EPISODE_ROWS,
    N_COLUMNS,
    POSITION_COLUMNS,
    SAMPLE_DT,
    SPEED_COLUMNS,
    column,
)

# A 10 s window is dropped when, for any of its four gaps, the rms of the kinematic
# residual exceeds this. Measured on the shared OpenACC files with the correct pairing, the
# per-window rms is bimodal: most pairs sit at 0.1-0.25 m/s (GNSS speed noise), a few
# pairs at 0.45-0.6 m/s (a receiver whose speed lags or is noisier); 0.4 separates them.
KINEMATIC_RMS_MAX = 0.4  # m/s
# ... or when one sample's gap jumps by more than this beyond what the speeds explain.
KINEMATIC_JUMP_MAX = 1.5  # m (a GNSS jump)


def check_episodes(episodes, source: str) -> np.ndarray:
    """Validated float32 ``[N, 100, 15]`` episodes, positions relative to car 4 at t = 0.

    Raises ``ValueError`` naming ``source`` for a wrong shape, non-finite values or no
    episode at all. The shift is done in float64 before the cast to float32 (float32 then
    keeps millimetres whatever the distance driven before the episode).
    """
    arr = np.asarray(episodes, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (EPISODE_ROWS, N_COLUMNS):
        raise ValueError(
            f"{source}: episodes must have shape (N, {EPISODE_ROWS}, {N_COLUMNS})"
            f" (x, v, a of cars 1..5 per 10 Hz sample), got {arr.shape}"
        )
    if arr.shape[0] == 0:
        raise ValueError(f"{source}: no episode")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{source}: non-finite value at episode {bad[0]}, row {bad[1]},"
                         f" column {bad[2]}")
    origin = arr[:, :1, column(CONTROLLED_CAR, "x")]  # [N, 1]
    arr[:, :, list(POSITION_COLUMNS)] -= origin[:, :, None]
    return arr.astype(np.float32)


def gap_rates(episodes) -> tuple[np.ndarray, np.ndarray]:
    """``(d gap / dt, speed difference)``, each ``[N, 99, 4]``, of episodes ``[N, 100, 15]``.

    Gap ``c`` (0-based) is ``x_c - x_{c+1}`` (car ``c+1`` follows car ``c`` in chain
    order); its rate over ``[t, t + dt]`` is the finite difference, compared with the
    trapezoidal mean of ``v_c - v_{c+1}`` over the same interval.
    """
    arr = np.asarray(episodes, np.float64)
    x = arr[..., list(POSITION_COLUMNS)]
    v = arr[..., list(SPEED_COLUMNS)]
    gap = x[..., :-1] - x[..., 1:]
    dv = v[..., :-1] - v[..., 1:]
    return np.diff(gap, axis=-2) / SAMPLE_DT, 0.5 * (dv[..., 1:, :] + dv[..., :-1, :])


def kinematic_residuals(episodes) -> np.ndarray:
    """``d gap/dt - (v_front - v_back)`` (m/s), ``[N, 99, 4]``; 0 for consistent data."""
    rate, dv = gap_rates(episodes)
    return rate - dv


def window_kinematics_ok(episodes) -> np.ndarray:
    """Per episode ``[N]`` bool: every gap moves with its own two cars' speed difference.

    Fails when a gap's residual rms over the window exceeds :data:`KINEMATIC_RMS_MAX` or a
    single sample's gap jumps more than :data:`KINEMATIC_JUMP_MAX` beyond the speeds.
    """
    res = kinematic_residuals(episodes)
    rms = np.sqrt(np.mean(res**2, axis=-2))  # [N, 4]
    jump = np.max(np.abs(res), axis=-2) * SAMPLE_DT  # [N, 4]
    return np.all((rms <= KINEMATIC_RMS_MAX) & (jump <= KINEMATIC_JUMP_MAX), axis=-1)


def kinematic_stats(episodes) -> dict:
    """Pooled ``{"corr", "rms"}`` of d gap/dt against the speed difference (all gaps, all
    samples): the number a reader checks to trust a data set (1 and 0 when exact)."""
    rate, dv = gap_rates(episodes)
    rate, dv = rate.ravel(), dv.ravel()
    corr = float(np.corrcoef(rate, dv)[0, 1]) if rate.size > 1 and dv.std() > 0 else float("nan")
    return {"corr": corr, "rms": float(np.sqrt(np.mean((rate - dv) ** 2)))}
