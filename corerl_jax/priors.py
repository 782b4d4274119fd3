"""Linear state-feedback control priors (LQR and H-infinity) for CORE-RL.

A prior is a saturated linear law ``u = clip(K @ s, -u_max, u_max)``.

**Sign convention (used everywhere in this project):** ``u = +K s``. Textbooks and
python-control write ``u = -K s``; every gain this module returns is already negated,
so the closed loop is ``A + B K`` and a prior needs no extra minus sign.

The gains are synthesized once at setup on the host in float64 NumPy/SciPy, from a
*crude* model (paper section 6.1: the linearized cartpole with wrong masses and pole
length). The result is a small pytree, :class:`LinearPrior`, that jits and vmaps (over
observations, and over a stack of priors).

H-infinity synthesis (paper section 5 and appendix F) is done here, in discrete time,
for the full-information plant

    x+ = A x + B1 w + B2 u,     z = C1 x + D12 u,     D12' C1 = 0,  D12' D12 > 0.

For a level ``gamma`` the game Riccati equation, with ``B = [B1 B2]`` and
``Rt = blockdiag(-gamma^2 I, D12' D12)``, is

    P = C1'C1 + A'PA - A'PB (Rt + B'PB)^{-1} B'PA,

and ``gamma`` is *admissible* when its stabilizing solution exists with ``P >= 0``,
``gamma^2 I - B1'P B1 > 0`` and a Schur-stable closed loop ``A + B2 K``, where

    M = P + P B1 (gamma^2 I - B1'P B1)^{-1} B1'P,   K = -(D12'D12 + B2'M B2)^{-1} B2'M A

(the state-feedback law: the disturbance moves after ``u``, and ``K`` equals the
``u`` rows of the joint saddle point). Then ``||T_wz||_inf <= gamma`` for the closed
loop. The smallest admissible level ``gamma_min`` is found by bisection and the design
uses ``gamma = gamma_min * (1 + gamma_margin)``: at ``gamma_min`` itself ``P`` blows up
and the gain is as aggressive as it can be.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence

import control
import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg
from flax import struct

from envs_jax import cartpole

# --- cartpole defaults (see docs/priors.md for the measurements behind them) ---------
# Signed relative error of the crude model: its cart mass, pole mass and pole
# half-length are (1 + DEFAULT_MODEL_ERROR) times the true ones (the paper's "about 60%
# error in the mass and length values"). Both priors stabilize the true cartpole here.
DEFAULT_MODEL_ERROR = 0.6
DEFAULT_STATE_WEIGHT = (1.0, 1.0, 1.0, 1.0)  # C1'C1 = diag(.), as dare(A, B, I, I)
DEFAULT_CONTROL_WEIGHT = 1.0  # D12'D12
DEFAULT_GAMMA_MARGIN = 0.1
DEFAULT_GAMMA_TOL = 1e-4
# Disturbance input B1 of the H-infinity design: "input" is B1 = B2 of the crude model
# (a force disturbance, which is how a mass error acts); "matlab" is the authors' MATLAB
# script's 0.001 * ones((4, 1)).
DISTURBANCES = ("input", "matlab")
KINDS = ("hinf", "lqr")

# --- what "stabilizes" means (see :func:`check_stabilizes`) --------------------------
STABILITY_HORIZON = 500  # steps simulated (5 episodes' worth)
THETA_TOL = 0.15  # rad: |theta_t| below this for every t from the episode end on
X_BOUND = 5.0  # m: |x_t| below this for every t
CONVERGENCE_RATIO = 0.5  # |s_500| <= 0.5 |s_100| (or below CONVERGED_NORM): no limit cycle
CONVERGED_NORM = 1e-3

# Admissibility tolerances of the Riccati solution.
_RESIDUAL_TOL = 1e-8  # relative Riccati residual
_PSD_TOL = 1e-9  # relative, on the smallest eigenvalue of P


# =====================================================================================
# The prior pytree
# =====================================================================================
@struct.dataclass
class LinearPrior:
    """Saturated linear state feedback ``u = clip(K @ s, -u_max, u_max)``.

    Attributes:
      K: gain, shape ``[A, n]``, float32, sign convention ``u = +K s``.
      u_max: saturation, shape ``[A]``, float32, > 0.
    """

    K: jax.Array
    u_max: jax.Array

    def __call__(self, obs: jax.Array) -> jax.Array:
        return prior_action(self, obs)


def prior_action(prior: LinearPrior, obs: jax.Array) -> jax.Array:
    """The prior's action for one observation: ``obs [n] -> u [A]``; vmap for batches."""
    obs = jnp.asarray(obs)
    if obs.ndim != 1 or obs.shape[0] != prior.K.shape[-1]:
        raise ValueError(
            f"prior_action: obs must have shape ({prior.K.shape[-1]},) (vmap over a batch), "
            f"got {obs.shape}"
        )
    return jnp.clip(prior.K @ obs, -prior.u_max, prior.u_max)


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


def _number(name: str, value, ok, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number {what}, got {value!r}") from None
    if not math.isfinite(v) or not ok(v):
        raise ValueError(f"{name} must be finite and {what}, got {v}")
    return v


def _spectral_radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


# =====================================================================================
# LQR
# =====================================================================================
def lqr_gain(A, B, Q, R) -> np.ndarray:
    """Discrete-time LQR gain (python-control ``dlqr``), sign convention ``u = +K x``.

    Minimises ``sum x'Qx + u'Ru`` for ``x+ = A x + B u``.

    Args:
      A: ``[n, n]``; B: ``[n, m]``; Q: ``[n, n]`` symmetric PSD; R: ``[m, m]`` PD.

    Returns:
      ``K [m, n]`` float64, ``K = -(R + B'PB)^{-1} B'PA`` with ``P`` from the DARE.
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
    K, _, _ = control.dlqr(A, B, Q, R)
    return -np.asarray(K, dtype=np.float64)


# =====================================================================================
# H-infinity state feedback
# =====================================================================================
@dataclasses.dataclass(frozen=True)
class HinfRiccati:
    """The game Riccati equation solved at one level ``gamma`` (all numpy float64).

    ``admissible`` says whether ``gamma`` is achievable; ``reason`` says why not.
    ``P [n, n]`` and ``K [m2, n]`` are ``None`` when the solver failed.
    """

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
    """Result of :func:`hinf_state_feedback` (numpy float64).

    Attributes:
      K: gain ``[m2, n]``, ``u = +K x``.
      P: Riccati solution ``[n, n]`` at ``gamma`` (``V(x) = x'Px``, paper appendix F).
      gamma: the design level, ``gamma_min * (1 + gamma_margin)``; ``||T_wz||_inf <= gamma``.
      gamma_min: smallest admissible level found (admissible, within ``gamma_tol``).
      gamma_lower: largest level found inadmissible (``gamma_min - gamma_lower`` is the
        bisection's final bracket).
      closed_loop_radius: spectral radius of ``A + B2 K`` on the design model.
      riccati_residual: relative residual of ``P``.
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
    """Unvalidated core of :func:`solve_hinf_riccati`."""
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
        radius = _spectral_radius(A + B2 @ K)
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
    """Solve the discrete game Riccati equation at one ``gamma`` and test admissibility.

    Args:
      A: ``[n, n]``; B1: ``[n, m1]`` disturbance input; B2: ``[n, m2]`` control input;
      C1: ``[p, n]``; D12: ``[p, m2]`` with ``D12'C1 = 0`` and ``D12'D12 > 0``.
      gamma: attenuation level > 0.

    Returns:
      :class:`HinfRiccati`; never raises for an inadmissible ``gamma``.
    """
    A, B1, B2, C1, D12 = check_hinf_plant(A, B1, B2, C1, D12)
    gamma = _number("gamma", gamma, lambda v: v > 0, "> 0")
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
    """Discrete-time H-infinity state-feedback synthesis by bisection on ``gamma``.

    Brackets the smallest admissible level by halving/doubling from 1, bisects it to
    relative width ``gamma_tol``, then designs at ``gamma_min * (1 + gamma_margin)``.
    A margin > 0 keeps ``P`` finite and well conditioned and the gain moderate (the
    gain grows without bound as ``gamma -> gamma_min``); ``gamma_margin -> inf`` tends
    to the LQR design with ``Q = C1'C1``, ``R = D12'D12``.

    Args:
      A, B1, B2, C1, D12: the plant, shapes as in :func:`solve_hinf_riccati`.
      gamma_tol: relative bisection tolerance, in ``(0, 0.1]``.
      gamma_margin: relative margin above ``gamma_min``, >= 0.
      gamma_max: give up (``ValueError``) if no level up to this is admissible.

    Returns:
      :class:`HinfResult` (``K`` with the ``u = +K x`` convention).
    """
    A, B1, B2, C1, D12 = check_hinf_plant(A, B1, B2, C1, D12)
    gamma_tol = _number("gamma_tol", gamma_tol, lambda v: 0 < v <= 0.1, "in (0, 0.1]")
    gamma_margin = _number("gamma_margin", gamma_margin, lambda v: v >= 0, ">= 0")
    gamma_max = _number("gamma_max", gamma_max, lambda v: v > 0, "> 0")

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


# =====================================================================================
# Cartpole priors
# =====================================================================================
def _relative_error(name: str, value) -> float:
    return _number(name, value, lambda v: v > -1.0, "> -1 (a relative error)")


def cartpole_crude_params(
    model_error: float = DEFAULT_MODEL_ERROR,
    *,
    mass_error: float | None = None,
    length_error: float | None = None,
    true_params: cartpole.Params | None = None,
) -> cartpole.Params:
    """The crude cartpole model a prior is designed on.

    ``masscart`` and ``masspole`` are scaled by ``1 + mass_error`` and the half-length
    ``length`` by ``1 + length_error``; both default to ``model_error``. So 0 is the true
    model, -0.5 the authors' MATLAB model (mass 1.1 -> 0.55, half-length 0.5 -> 0.25),
    +0.6 a model 60% too heavy and too long. Gravity, force limit and time step are
    kept.

    Returns:
      ``cartpole.Params`` with Python-float fields.
    """
    me = _relative_error("model_error", model_error)
    mass = me if mass_error is None else _relative_error("mass_error", mass_error)
    length = me if length_error is None else _relative_error("length_error", length_error)
    p = cartpole.Params() if true_params is None else true_params
    return cartpole.make_params(
        gravity=float(p.gravity),
        masscart=float(p.masscart) * (1.0 + mass),
        masspole=float(p.masspole) * (1.0 + mass),
        length=float(p.length) * (1.0 + length),
        force_mag=float(p.force_mag),
        tau=float(p.tau),
    )


def cartpole_linear_model(params: cartpole.Params) -> tuple[np.ndarray, np.ndarray]:
    """``envs_jax.cartpole.linearize`` in float64: ``A [4, 4]``, ``B [4, 1]`` (numpy)."""
    with jax.enable_x64(True):
        p64 = jax.tree.map(lambda v: jnp.asarray(v, jnp.float64), params)
        A, B = cartpole.linearize(p64)
        A, B = np.asarray(A, np.float64), np.asarray(B, np.float64)
    return A, B


def _weights(state_weight: Sequence[float], control_weight: float) -> tuple[np.ndarray, float]:
    q = np.asarray(state_weight, dtype=np.float64)
    if q.shape != (cartpole.OBS_SIZE,) or not np.all(np.isfinite(q)) or np.any(q < 0):
        raise ValueError(
            f"state_weight must be {cartpole.OBS_SIZE} finite numbers >= 0, got {state_weight!r}"
        )
    return q, _number("control_weight", control_weight, lambda v: v > 0, "> 0")


@dataclasses.dataclass(frozen=True)
class CartpoleHinfDesign:
    """Everything the H-infinity cartpole prior was built from (numpy float64).

    ``A [4, 4]``, ``B1 [4, m1]``, ``B2 [4, 1]``: crude discrete-time model;
    ``C1 [5, 4] = [diag(sqrt(q)); 0]``, ``D12 [5, 1] = [0; sqrt(r)]``; ``K [1, 4]``
    (``u = +K s``), ``P [4, 4]``, ``gamma``, ``gamma_min`` from :class:`HinfResult`;
    ``params``: the crude model.
    """

    params: cartpole.Params
    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    C1: np.ndarray
    D12: np.ndarray
    K: np.ndarray
    P: np.ndarray
    gamma: float
    gamma_min: float
    result: HinfResult


def cartpole_hinf_design(
    model_error: float = DEFAULT_MODEL_ERROR,
    *,
    mass_error: float | None = None,
    length_error: float | None = None,
    state_weight: Sequence[float] = DEFAULT_STATE_WEIGHT,
    control_weight: float = DEFAULT_CONTROL_WEIGHT,
    disturbance: str | np.ndarray = "input",
    gamma_margin: float = DEFAULT_GAMMA_MARGIN,
    gamma_tol: float = DEFAULT_GAMMA_TOL,
) -> CartpoleHinfDesign:
    """H-infinity design data of the cartpole prior (the stability analysis needs P, gamma).

    Args:
      model_error, mass_error, length_error: the crude model, see
        :func:`cartpole_crude_params`.
      state_weight: ``q [4]``, ``C1'C1 = diag(q)``.
      control_weight: ``r``, ``D12'D12 = r``.
      disturbance: ``"input"`` (``B1 = B2``), ``"matlab"`` (``0.001 * ones((4, 1))``),
        or an explicit ``B1 [4, m1]``.
      gamma_margin, gamma_tol: see :func:`hinf_state_feedback`.
    """
    params = cartpole_crude_params(model_error, mass_error=mass_error, length_error=length_error)
    q, r = _weights(state_weight, control_weight)
    A, B2 = cartpole_linear_model(params)
    if isinstance(disturbance, str):
        if disturbance == "input":
            B1 = B2.copy()
        elif disturbance == "matlab":
            B1 = 0.001 * np.ones((cartpole.OBS_SIZE, 1))
        else:
            raise ValueError(
                f"disturbance must be one of {DISTURBANCES} or a [4, m1] array, got {disturbance!r}"
            )
    else:
        B1 = as_matrix("disturbance", disturbance, rows=cartpole.OBS_SIZE)
    n, m = B2.shape
    C1 = np.vstack([np.diag(np.sqrt(q)), np.zeros((m, n))])
    D12 = np.vstack([np.zeros((n, m)), np.sqrt(r) * np.eye(m)])
    res = hinf_state_feedback(A, B1, B2, C1, D12, gamma_tol=gamma_tol, gamma_margin=gamma_margin)
    return CartpoleHinfDesign(
        params=params,
        A=A,
        B1=B1,
        B2=B2,
        C1=C1,
        D12=D12,
        K=res.K,
        P=res.P,
        gamma=res.gamma,
        gamma_min=res.gamma_min,
        result=res,
    )


def cartpole_prior(
    kind: str = "hinf",
    model_error: float = DEFAULT_MODEL_ERROR,
    *,
    mass_error: float | None = None,
    length_error: float | None = None,
    state_weight: Sequence[float] = DEFAULT_STATE_WEIGHT,
    control_weight: float = DEFAULT_CONTROL_WEIGHT,
    disturbance: str | np.ndarray = "input",
    gamma_margin: float = DEFAULT_GAMMA_MARGIN,
    gamma_tol: float = DEFAULT_GAMMA_TOL,
) -> LinearPrior:
    """The cartpole control prior: ``kind`` ``"hinf"`` or ``"lqr"`` on the crude model.

    Both use ``Q = diag(state_weight)``, ``R = control_weight``; ``"lqr"`` ignores
    ``disturbance``, ``gamma_margin`` and ``gamma_tol``. The action is clipped to the
    crude model's ``force_mag`` (the true 10 N). Returns a :class:`LinearPrior`.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if kind == "hinf":
        d = cartpole_hinf_design(
            model_error,
            mass_error=mass_error,
            length_error=length_error,
            state_weight=state_weight,
            control_weight=control_weight,
            disturbance=disturbance,
            gamma_margin=gamma_margin,
            gamma_tol=gamma_tol,
        )
        return make_linear_prior(d.K, d.params.force_mag)
    params = cartpole_crude_params(model_error, mass_error=mass_error, length_error=length_error)
    q, r = _weights(state_weight, control_weight)
    A, B = cartpole_linear_model(params)
    K = lqr_gain(A, B, np.diag(q), np.array([[r]]))
    return make_linear_prior(K, params.force_mag)


# =====================================================================================
# Evaluation on a (true) cartpole
# =====================================================================================
@functools.partial(jax.jit, static_argnames="steps")
def cartpole_trajectory(
    prior: LinearPrior, params: cartpole.Params, x0: jax.Array, steps: int = cartpole.EPISODE_STEPS
) -> tuple[jax.Array, jax.Array]:
    """Run the prior alone on the cartpole ``params`` (force clipped to ``force_mag``).

    Args:
      x0: initial state ``[4]``.

    Returns:
      ``(states [steps, 4], rewards [steps])``: next states ``s_1..s_T`` and the
      reward ``-100|theta| - 2x^2`` of each of them (``envs_jax.cartpole.reward``).
    """

    def step(x, _):
        x_next = cartpole.dynamics(params, x, prior_action(prior, x))
        return x_next, (x_next, cartpole.reward(x_next))

    _, (xs, rs) = jax.lax.scan(step, jnp.asarray(x0, jnp.float32), None, length=steps)
    return xs, rs


@functools.partial(jax.jit, static_argnames="steps")
def evaluate_prior(
    prior: LinearPrior,
    params: cartpole.Params,
    x0s: jax.Array,
    steps: int = cartpole.EPISODE_STEPS,
) -> jax.Array:
    """Episode returns of the prior alone from each initial state: ``x0s [N, 4] -> [N]``."""
    return jax.vmap(lambda x0: cartpole_trajectory(prior, params, x0, steps)[1].sum())(x0s)


def stabilization_initial_states(n_theta: int = 21, perturb: float = 0.01) -> np.ndarray:
    """Test grid ``[9 * n_theta, 4]``: each ``theta0`` in ``linspace(-0.5, 0.5, n_theta)``
    with ``x, x_dot, theta_dot`` at 0 and at the 8 corners ``+-perturb``."""
    thetas = np.linspace(-0.5, 0.5, n_theta)
    corners = [np.zeros(3)] + [
        np.array([a, b, c]) * perturb for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)
    ]
    return np.array([[c[0], c[1], t, c[2]] for t in thetas for c in corners], np.float32)


@dataclasses.dataclass(frozen=True)
class StabilizationReport:
    """Outcome of :func:`check_stabilizes` (Python floats; maxima over all ``x0``)."""

    ok: bool
    closed_loop_radius: float  # of A + B K on the linearization of the simulated system
    max_abs_theta_end: float  # |theta| at the end of the 100-step episode
    max_abs_theta_tail: float  # |theta_t| for EPISODE_STEPS <= t <= horizon
    max_abs_x: float  # |x_t| over the whole horizon
    max_convergence_ratio: float  # |s_horizon| / max(|s_100|, CONVERGED_NORM / ratio)
    all_finite: bool


@functools.partial(jax.jit, static_argnames="horizon")
def _stabilization_stats(prior, params, x0s, horizon):
    xs = jax.vmap(lambda x0: cartpole_trajectory(prior, params, x0, horizon)[0])(x0s)
    e = cartpole.EPISODE_STEPS - 1  # index of s_100
    n_end = jnp.linalg.norm(xs[:, e], axis=-1)
    n_last = jnp.linalg.norm(xs[:, -1], axis=-1)
    ratio = n_last / jnp.maximum(n_end, CONVERGED_NORM / CONVERGENCE_RATIO)
    return (
        jnp.abs(xs[:, e, 2]).max(),
        jnp.abs(xs[:, e:, 2]).max(),
        jnp.abs(xs[:, :, 0]).max(),
        ratio.max(),
        jnp.all(jnp.isfinite(xs)),
    )


def check_stabilizes(
    prior: LinearPrior,
    params: cartpole.Params | None = None,
    x0s=None,
    *,
    horizon: int = STABILITY_HORIZON,
) -> StabilizationReport:
    """Does the prior stabilize the (true, nonlinear) cartpole from every ``x0``?

    "Stabilizes" means all of: the linearized closed loop ``A + B K`` of ``params`` is
    Schur stable (local exponential stability); and from every ``x0``, over ``horizon``
    steps of the nonlinear dynamics with the force clipped, the state stays finite,
    ``|theta_t| < THETA_TOL`` for every ``t >= 100`` (upright by the end of the
    episode and staying there), ``|x_t| < X_BOUND`` throughout, and
    ``|s_horizon| <= CONVERGENCE_RATIO * |s_100|`` (or ``< CONVERGED_NORM``): still
    converging, not stuck in a saturated limit cycle.

    Args:
      prior: a single (unbatched) prior with ``K [1, 4]``.
      params: the simulated system (default: the true cartpole).
      x0s: initial states ``[N, 4]`` (default :func:`stabilization_initial_states`).
    """
    params = cartpole.Params() if params is None else params
    x0s = stabilization_initial_states() if x0s is None else np.asarray(x0s, np.float32)
    if x0s.ndim != 2 or x0s.shape[1] != cartpole.OBS_SIZE:
        raise ValueError(f"x0s must have shape (N, {cartpole.OBS_SIZE}), got {x0s.shape}")
    if horizon < cartpole.EPISODE_STEPS:
        raise ValueError(f"horizon must be >= {cartpole.EPISODE_STEPS}, got {horizon}")
    A, B = cartpole_linear_model(params)
    radius = _spectral_radius(A + B @ np.asarray(prior.K, np.float64))
    th_end, th_tail, max_x, ratio, finite = (
        v.item() for v in _stabilization_stats(prior, params, jnp.asarray(x0s), horizon)
    )
    ok = bool(
        finite
        and radius < 1.0
        and th_tail < THETA_TOL
        and max_x < X_BOUND
        and ratio <= CONVERGENCE_RATIO
    )
    return StabilizationReport(
        ok=ok,
        closed_loop_radius=radius,
        max_abs_theta_end=th_end,
        max_abs_theta_tail=th_tail,
        max_abs_x=max_x,
        max_convergence_ratio=ratio,
        all_finite=bool(finite),
    )
