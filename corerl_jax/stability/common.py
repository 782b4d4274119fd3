"""Shared constants and small validators of the stability analyses (``corerl_jax.stability``)."""

from __future__ import annotations

import math

import numpy as np

STATE_NAMES = ("x", "x_dot", "theta", "theta_dot")
X_INDEX, THETA_INDEX = 0, 2
# The state box of the set C (half-widths of |x|, |x_dot|, |theta|, |theta_dot|). d does not
# depend on x or x_dot at all (Euler kinematics are exact and the cartpole has no friction),
# so only the theta and theta_dot limits matter for C_D. |theta| <= 0.5: the initial-state
# range and the range over which check_stabilizes verifies the prior; the prior's own
# trajectories from theta0 = +-0.5 reach |x| 4.05 (500 steps), |x_dot| 2.29, |theta_dot| 1.39,
# so x uses check_stabilizes' X_BOUND = 5 and the velocities about twice the prior's reach.
DEFAULT_BOX = (5.0, 3.0, 0.5, 3.0)
DEFAULT_LAMS = (0.0, 1.0, 2.0, 4.0, 8.0, 16.0)
DEFAULT_SAMPLES = 200_000
DEFAULT_STARTS = 256
DEFAULT_ASCENT_STEPS = 200
DEFAULT_SEED = 0
TRAJECTORY_STATES = 1000  # initial states for the along-trajectory |d| statistics
DPI = 120
_ASCENT_ETA = (0.25, 1e-5)  # first and last step, as a fraction of the box width


def _nonneg(name: str, v, allow_inf: bool = False) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number >= 0, got {v!r}") from None
    if math.isnan(v) or v < 0 or (math.isinf(v) and not allow_inf):
        raise ValueError(f"{name} must be finite and >= 0, got {v}")
    return v


def _spd_sqrt(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ev, V = np.linalg.eigh(P)
    return (V * np.sqrt(ev)) @ V.T, (V / np.sqrt(ev)) @ V.T



def _lams(lams) -> np.ndarray:
    lam = np.asarray(lams, dtype=np.float64)
    if not np.all(np.isfinite(lam)) or np.any(lam < 0):
        raise ValueError(f"lams must be finite and >= 0, got {lam}")
    return lam

