"""Linear state-feedback priors and their synthesis (LQR and H-infinity), for any plant.

:class:`LinearPrior` is ``u = clip(K @ s, -u_max, u_max)``, with ``u = +K s`` everywhere
(python-control writes ``-K``), so the closed loop is ``A + B K``. H-infinity (paper sec.
5, appendix F), discrete time, full information: ``x+ = A x + B1 w + B2 u``,
``z = C1 x + D12 u``, ``D12' C1 = 0``, ``D12' D12 > 0``. With ``B = [B1 B2]`` and
``Rt = blockdiag(-gamma^2 I, D12' D12)``,

    P = C1'C1 + A'PA - A'PB (Rt + B'PB)^{-1} B'PA,
    M = P + P B1 (gamma^2 I - B1'P B1)^{-1} B1'P,   K = -(D12'D12 + B2'M B2)^{-1} B2'M A;

``gamma`` is admissible (``||T_wz||_inf <= gamma``) when ``P >= 0`` exists with
``gamma^2 I - B1'P B1 > 0`` and ``A + B2 K`` Schur stable. The design is at
``gamma_min * (1 + gamma_margin)``: at ``gamma_min`` ``P`` blows up.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg
from flax import struct

DEFAULT_GAMMA_MARGIN = 0.1
DEFAULT_GAMMA_TOL = 1e-4

# Admissibility tolerances of the Riccati solution.
_RESIDUAL_TOL = 1e-8  # relative Riccati residual
_PSD_TOL = 1e-9  # relative, on the smallest eigenvalue of P


# =====================================================================================
# The prior pytree
# =====================================================================================
@struct.dataclass
class LinearPrior:
    """``u = clip(K @ s, -u_max, u_max)``: float32 ``K [A, n]`` (``u = +K s``), ``u_max [A]``."""

    K: jax.Array
    u_max: jax.Array

    def __call__(self, obs: jax.Array) -> jax.Array:
        return prior_action(self, obs)

    def linear_feedback(self):
        """The law about the origin, as a ``LinearFeedback``."""
        from corerl_jax.priors.feedback import LinearFeedback

        K = np.asarray(self.K, np.float64)
        u = np.asarray(self.u_max, np.float64)
        return LinearFeedback(K=K, obs0=np.zeros(K.shape[1]), u0=np.zeros(K.shape[0]),
                              low=-u, high=u)


def prior_action(prior: LinearPrior, obs: jax.Array) -> jax.Array:
    """``obs [n] -> u [A]``; vmap for batches."""
    obs = jnp.asarray(obs)
    if obs.ndim != 1 or obs.shape[0] != prior.K.shape[-1]:
        raise ValueError(
            f"prior_action: obs must have shape ({prior.K.shape[-1]},) (vmap over a batch), "
            f"got {obs.shape}"
        )
    # HIGHEST: the certificate's claims assume u = K s in float32; a GPU's default (TF32)
    # would round K and s to a 10-bit mantissa (the CPU computes float32 either way)
    u = jnp.matmul(prior.K, obs, precision=jax.lax.Precision.HIGHEST)
    return jnp.clip(u, -prior.u_max, prior.u_max)


def make_linear_prior(K, u_max) -> LinearPrior:
    """Validated :class:`LinearPrior` from a gain ``[A, n]`` and a bound (scalar or ``[A]``)."""
    K = np.asarray(K, dtype=np.float64)
    if K.ndim != 2 or K.size == 0:
        raise ValueError(f"LinearPrior: K must be a 2-D [A, n] array, got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise ValueError("LinearPrior: K must be finite")
    u = np.asarray(u_max, dtype=np.float64)
    if u.ndim == 0:
        u = np.full(K.shape[0], float(u))
    if u.shape != (K.shape[0],):
        raise ValueError(
            f"LinearPrior: u_max must be a scalar or have shape ({K.shape[0]},), got {u.shape}"
        )
    if not np.all(np.isfinite(u)) or np.any(u <= 0):
        raise ValueError(f"LinearPrior: u_max must be finite and > 0, got {u}")
    return LinearPrior(K=jnp.asarray(K, jnp.float32), u_max=jnp.asarray(u, jnp.float32))


# =====================================================================================
# Shape checks
# =====================================================================================
def as_matrix(name: str, M, rows: int | None = None, cols: int | None = None) -> np.ndarray:
    """``M`` as a finite float64 2-D array of the given shape, else ``ValueError`` naming it."""
    M = np.asarray(M, dtype=np.float64)
    if M.ndim != 2:
        raise ValueError(f"{name} must be a 2-D matrix, got shape {M.shape}")
    if (rows is not None and M.shape[0] != rows) or (cols is not None and M.shape[1] != cols):
        want = f"({'?' if rows is None else rows}, {'?' if cols is None else cols})"
        raise ValueError(f"{name} must have shape {want}, got {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name} must be finite")
    return M


def checked_number(name: str, value, ok, what: str) -> float:
    """``float(value)`` if finite and ``ok(value)``, else ``ValueError`` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number {what}, got {value!r}") from None
    if not math.isfinite(v) or not ok(v):
        raise ValueError(f"{name} must be finite and {what}, got {v}")
    return v


def spectral_radius(M: np.ndarray) -> float:
    """``max |eig(M)|`` (< 1: the discrete closed loop ``M`` is Schur stable)."""
    return float(np.max(np.abs(np.linalg.eigvals(M))))


# =====================================================================================
# LQR
# =====================================================================================
def lqr_gain(A, B, Q, R) -> np.ndarray:
    """Discrete-time LQR gain ``K [m, n]`` (``u = +K x``), minimising ``sum x'Qx + u'Ru``.

    ``A [n, n]``, ``B [n, m]``, ``Q`` symmetric PSD, ``R`` PD; ``K = -(R + B'PB)^{-1} B'PA``.
    """
    A = as_matrix("A", A)
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"A must be square, got shape {A.shape}")
    B = as_matrix("B", B, rows=n)
    m = B.shape[1]
    Q = as_matrix("Q", Q, rows=n, cols=n)
    R = as_matrix("R", R, rows=m, cols=m)
    if not np.allclose(Q, Q.T) or np.linalg.eigvalsh((Q + Q.T) / 2).min() < -1e-12:
        raise ValueError("Q must be symmetric positive semidefinite")
    if not np.allclose(R, R.T) or np.linalg.eigvalsh((R + R.T) / 2).min() <= 0:
        raise ValueError("R must be symmetric positive definite")
    # imported here: python-control (with scipy.signal) takes 2 s to import, and only the
    # LQR design needs it
    import control

    K, _, _ = control.dlqr(A, B, Q, R)
    return -np.asarray(K, dtype=np.float64)


# =====================================================================================
# H-infinity state feedback
# =====================================================================================
@dataclasses.dataclass(frozen=True)
class HinfRiccati:
    """The game Riccati equation at one ``gamma`` (float64); ``P``, ``K`` None if it failed."""

    gamma: float
    admissible: bool
    reason: str
    P: np.ndarray | None = None
    K: np.ndarray | None = None
    residual: float = math.inf  # relative Riccati residual
    closed_loop_radius: float = math.inf  # spectral radius of A + B2 K
    w_margin: float = -math.inf  # lambda_min(gamma^2 I - B1'P B1) / gamma^2


@dataclasses.dataclass(frozen=True)
class HinfResult:
    """Result of :func:`hinf_state_feedback` (float64): ``K [m2, n]`` (``u = +K x``), ``P [n, n]``.

    ``gamma = gamma_min * (1 + gamma_margin)``; ``gamma_lower`` the largest inadmissible
    level found; ``closed_loop_radius`` of ``A + B2 K``; ``riccati_residual`` (relative).
    """

    K: np.ndarray
    P: np.ndarray
    gamma: float
    gamma_min: float
    gamma_lower: float
    closed_loop_radius: float
    riccati_residual: float


def plant_matrices(A, B1, B2, C1, D12):
    """(A, B1, B2, C1, D12) as float64 matrices of consistent shapes, else ``ValueError``."""
    A = as_matrix("A", A)
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"A must be square, got shape {A.shape}")
    B1 = as_matrix("B1", B1, rows=n)
    B2 = as_matrix("B2", B2, rows=n)
    C1 = as_matrix("C1", C1, cols=n)
    D12 = as_matrix("D12", D12, rows=C1.shape[0], cols=B2.shape[1])
    return A, B1, B2, C1, D12


def check_hinf_plant(A, B1, B2, C1, D12):
    """Validated float64 (A, B1, B2, C1, D12) of a full-information H-infinity plant."""
    A, B1, B2, C1, D12 = plant_matrices(A, B1, B2, C1, D12)
    if not np.any(B1):
        raise ValueError("B1 must be nonzero (no disturbance: use lqr_gain)")
    cross = D12.T @ C1
    if np.linalg.norm(cross) > 1e-12 * max(1.0, np.linalg.norm(D12) * np.linalg.norm(C1)):
        raise ValueError("D12'C1 must be zero (no cross term between state and input cost)")
    R = D12.T @ D12
    if np.linalg.eigvalsh(R).min() <= 1e-12 * max(1.0, np.linalg.norm(R)):
        raise ValueError("D12'D12 must be positive definite (every input is penalized)")
    return A, B1, B2, C1, D12


def _riccati_residual(A, B, Q, Rt, P) -> float:
    APB = A.T @ P @ B
    rhs = Q + A.T @ P @ A - APB @ np.linalg.solve(Rt + B.T @ P @ B, APB.T)
    scale = np.linalg.norm(Q) + np.linalg.norm(A.T @ P @ A) + np.linalg.norm(P)
    return float(np.linalg.norm(rhs - P) / max(scale, 1e-300))


def _solve_game_riccati(A, B1, B2, C1, D12, gamma) -> HinfRiccati:
    m1 = B1.shape[1]
    B = np.hstack([B1, B2])
    Q = C1.T @ C1
    Rt = scipy.linalg.block_diag(-(gamma**2) * np.eye(m1), D12.T @ D12)
    # scipy's solver works on the extended symplectic pencil (QZ), which does not need
    # Rt > 0; it can still fail or be inaccurate close to gamma_min, so both balancing
    # choices are tried and the residual decides.
    best, err = None, "no solution"
    for balanced in (True, False):
        try:
            P = scipy.linalg.solve_discrete_are(A, B, Q, Rt, balanced=balanced)
        except (np.linalg.LinAlgError, ValueError) as e:
            err = f"Riccati solver failed: {e}"
            continue
        if not np.all(np.isfinite(P)):
            err = "Riccati solution not finite"
            continue
        P = (P + P.T) / 2
        try:
            res = _riccati_residual(A, B, Q, Rt, P)
        except np.linalg.LinAlgError:
            continue
        if best is None or res < best[1]:
            best = (P, res)
        if res <= _RESIDUAL_TOL:
            break
    if best is None:
        return HinfRiccati(gamma=gamma, admissible=False, reason=err)
    P, res = best
    W = gamma**2 * np.eye(m1) - B1.T @ P @ B1
    w_margin = float(np.linalg.eigvalsh((W + W.T) / 2).min() / gamma**2)
    eig_p = np.linalg.eigvalsh(P)
    psd = eig_p.min() >= -_PSD_TOL * max(1.0, eig_p.max())
    K = None
    radius = math.inf
    if psd and w_margin > 0:  # then M >= P >= 0 and the solve below is well posed
        M = P + P @ B1 @ np.linalg.solve(W, B1.T @ P)
        K = -np.linalg.solve(D12.T @ D12 + B2.T @ M @ B2, B2.T @ M @ A)
        radius = spectral_radius(A + B2 @ K)
    if res > _RESIDUAL_TOL:
        reason = f"Riccati residual {res:.2e} > {_RESIDUAL_TOL:.0e}"
    elif not psd:
        reason = f"P not positive semidefinite (lambda_min {eig_p.min():.3e})"
    elif w_margin <= 0:
        reason = f"gamma^2 I - B1'P B1 not positive definite (margin {w_margin:.3e})"
    elif radius >= 1.0:
        reason = f"closed loop A + B2 K not Schur stable (radius {radius:.6f})"
    else:
        reason = ""
    return HinfRiccati(
        gamma=float(gamma),
        admissible=not reason,
        reason=reason or "admissible",
        P=P,
        K=K,
        residual=res,
        closed_loop_radius=radius,
        w_margin=w_margin,
    )


def solve_hinf_riccati(A, B1, B2, C1, D12, gamma: float) -> HinfRiccati:
    """The game Riccati equation at one ``gamma > 0`` and its admissibility.

    ``B1 [n, m1]`` disturbance, ``B2 [n, m2]`` control, ``C1 [p, n]``, ``D12 [p, m2]``.
    Never raises for an inadmissible ``gamma`` (see :class:`HinfRiccati`).
    """
    A, B1, B2, C1, D12 = check_hinf_plant(A, B1, B2, C1, D12)
    gamma = checked_number("gamma", gamma, lambda v: v > 0, "> 0")
    return _solve_game_riccati(A, B1, B2, C1, D12, gamma)


def hinf_state_feedback(
    A,
    B1,
    B2,
    C1,
    D12,
    *,
    gamma_tol: float = DEFAULT_GAMMA_TOL,
    gamma_margin: float = DEFAULT_GAMMA_MARGIN,
    gamma_max: float = 1e8,
) -> HinfResult:
    """H-infinity state feedback by bisection on ``gamma`` to relative width ``gamma_tol``.

    A ``gamma_margin`` > 0 keeps ``P`` finite and the gain moderate (it grows without bound
    at ``gamma_min``); a large one tends to LQR with ``Q = C1'C1``, ``R = D12'D12``. Raises
    ``ValueError`` if no level up to ``gamma_max`` is admissible.
    """
    A, B1, B2, C1, D12 = check_hinf_plant(A, B1, B2, C1, D12)
    gamma_tol = checked_number("gamma_tol", gamma_tol, lambda v: 0 < v <= 0.1, "in (0, 0.1]")
    gamma_margin = checked_number("gamma_margin", gamma_margin, lambda v: v >= 0, ">= 0")
    gamma_max = checked_number("gamma_max", gamma_max, lambda v: v > 0, "> 0")

    def admissible(g: float) -> bool:
        return _solve_game_riccati(A, B1, B2, C1, D12, g).admissible

    # Bracket [lo, hi]: lo inadmissible (or 0), hi admissible.
    g = 1.0
    if admissible(g):
        hi, lo = g, g / 2
        while admissible(lo):
            hi, lo = lo, lo / 2
            if lo < 1e-12:
                lo = 0.0
                break
    else:
        lo, hi = g, 2 * g
        while not admissible(hi):
            lo, hi = hi, 2 * hi
            if hi > gamma_max:
                raise ValueError(
                    f"no admissible H-infinity level gamma <= gamma_max = {gamma_max:g}: "
                    "is (A, B2) stabilizable?"
                )
    while hi - lo > gamma_tol * hi:
        mid = 0.5 * (lo + hi)
        if admissible(mid):
            hi = mid
        else:
            lo = mid
    gamma = hi * (1.0 + gamma_margin)
    sol = _solve_game_riccati(A, B1, B2, C1, D12, gamma)
    if not sol.admissible:  # would mean admissibility is not monotone in gamma
        raise RuntimeError(f"design level gamma = {gamma:g} is not admissible: {sol.reason}")
    return HinfResult(
        K=sol.K,
        P=sol.P,
        gamma=float(gamma),
        gamma_min=float(hi),
        gamma_lower=float(lo),
        closed_loop_radius=sol.closed_loop_radius,
        riccati_residual=sol.residual,
    )
