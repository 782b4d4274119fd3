"""Control-theoretic stability region of the mixed policy (paper section 5, Theorem 2).

Pure numerics: NumPy float64 on the host, JAX (float64) for the model-error search.
Everything that depends on the regularization weight is vectorized over an array of
``lam`` values. See ``docs/stability.md`` for the derivation and the measured numbers.

The plant is the H-infinity prior's DISCRETE-time crude model (``priors.cartpole_hinf_design``,
sign convention ``u = +K s``, closed loop ``A_cl = A + B2 K``, ``P`` the discrete game-Riccati
solution). The executed action of CORE-RL is

    a = clip(u_prior + u_e / (1 + lam)),   u_e = u_rl - u_prior,   u_prior = clip(K s),

so, wherever the prior is not saturated (``|K s| <= u_max``), the true step is

    s+ = f_true(s, a) = A_cl s + w,   w = d(s, a) + B2 v,   |v| = |a - K s| <= V_lam,
    d(s, a) = f_true(s, a) - A s - B2 a,   V_lam = min(C_pi / (1 + lam), 2 u_max)

(the clip is 1-Lipschitz and ``|a|, |K s| <= u_max``).

**Two radii.** (a) The paper's continuous-time formula, evaluated with the discrete ``P``
and the discrete ``d`` (only indicative: it is the formula of a different system):

    r_c(lam) = (2 ||P|| C_D + 2/(1+lam) ||P B2|| C_pi) / sigma_m,
    sigma_m = sigma_min(C1'C1 + P B1 B1' P / gamma^2).

(b) Its discrete-time counterpart, derived here. With ``V(s) = s'Ps``,

    Delta V = V(s+) - V(s) = -s' Qt s + 2 s' A_cl' P w + w' P w,
    Qt = P - A_cl' P A_cl = C1'C1 + K'D12'D12 K + A_cl' P B1 (gamma^2 I - B1'P B1)^{-1} B1'P A_cl

(the second form is the game Riccati identity, so ``Qt >= C1'C1 > 0``). Bounding the
terms over the set C,

    Delta V <= -q ||s||^2 + beta ||s|| + g,   q = lambda_min(Qt),
    beta = 2 (C_D,lin + ||A_cl' P B2|| V_lam),   g = (C_D,P + ||P^{1/2} B2|| V_lam)^2,

with ``C_D,lin = sup ||A_cl' P d||`` and ``C_D,P = sup ||P^{1/2} d||`` (both estimated
like ``C_D``; at most ``||P A_cl|| C_D`` and ``||P||^{1/2} C_D``), so ``Delta V < 0``
whenever ``||s|| > r(lam) = (beta + sqrt(beta^2 + 4 q g)) / (2 q)``.

**The forward-invariant set** is a sublevel set ``{V <= c}``, not the ball. Two valid
levels are computed and the smaller is used: ``c_ball = max(lambda_max(P) r^2,
(||P^{1/2} A_cl|| r + W_P)^2)`` (the smallest sublevel set containing the ball, enlarged by
the worst one-step jump from inside the ball) and ``c_contract = (W_P / (1 - rho_P))^2``
with ``W_P = C_D,P + ||P^{1/2} B2|| V_lam`` and ``rho_P = ||P^{1/2} A_cl P^{-1/2}|| < 1``
(from ``||s+||_P <= rho_P ||s||_P + W_P``). Its bound on coordinate ``i`` is
``sqrt(c (P^{-1})_ii)`` (for theta and x: the paper's Fig. 4b).

All of this holds only on the set C: states in the box where ``C_D`` was estimated, and the
prior unsaturated. With the default cartpole design the region is orders of magnitude
larger than that box, so the guarantee is vacuous there (``docs/stability.md``).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from corerl_jax.priors import as_matrix, plant_matrices
from envs_jax import cartpole

__all__ = [
    "DEFAULT_BOX",
    "DEFAULT_LAMS",
    "STATE_NAMES",
    "ModelErrorEstimate",
    "StabilityConstants",
    "StabilityResult",
    "c_pi_from_action_bounds",
    "cartpole_design",
    "cartpole_model_error",
    "cartpole_stability",
    "continuous_level",
    "continuous_radius",
    "coordinate_bounds",
    "deviation_bound",
    "discrete_radius",
    "estimate_sup_norm",
    "hinf_q_tilde",
    "invariant_level",
    "lyapunov_difference",
    "main",
    "model_error_fn",
    "plot_stability",
    "prior_trajectory_model_error",
    "stability_constants",
    "stability_region",
    "stability_summary",
]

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


# =====================================================================================
# Constants of the bound
# =====================================================================================
@dataclasses.dataclass(frozen=True, eq=False)
class StabilityConstants:
    """Every number the radii need (float64). Arrays are numpy; scalars Python floats.

    Design-derived: ``sigma_m``, ``P_norm`` (= lambda_max(P)), ``PB2_norm``, ``PAcl_norm``
    (``||P A_cl||``), ``AclTPB2_norm`` (``||A_cl' P B2||``), ``B2_norm``, ``P_sqrt_B2_norm``
    (``sqrt(B2'P B2)`` for one input), ``P_sqrt_Acl_norm``, ``rho_P``, ``q_min``
    (``lambda_min(P - A_cl' P A_cl)``), ``P_inv_diag``, ``gamma``, and ``P``, ``Acl``,
    ``Q_tilde`` (the Riccati form of ``P - A_cl' P A_cl``) with ``identity_residual``, the
    relative residual of that identity (NaN if ``gamma^2 I - B1'P B1`` is singular).

    Model-error and policy bounds: ``C_D = sup ||d||``, ``C_D_P = sup ||P^{1/2} d||``,
    ``C_D_lin = sup ||A_cl' P d||`` over the set C; ``C_pi`` bounds ``||u_rl - u_prior||``;
    ``u_max`` the action bound (``inf``: no clipping argument).
    """

    sigma_m: float
    P_norm: float
    PB2_norm: float
    PAcl_norm: float
    AclTPB2_norm: float
    B2_norm: float
    P_sqrt_B2_norm: float
    P_sqrt_Acl_norm: float
    rho_P: float  # noqa: N815 (the paper-style symbol)
    q_min: float
    gamma: float
    P_inv_diag: np.ndarray
    P: np.ndarray
    Acl: np.ndarray
    Q_tilde: np.ndarray
    identity_residual: float
    C_D: float
    C_D_P: float
    C_D_lin: float
    C_pi: float
    u_max: float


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


def hinf_q_tilde(A, B1, B2, C1, D12, K, P, gamma) -> np.ndarray:
    """``C1'C1 + K'D12'D12 K + A_cl' P B1 (gamma^2 I - B1'P B1)^{-1} B1'P A_cl``.

    For the discrete game Riccati solution ``P`` and its gain ``K`` (``u = +K s``) this equals
    ``P - A_cl' P A_cl`` exactly (``docs/stability.md``); raises ``LinAlgError`` if
    ``gamma^2 I - B1'P B1`` is singular.
    """
    A, B1, B2, C1, D12, K, P = (np.asarray(M, np.float64) for M in (A, B1, B2, C1, D12, K, P))
    Acl = A + B2 @ K
    W = gamma**2 * np.eye(B1.shape[1]) - B1.T @ P @ B1
    G = B1.T @ P @ Acl
    Qt = C1.T @ C1 + K.T @ (D12.T @ D12) @ K + G.T @ np.linalg.solve(W, G)
    return (Qt + Qt.T) / 2


def stability_constants(A, B1, B2, C1, D12, K, P, gamma, *, C_D, C_pi, C_D_P=None,
                        C_D_lin=None, u_max=math.inf) -> StabilityConstants:
    """The constants of Theorem 2 and of its discrete counterpart.

    Args:
      A ``[n, n]``, B1 ``[n, m1]``, B2 ``[n, m]``, C1 ``[p, n]``, D12 ``[p, m]``: the design
        model; K ``[m, n]`` (``u = +K s``); P ``[n, n]`` symmetric positive definite;
        gamma > 0 the design level (the paper's zeta).
      C_D: bound on ``||d||`` over C. C_D_P, C_D_lin: bounds on ``||P^{1/2} d||`` and
        ``||A_cl' P d||`` (default: the operator-norm bounds ``||P||^{1/2} C_D`` and
        ``||P A_cl|| C_D``; a smaller valid value may be passed).
      C_pi: bound on ``||u_rl - u_prior||``. u_max: action bound (``inf`` = unclipped).
    """
    A, B1, B2, C1, D12 = plant_matrices(A, B1, B2, C1, D12)
    n = A.shape[0]
    K = as_matrix("K", K, rows=B2.shape[1], cols=n)
    P = as_matrix("P", P, rows=n, cols=n)
    if not np.allclose(P, P.T, rtol=1e-10, atol=1e-12 * np.abs(P).max()):
        raise ValueError("P must be symmetric")
    P = (P + P.T) / 2
    if np.linalg.eigvalsh(P).min() <= 0:
        raise ValueError("P must be positive definite")
    gamma = float(gamma)
    if not math.isfinite(gamma) or gamma <= 0:
        raise ValueError(f"gamma must be finite and > 0, got {gamma}")
    C_D = _nonneg("C_D", C_D)
    C_pi = _nonneg("C_pi", C_pi)
    u_max = _nonneg("u_max", u_max, allow_inf=True)

    Acl = A + B2 @ K
    Ph, Phi = _spd_sqrt(P)
    S = C1.T @ C1 + P @ B1 @ B1.T @ P / gamma**2
    lyap = P - Acl.T @ P @ Acl
    lyap = (lyap + lyap.T) / 2
    try:
        Qt = hinf_q_tilde(A, B1, B2, C1, D12, K, P, gamma)
        residual = float(np.linalg.norm(Qt - lyap) / max(np.linalg.norm(P), 1e-300))
    except np.linalg.LinAlgError:
        Qt, residual = np.full((n, n), np.nan), math.nan
    P_norm = float(np.linalg.eigvalsh(P).max())
    PAcl_norm = float(np.linalg.norm(P @ Acl, 2))
    return StabilityConstants(
        sigma_m=float(np.linalg.svd(S, compute_uv=False).min()),
        P_norm=P_norm,
        PB2_norm=float(np.linalg.norm(P @ B2, 2)),
        PAcl_norm=PAcl_norm,
        AclTPB2_norm=float(np.linalg.norm(Acl.T @ P @ B2, 2)),
        B2_norm=float(np.linalg.norm(B2, 2)),
        P_sqrt_B2_norm=float(np.linalg.norm(Ph @ B2, 2)),
        P_sqrt_Acl_norm=float(np.linalg.norm(Ph @ Acl, 2)),
        rho_P=float(np.linalg.norm(Ph @ Acl @ Phi, 2)),
        q_min=float(np.linalg.eigvalsh(lyap).min()),
        gamma=gamma,
        P_inv_diag=np.diag(np.linalg.inv(P)).copy(),
        P=P,
        Acl=Acl,
        Q_tilde=Qt,
        identity_residual=residual,
        C_D=C_D,
        C_D_P=math.sqrt(P_norm) * C_D if C_D_P is None else _nonneg("C_D_P", C_D_P),
        C_D_lin=PAcl_norm * C_D if C_D_lin is None else _nonneg("C_D_lin", C_D_lin),
        C_pi=C_pi,
        u_max=u_max,
    )


def c_pi_from_action_bounds(u_max: float = 10.0, action_size: int = 1) -> float:
    """``sup ||u_rl - u_prior||`` when both lie in ``[-u_max, u_max]^m``: ``2 u_max sqrt(m)``
    (20 for the cartpole's +-10 N). It bounds the actor's tanh output minus the prior; the
    exploration noise is unbounded (``docs/stability.md``)."""
    u_max = _nonneg("u_max", u_max)
    return 2.0 * u_max * math.sqrt(int(action_size))


# =====================================================================================
# Radii and levels, vectorized over lam
# =====================================================================================
def _lams(lams) -> np.ndarray:
    lam = np.asarray(lams, dtype=np.float64)
    if not np.all(np.isfinite(lam)) or np.any(lam < 0):
        raise ValueError(f"lams must be finite and >= 0, got {lam}")
    return lam


def deviation_bound(c: StabilityConstants, lams) -> np.ndarray:
    """``V_lam = min(C_pi / (1 + lam), 2 u_max)``: bound on ``|a - K s|`` (prior unsaturated)."""
    return np.minimum(c.C_pi / (1.0 + _lams(lams)), 2.0 * c.u_max)


def continuous_radius(c: StabilityConstants, lams) -> np.ndarray:
    """The paper's Theorem 2: ``(2 ||P|| C_D + 2/(1+lam) ||P B2|| C_pi) / sigma_m``.

    Evaluated with the discrete design's ``P`` and discrete ``C_D``: only indicative (a
    continuous-time formula applied to a discrete-time system)."""
    lam = _lams(lams)
    return (2.0 * c.P_norm * c.C_D + 2.0 / (1.0 + lam) * c.PB2_norm * c.C_pi) / c.sigma_m


def _discrete_terms(c: StabilityConstants, lams, form: str):
    v = deviation_bound(c, lams)
    if form == "tight":
        beta = 2.0 * (c.C_D_lin + c.AclTPB2_norm * v)
        g = (c.C_D_P + c.P_sqrt_B2_norm * v) ** 2
    elif form == "simple":  # ||w|| <= C_D + ||B2|| V_lam, then Cauchy-Schwarz everywhere
        w = c.C_D + c.B2_norm * v
        beta = 2.0 * c.PAcl_norm * w
        g = c.P_norm * w**2
    else:
        raise ValueError(f"form must be 'tight' or 'simple', got {form!r}")
    return beta, g


def discrete_radius(c: StabilityConstants, lams, form: str = "tight") -> np.ndarray:
    """Ball radius beyond which ``Delta V < 0`` for every admissible ``w`` (discrete time).

    ``r = (beta + sqrt(beta^2 + 4 q g)) / (2 q)``, the positive root of ``q r^2 - beta r - g``
    (module docstring). ``form="simple"`` uses the cruder ``||w|| <= C_D + ||B2|| V_lam`` with
    ``2 ||P A_cl|| ||s|| ||w|| + ||P|| ||w||^2``; ``inf`` if ``q_min <= 0``.
    """
    beta, g = _discrete_terms(c, lams, form)
    if c.q_min <= 0:
        return np.full(np.shape(beta), np.inf)
    return (beta + np.sqrt(beta**2 + 4.0 * c.q_min * g)) / (2.0 * c.q_min)


def invariant_level(c: StabilityConstants, lams) -> np.ndarray:
    """Level ``c(lam)`` of a forward-invariant sublevel set ``{s'Ps <= c}`` (discrete time):
    the smaller of ``c_ball`` and ``c_contract`` (module docstring)."""
    r = discrete_radius(c, lams)
    w_p = c.C_D_P + c.P_sqrt_B2_norm * deviation_bound(c, lams)
    c_ball = np.maximum(c.P_norm * r**2, (c.P_sqrt_Acl_norm * r + w_p) ** 2)
    c_contract = (w_p / (1.0 - c.rho_P)) ** 2 if c.rho_P < 1 else np.full(np.shape(r), np.inf)
    return np.minimum(c_ball, c_contract)


def continuous_level(c: StabilityConstants, lams) -> np.ndarray:
    """``lambda_max(P) r_c^2``: the smallest sublevel set of V containing the paper's ball
    (forward invariant in continuous time, where V cannot jump)."""
    return c.P_norm * continuous_radius(c, lams) ** 2


def coordinate_bounds(c: StabilityConstants, level) -> np.ndarray:
    """``max |s_i|`` over ``{s'Ps <= level}``: ``sqrt(level (P^{-1})_ii)``, shape
    ``level.shape + (n,)``."""
    level = np.asarray(level, dtype=np.float64)
    return np.sqrt(level[..., None] * c.P_inv_diag)


def lyapunov_difference(c: StabilityConstants, s, w) -> np.ndarray:
    """``V(A_cl s + w) - V(s)`` for ``s, w`` of shape ``[..., n]`` (broadcast)."""
    s = np.asarray(s, np.float64)
    nxt = s @ c.Acl.T + np.asarray(w, np.float64)
    return np.einsum("...i,ij,...j->...", nxt, c.P, nxt) - np.einsum("...i,ij,...j->...", s,
                                                                      c.P, s)


# =====================================================================================
# Model error C_D: dense sampling and projected gradient ascent (JAX, float64)
# =====================================================================================
@dataclasses.dataclass(frozen=True, eq=False)
class ModelErrorEstimate:
    """``sup ||W_k d(z)||`` over a box of ``z = (s, a)``, for each weight ``W_k``.

    ``sampled[k]``, ``ascent[k]``: the two estimates; ``bound[k] = max`` of both;
    ``argmax[k]``: the maximizing ``z``; ``lo``, ``hi``: the box; counts and seed.
    """

    names: tuple[str, ...]
    sampled: tuple[float, ...]
    ascent: tuple[float, ...]
    bound: tuple[float, ...]
    argmax: tuple[np.ndarray, ...]
    lo: np.ndarray
    hi: np.ndarray
    n_samples: int
    n_starts: int
    steps: int
    seed: int

    def __getitem__(self, name: str) -> float:
        return self.bound[self.names.index(name)]


def estimate_sup_norm(fn: Callable[[jax.Array], jax.Array], lo, hi,
                      weights: Mapping[str, Any] | None = None, *,
                      n_samples: int = DEFAULT_SAMPLES, n_starts: int = DEFAULT_STARTS,
                      steps: int = DEFAULT_ASCENT_STEPS, seed: int = DEFAULT_SEED
                      ) -> ModelErrorEstimate:
    """Estimate ``sup_{lo <= z <= hi} ||W fn(z)||`` for each weight matrix ``W``.

    Two independent estimates: the maximum over ``n_samples`` uniform points (NumPy
    generator ``seed``), and projected gradient ascent of ``||W fn(z)||^2`` (``jax.grad``,
    vmapped over ``n_starts`` uniform starts from generator ``seed + 1``; ``steps``
    normalized-gradient steps in box-scaled coordinates, geometric step decay, projection
    by clipping onto the box, best iterate kept). Both are lower bounds of the true sup;
    the reported bound is their maximum. ``fn`` must be JAX-traceable, ``[D] -> [k]``.

    Args:
      weights: name -> ``[k', k]`` matrix (default ``{"C_D": identity}``).
    """
    lo = np.asarray(lo, np.float64)
    hi = np.asarray(hi, np.float64)
    if lo.shape != hi.shape or lo.ndim != 1 or np.any(~(hi > lo)):
        raise ValueError("box: lo and hi must be 1-D of equal length with hi > lo")
    for name, v in (("n_samples", n_samples), ("n_starts", n_starts), ("steps", steps)):
        if int(v) < 1:
            raise ValueError(f"{name} must be >= 1, got {v}")
    rng = np.random.default_rng(seed)
    z_samples = rng.uniform(lo, hi, size=(int(n_samples), lo.size))
    z_starts = np.random.default_rng(seed + 1).uniform(lo, hi, size=(int(n_starts), lo.size))
    etas = np.geomspace(_ASCENT_ETA[0], _ASCENT_ETA[1], int(steps))
    with jax.enable_x64(True):
        lo_j, hi_j, span = jnp.asarray(lo), jnp.asarray(hi), jnp.asarray(hi - lo)
        out_dim = int(jax.eval_shape(fn, jax.ShapeDtypeStruct(lo.shape, jnp.float64)).shape[0])
        if weights is None:
            weights = {"C_D": np.eye(out_dim)}
        names = tuple(weights)
        Ws = [as_matrix(f"weight {k}", weights[k], cols=out_dim) for k in names]
        rows = max(W.shape[0] for W in Ws)  # zero rows do not change a norm
        Ws = np.stack([np.vstack([W, np.zeros((rows - W.shape[0], out_dim))]) for W in Ws])
        vals = np.asarray(jax.jit(jax.vmap(fn))(jnp.asarray(z_samples)))  # [N, k]
        norms = np.linalg.norm(np.einsum("wrk,nk->wnr", Ws, vals), axis=-1)  # [K, N]

        def climb(W, z0):
            def obj(z):
                r = W @ fn(z)
                return r @ r

            grad = jax.grad(obj)

            def body(carry, eta):
                z, best_v, best_z = carry
                g = grad(z) * span
                z = jnp.clip(z + eta * span * g / (jnp.linalg.norm(g) + 1e-300), lo_j, hi_j)
                v = obj(z)
                better = v > best_v
                return (z, jnp.where(better, v, best_v), jnp.where(better, z, best_z)), None

            (_, bv, bz), _ = jax.lax.scan(body, (z0, obj(z0), z0), jnp.asarray(etas))
            return bv, bz

        climb_all = jax.jit(jax.vmap(jax.vmap(climb, in_axes=(None, 0)), in_axes=(0, None)))
        bv, bz = (np.asarray(v) for v in climb_all(jnp.asarray(Ws), jnp.asarray(z_starts)))
    sampled, ascent, bound, argmax = [], [], [], []
    for k in range(len(names)):
        i, j = int(np.argmax(norms[k])), int(np.argmax(bv[k]))
        s_val, a_val = float(norms[k, i]), math.sqrt(max(float(bv[k, j]), 0.0))
        sampled.append(s_val)
        ascent.append(a_val)
        bound.append(max(s_val, a_val))
        argmax.append(bz[k, j].copy() if a_val >= s_val else z_samples[i].copy())
    return ModelErrorEstimate(names=names, sampled=tuple(sampled), ascent=tuple(ascent),
                              bound=tuple(bound), argmax=tuple(argmax), lo=lo, hi=hi,
                              n_samples=int(n_samples), n_starts=int(n_starts),
                              steps=int(steps), seed=int(seed))


def model_error_fn(A, B2, true_params: cartpole.Params | None = None):
    """The cartpole's ``z = (s [4], a [1]) -> d = f_true(s, a) - A s - B2 a`` (JAX; call it
    under ``jax.enable_x64(True)`` for float64). ``f_true``: one Euler step of
    ``envs_jax.cartpole.dynamics`` with ``true_params`` (default: the true ``Params()``)."""
    p = cartpole.Params() if true_params is None else true_params
    A = np.asarray(A, np.float64)
    B2 = np.asarray(B2, np.float64)
    n = A.shape[0]

    def d(z):
        s, a = z[:n], z[n:]
        return cartpole.dynamics(p, s, a) - jnp.asarray(A) @ s - jnp.asarray(B2) @ a

    return d


def _box_bounds(box: Sequence[float], u_max: float) -> tuple[np.ndarray, np.ndarray]:
    half = np.asarray(box, np.float64)
    if half.shape != (cartpole.OBS_SIZE,) or not np.all(np.isfinite(half)) or np.any(half <= 0):
        raise ValueError(f"box must be {cartpole.OBS_SIZE} finite half-widths > 0, got {box!r}")
    hi = np.concatenate([half, [_nonneg("u_max", u_max)]])
    return -hi, hi


def cartpole_model_error(design, *, box: Sequence[float] = DEFAULT_BOX, u_max: float = 10.0,
                         true_params: cartpole.Params | None = None,
                         n_samples: int = DEFAULT_SAMPLES, n_starts: int = DEFAULT_STARTS,
                         steps: int = DEFAULT_ASCENT_STEPS, seed: int = DEFAULT_SEED
                         ) -> ModelErrorEstimate:
    """``C_D``, ``C_D_P``, ``C_D_lin`` for the cartpole: sup of ``||d||``, ``||P^{1/2} d||``,
    ``||A_cl' P d||`` over ``|s_i| <= box_i``, ``|a| <= u_max``, with ``d = f_true(s, a) -
    (A s + B2 a)``, ``f_true`` one Euler step of the TRUE cartpole, ``A, B2`` the crude model.

    ``design``: a ``priors.CartpoleHinfDesign``. The box ignores the prior's saturation
    (a superset of C, so the bounds are conservative there).
    """
    lo, hi = _box_bounds(box, u_max)
    P = np.asarray(design.P, np.float64)
    Acl = design.A + design.B2 @ design.K
    weights = {"C_D": np.eye(P.shape[0]), "C_D_P": _spd_sqrt(P)[0], "C_D_lin": Acl.T @ P}
    return estimate_sup_norm(model_error_fn(design.A, design.B2, true_params), lo, hi, weights,
                             n_samples=n_samples, n_starts=n_starts, steps=steps, seed=seed)


def prior_trajectory_model_error(design, *, n_states: int = TRAJECTORY_STATES,
                                 steps: int = cartpole.EPISODE_STEPS, seed: int = 0,
                                 true_params: cartpole.Params | None = None) -> dict[str, float]:
    """``||d(s_t, a_t)||`` along the prior's own episodes on the true cartpole (float64):
    ``n_states`` initial states ``sample_initial_state(split(key(seed)))``, ``a_t =
    clip(K s_t)``. Returns ``{"max", "median", "mean"}`` over all steps."""
    p = cartpole.Params() if true_params is None else true_params
    with jax.enable_x64(True):
        d = model_error_fn(design.A, design.B2, p)
        K = jnp.asarray(design.K, jnp.float64)
        u_max = float(p.force_mag)
        x0 = jax.vmap(cartpole.sample_initial_state)(jax.random.split(jax.random.key(seed),
                                                                      n_states))

        def episode(s0):
            def step(s, _):
                a = jnp.clip(K @ s, -u_max, u_max)
                return cartpole.dynamics(p, s, a), jnp.linalg.norm(d(jnp.concatenate([s, a])))

            return jax.lax.scan(step, s0, None, length=steps)[1]

        norms = np.asarray(jax.jit(jax.vmap(episode))(x0.astype(jnp.float64))).ravel()
    return {"max": float(norms.max()), "median": float(np.median(norms)),
            "mean": float(norms.mean())}


# =====================================================================================
# The whole analysis
# =====================================================================================
@dataclasses.dataclass(frozen=True, eq=False)
class StabilityResult:
    """Radii, invariant levels and coordinate bounds per ``lam`` (numpy float64 arrays of
    the shape of ``lams``), with the constants and (optionally) the model-error estimate,
    the state box of C and the along-trajectory ``||d||`` statistics."""

    lams: np.ndarray
    radius: np.ndarray
    radius_simple: np.ndarray
    radius_continuous: np.ndarray
    level: np.ndarray
    level_continuous: np.ndarray
    theta_bound: np.ndarray
    x_bound: np.ndarray
    theta_bound_continuous: np.ndarray
    x_bound_continuous: np.ndarray
    constants: StabilityConstants
    model_error: ModelErrorEstimate | None = None
    box: tuple[float, ...] | None = None
    trajectory_d: Mapping[str, float] | None = None

    def to_json(self) -> dict[str, Any]:
        """The CLI's JSON object (non-finite numbers become ``null``)."""
        c, me = self.constants, self.model_error

        def num(v):
            v = float(v)
            return v if math.isfinite(v) else None

        def arr(a):
            return [num(v) for v in np.ravel(a)]

        out: dict[str, Any] = {
            "lams": arr(self.lams), "radius": arr(self.radius),
            "radius_continuous": arr(self.radius_continuous),
            "theta_bound": arr(self.theta_bound), "x_bound": arr(self.x_bound),
            "C_D": num(c.C_D),
            "C_D_sampled": num(me.sampled[me.names.index("C_D")]) if me else None,
            "C_D_ascent": num(me.ascent[me.names.index("C_D")]) if me else None,
            "C_pi": num(c.C_pi), "sigma_m": num(c.sigma_m), "P_norm": num(c.P_norm),
            "PB2_norm": num(c.PB2_norm),
            # extras
            "radius_simple": arr(self.radius_simple), "level": arr(self.level),
            "theta_bound_continuous": arr(self.theta_bound_continuous),
            "x_bound_continuous": arr(self.x_bound_continuous),
            "C_D_P": num(c.C_D_P), "C_D_lin": num(c.C_D_lin), "PAcl_norm": num(c.PAcl_norm),
            "AclTPB2_norm": num(c.AclTPB2_norm), "B2_norm": num(c.B2_norm),
            "P_sqrt_B2_norm": num(c.P_sqrt_B2_norm), "rho_P": num(c.rho_P),
            "q_min": num(c.q_min), "gamma": num(c.gamma), "u_max": num(c.u_max),
            "box": list(self.box) if self.box is not None else None,
        }
        if self.trajectory_d is not None:
            out["d_trajectory_max"] = num(self.trajectory_d["max"])
            out["d_trajectory_median"] = num(self.trajectory_d["median"])
            out["C_D_over_trajectory_max"] = num(c.C_D / self.trajectory_d["max"])
        return out


def stability_region(c: StabilityConstants, lams, *, model_error: ModelErrorEstimate | None = None,
                     box: Sequence[float] | None = None,
                     trajectory_d: Mapping[str, float] | None = None) -> StabilityResult:
    """Evaluate every radius, level and coordinate bound at ``lams`` (any shape)."""
    lam = _lams(lams)
    level = invariant_level(c, lam)
    level_c = continuous_level(c, lam)
    b, bc = coordinate_bounds(c, level), coordinate_bounds(c, level_c)
    return StabilityResult(
        lams=lam, radius=discrete_radius(c, lam), radius_simple=discrete_radius(c, lam, "simple"),
        radius_continuous=continuous_radius(c, lam), level=level, level_continuous=level_c,
        theta_bound=b[..., THETA_INDEX], x_bound=b[..., X_INDEX],
        theta_bound_continuous=bc[..., THETA_INDEX], x_bound_continuous=bc[..., X_INDEX],
        constants=c, model_error=model_error, box=None if box is None else tuple(box),
        trajectory_d=trajectory_d)


def cartpole_design(model_error: float | None = None):
    """``priors.cartpole_hinf_design(model_error)`` (default model error), cached per process."""
    from corerl_jax import priors  # heavy (control, scipy); only needed here

    return _design(priors.DEFAULT_MODEL_ERROR if model_error is None else float(model_error))


@functools.lru_cache(maxsize=4)
def _design(model_error: float):
    from corerl_jax import priors

    return priors.cartpole_hinf_design(model_error)


@functools.lru_cache(maxsize=8)
def _analysis(model_error: float, box: tuple[float, ...], n_samples: int, n_starts: int,
              steps: int, seed: int):
    design = _design(model_error)
    u_max = float(design.params.force_mag)
    me = cartpole_model_error(design, box=box, u_max=u_max, n_samples=n_samples,
                              n_starts=n_starts, steps=steps, seed=seed)
    traj = prior_trajectory_model_error(design)
    return design, me, traj


def cartpole_stability(lams=DEFAULT_LAMS, c_pi: float | None = None, *,
                       model_error: float | None = None, box: Sequence[float] = DEFAULT_BOX,
                       n_samples: int = DEFAULT_SAMPLES, n_starts: int = DEFAULT_STARTS,
                       steps: int = DEFAULT_ASCENT_STEPS, seed: int = DEFAULT_SEED
                       ) -> StabilityResult:
    """The full analysis for the cartpole H-infinity prior (design, C_D, radii), cached per
    process. ``c_pi`` defaults to :func:`c_pi_from_action_bounds` (20 N); ``model_error`` to
    the prior's default (``priors.DEFAULT_MODEL_ERROR``)."""
    if model_error is None:
        from corerl_jax import priors

        model_error = priors.DEFAULT_MODEL_ERROR
    box = tuple(float(v) for v in box)
    _box_bounds(box, 1.0)
    design, me, traj = _analysis(float(model_error), box, int(n_samples), int(n_starts),
                                 int(steps), int(seed))
    u_max = float(design.params.force_mag)
    c_pi = c_pi_from_action_bounds(u_max, design.B2.shape[1]) if c_pi is None else c_pi
    c = stability_constants(design.A, design.B1, design.B2, design.C1, design.D12, design.K,
                            design.P, design.gamma, C_D=me["C_D"], C_D_P=me["C_D_P"],
                            C_D_lin=me["C_D_lin"], C_pi=c_pi, u_max=u_max)
    return stability_region(c, lams, model_error=me, box=box, trajectory_d=traj)


# =====================================================================================
# Comparison with a sweep (paper Fig. 4)
# =====================================================================================
def _as_result(constants_or_result, lams) -> StabilityResult:
    if isinstance(constants_or_result, StabilityResult):
        r = constants_or_result
        return stability_region(r.constants, lams, model_error=r.model_error, box=r.box,
                                trajectory_d=r.trajectory_d)
    if isinstance(constants_or_result, StabilityConstants):
        return stability_region(constants_or_result, lams)
    raise TypeError("expected a StabilityResult or StabilityConstants, got "
                    f"{type(constants_or_result).__name__}")


def _run_maxima(cols: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per fixed lam: per-run (seed) maxima over all episodes of max_abs_theta/max_abs_x."""
    for k in ("variant", "lam_mode", "lam", "seed", "max_abs_theta", "max_abs_x"):
        if k not in cols:
            raise ValueError(f"results: missing column {k!r}")
    variant = np.asarray(cols["variant"]).astype(str)
    mode = np.asarray(cols["lam_mode"]).astype(str)
    lam = np.asarray(cols["lam"], np.float64)
    seed = np.asarray(cols["seed"]).astype(np.int64)
    th = np.asarray(cols["max_abs_theta"], np.float64)
    xx = np.asarray(cols["max_abs_x"], np.float64)
    n = len(variant)
    div = np.asarray(cols["diverged"], np.float64) if "diverged" in cols else np.zeros(n)
    fixed = mode == "fixed"
    out = []
    for lv in np.unique(lam[fixed & np.isfinite(lam)]):
        m = fixed & (lam == lv)
        runs = []
        for v, s in sorted({(str(a), int(b)) for a, b in zip(variant[m], seed[m], strict=True)}):
            r = m & (variant == v) & (seed == s)
            diverged = bool(np.any(div[r] > 0) or np.any(~np.isfinite(th[r]))
                            or np.any(~np.isfinite(xx[r])))
            runs.append({"variant": v, "seed": s, "diverged": diverged,
                         "max_abs_theta": math.inf if diverged else float(np.max(th[r])),
                         "max_abs_x": math.inf if diverged else float(np.max(xx[r]))})
        out.append({"lam": float(lv), "runs": runs})
    return out


def stability_summary(cols: Mapping[str, Any], result) -> list[dict[str, Any]]:
    """Per fixed lam of the sweep: the measured maxima (over all runs and all training
    episodes; ``inf`` if a run diverged) against the discrete-time coordinate bounds.

    ``result``: a :class:`StabilityResult` (re-evaluated at the sweep's lams) or
    :class:`StabilityConstants`. Keys: ``lam, max_abs_theta, max_abs_x, theta_bound,
    x_bound, inside`` (both maxima <= their bounds), plus ``theta_bound_continuous,
    x_bound_continuous, n_runs, n_diverged`` and ``inside_box`` (within the state box of C,
    ``None`` if unknown). Adaptive variants are left out (their lam varies).
    """
    groups = _run_maxima(cols)
    if not groups:
        return []
    res = _as_result(result, [g["lam"] for g in groups])
    out = []
    for i, g in enumerate(groups):
        th = max(r["max_abs_theta"] for r in g["runs"])
        xx = max(r["max_abs_x"] for r in g["runs"])
        tb, xb = float(res.theta_bound[i]), float(res.x_bound[i])
        inside_box = None
        if res.box is not None:
            inside_box = bool(th <= res.box[THETA_INDEX] and xx <= res.box[X_INDEX])
        out.append({"lam": g["lam"], "max_abs_theta": th, "max_abs_x": xx, "theta_bound": tb,
                    "x_bound": xb, "inside": bool(th <= tb and xx <= xb),
                    "theta_bound_continuous": float(res.theta_bound_continuous[i]),
                    "x_bound_continuous": float(res.x_bound_continuous[i]),
                    "n_runs": len(g["runs"]),
                    "n_diverged": sum(r["diverged"] for r in g["runs"]),
                    "inside_box": inside_box})
    return out


_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
           "#bcbd22", "#17becf"]


def _quarter_ellipse(c: StabilityConstants, level: float, n: int = 400) -> np.ndarray:
    """Boundary points with theta, x > 0 of the projection of ``{s'Ps <= level}`` on
    (theta, x): ``{y : y' S^{-1} y <= level}``, ``S = (P^{-1})`` restricted to (theta, x)."""
    idx = [THETA_INDEX, X_INDEX]
    S = np.linalg.inv(c.P)[np.ix_(idx, idx)]
    L = np.linalg.cholesky(S)
    t = np.linspace(0.0, 2 * np.pi, 4 * n)
    y = math.sqrt(level) * (L @ np.stack([np.cos(t), np.sin(t)]))
    keep = (y[0] > 0) & (y[1] > 0)
    y = y[:, keep]
    return y[:, np.argsort(y[0])]


def plot_stability(cols: Mapping[str, Any], constants_or_result, path) -> Path:
    """The paper's Fig. 4 for a sweep, written as a PNG to ``path`` (returned).

    Left: per fixed lam, the discrete-time forward-invariant set ``{s'Ps <= c(lam)}``
    projected on the (theta, x) plane (its first-quadrant boundary, log-log axes) and each
    run's maximum excursion (max over all training episodes of ``max_abs_theta`` and of
    ``max_abs_x``; compare it with the set's bounding box, the coordinate bounds). Right:
    those maxima against lam (categorical), with the coordinate bounds of the discrete
    (solid) and continuous-formula (dotted) sets and the state box of C (grey), log y.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    groups = _run_maxima(cols)
    if not groups:
        raise ValueError("plot_stability: no fixed-lambda variant in the results")
    res = _as_result(constants_or_result, [g["lam"] for g in groups])
    c = res.constants
    fig = Figure(figsize=(12.5, 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax_set, ax_lam = fig.subplots(1, 2)
    finite_vals = [v for g in groups for r in g["runs"]
                   for v in (r["max_abs_theta"], r["max_abs_x"]) if math.isfinite(v) and v > 0]
    if res.box is not None:
        finite_vals += [res.box[THETA_INDEX], res.box[X_INDEX]]
    floor = min([*finite_vals, float(np.min(res.theta_bound)), float(np.min(res.x_bound))]) / 4
    for i, g in enumerate(groups):
        color = _COLORS[i % len(_COLORS)]
        y = _quarter_ellipse(c, float(res.level[i]))
        keep = (y[0] > floor) & (y[1] > floor)
        ax_set.plot(y[0, keep], y[1, keep], color=color, lw=1.5,
                    label=rf"$\lambda = {g['lam']:g}$")
        ax_set.plot([res.theta_bound[i]] * 2, [floor, res.x_bound[i]], color=color, lw=0.7,
                    ls=":")
        ax_set.plot([floor, res.theta_bound[i]], [res.x_bound[i]] * 2, color=color, lw=0.7,
                    ls=":")
        ok = [r for r in g["runs"] if not r["diverged"]]
        ax_set.plot([r["max_abs_theta"] for r in ok], [r["max_abs_x"] for r in ok], "o",
                    color=color, ms=5, mec="k", mew=0.5)
    ax_set.plot([], [], "o", color="0.7", mec="k", mew=0.5,
                label=r"a run's max $(|\theta|, |x|)$")
    if res.box is not None:
        bt, bx = res.box[THETA_INDEX], res.box[X_INDEX]
        ax_set.plot([bt, bt, floor], [floor, bx, bx], color="0.4", lw=1.0, ls="--",
                    label="state box of C")
    top = [v for g in groups for r in g["runs"] if not r["diverged"]
           for v in (r["max_abs_theta"], r["max_abs_x"])]
    ax_set.set_xlim(floor, 2.0 * max([float(np.max(res.theta_bound)), *top]))
    ax_set.set_ylim(floor, 2.0 * max([float(np.max(res.x_bound)), *top]))
    ax_set.set_xscale("log")
    ax_set.set_yscale("log")
    ax_set.set_xlabel(r"$\max |\theta|$ (rad)")
    ax_set.set_ylabel(r"$\max |x|$ (m)")
    ax_set.set_title(r"$S_{st}$: $\{s^\top P s \leq c(\lambda)\}$ on $(\theta, x)$ "
                     "(dotted: its bounding box)", fontsize=10)
    ax_set.legend(fontsize=7, loc="lower right")

    xi = np.arange(len(groups), dtype=float)
    for k, (key, bound, bound_c, marker, color, name) in enumerate((
            ("max_abs_theta", res.theta_bound, res.theta_bound_continuous, "o", "#1f77b4",
             r"$|\theta|$"),
            ("max_abs_x", res.x_bound, res.x_bound_continuous, "s", "#ff7f0e", r"$|x|$"))):
        off = -0.08 if k == 0 else 0.08
        for i, g in enumerate(groups):
            vals = [r[key] for r in g["runs"] if not r["diverged"]]
            ax_lam.plot([xi[i] + off] * len(vals), vals, marker, color=color, ms=4, alpha=0.5,
                        mec="none")
        best = [max([r[key] for r in g["runs"] if not r["diverged"]] or [math.nan])
                for g in groups]
        ax_lam.plot(xi + off, best, marker + "-", color=color, ms=6, label=f"measured max {name}")
        ax_lam.plot(xi, bound, "-", color=color, lw=2, alpha=0.8,
                    label=f"bound on {name} (discrete)")
        ax_lam.plot(xi, bound_c, ":", color=color, lw=1.5, label=f"bound on {name} (paper formula)")
        if res.box is not None:
            ax_lam.axhline(res.box[THETA_INDEX if k == 0 else X_INDEX], color=color, lw=0.8,
                           ls="--", alpha=0.6, label=f"box of C, {name}")
    for i, g in enumerate(groups):
        nd = sum(r["diverged"] for r in g["runs"])
        if nd:
            ax_lam.annotate(f"{nd} diverged", (xi[i], 1.0), xycoords=("data", "axes fraction"),
                            xytext=(0, -12), textcoords="offset points", ha="center",
                            fontsize=8, color="red")
    ax_lam.set_yscale("log")
    ax_lam.set_xticks(xi, [f"{g['lam']:g}" for g in groups])
    ax_lam.set_xlim(-0.5, len(groups) - 0.5)
    ax_lam.set_xlabel(r"regularization weight $\lambda$")
    ax_lam.set_ylabel("max over all training episodes")
    ax_lam.set_title(r"maximum deviation vs. the stability region", fontsize=10)
    ax_lam.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


# =====================================================================================
# CLI
# =====================================================================================
def _parse_lams(text: str) -> list[float]:
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or any(p == "" for p in parts):
        raise ValueError(f"expected a comma-separated list of numbers, got {text!r}")
    out = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            raise ValueError(f"{p!r} is not a number") from None
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"every lambda must be finite and >= 0, got {p!r}")
        out.append(v)
    return out


def _build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m corerl_jax.stability",
        description="Stability region S_st of the CORE-RL mixed policy (Theorem 2 and a "
                    "discrete-time counterpart) for the cartpole H-infinity prior.")
    ap.add_argument("--env", default="cartpole", help="only 'cartpole'")
    ap.add_argument("--prior", default="hinf", help="only 'hinf' (needs P and gamma)")
    ap.add_argument("--lams", default=",".join(f"{v:g}" for v in DEFAULT_LAMS),
                    help="comma-separated lambdas >= 0 (default %(default)s)")
    ap.add_argument("--c-pi", default=None, help="bound on |u_rl - u_prior| (default: "
                    "2 * force_mag = 20 from the action bounds)")
    ap.add_argument("--samples", type=int, default=DEFAULT_SAMPLES,
                    help="random points for C_D (default %(default)s)")
    ap.add_argument("--starts", type=int, default=DEFAULT_STARTS,
                    help="gradient-ascent starts for C_D (default %(default)s)")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help="default %(default)s")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    return ap


def _print_table(res: StabilityResult) -> None:
    c, me = res.constants, res.model_error
    print(f"cartpole, H-infinity prior: gamma = {c.gamma:.6g}, C_pi = {c.C_pi:g}, "
          f"u_max = {c.u_max:g}, box |s| <= {res.box}")
    if me is not None:
        for name in me.names:
            k = me.names.index(name)
            print(f"  {name:8s} = {me.bound[k]:.6g}  (sampled {me.sampled[k]:.6g}, "
                  f"ascent {me.ascent[k]:.6g})")
    if res.trajectory_d is not None:
        t = res.trajectory_d
        print(f"  |d| along prior episodes: max {t['max']:.4g}, median {t['median']:.4g} "
              f"(C_D / max = {c.C_D / t['max']:.3g}, C_D / median = {c.C_D / t['median']:.3g})")
    print(f"  sigma_m = {c.sigma_m:.6g}, ||P|| = {c.P_norm:.6g}, ||P B2|| = {c.PB2_norm:.6g}, "
          f"||P A_cl|| = {c.PAcl_norm:.6g}, ||A_cl' P B2|| = {c.AclTPB2_norm:.6g}")
    print(f"  ||B2|| = {c.B2_norm:.6g}, ||P^1/2 B2|| = {c.P_sqrt_B2_norm:.6g}, "
          f"rho_P = {c.rho_P:.8g}, q_min = {c.q_min:.6g}")
    head = ("lam", "r_discrete", "r_simple", "r_paper", "|theta|<=", "|x|<=",
            "|theta|<= (paper)", "|x|<= (paper)")
    print("  ".join(f"{h:>17s}" for h in head))
    for i in range(res.lams.size):
        row = (res.lams.flat[i], res.radius.flat[i], res.radius_simple.flat[i],
               res.radius_continuous.flat[i], res.theta_bound.flat[i], res.x_bound.flat[i],
               res.theta_bound_continuous.flat[i], res.x_bound_continuous.flat[i])
        print("  ".join(f"{v:17.6g}" for v in row))


def main(argv: Sequence[str] | None = None) -> StabilityResult:
    """``python -m corerl_jax.stability``; bad arguments exit with status 2."""
    ap = _build_parser()
    args = ap.parse_args(argv)
    if args.env != "cartpole":
        ap.error(f"--env {args.env!r}: only 'cartpole' is supported")
    if args.prior != "hinf":
        ap.error(f"--prior {args.prior!r}: only 'hinf' is supported (the stability region "
                 "needs the H-infinity design's Riccati solution P and level gamma; the LQR "
                 "prior has neither)")
    try:
        lams = _parse_lams(args.lams)
    except ValueError as e:
        ap.error(f"--lams: {e}")
    c_pi = None
    if args.c_pi is not None:
        try:
            c_pi = float(args.c_pi)
        except ValueError:
            ap.error(f"--c-pi: {args.c_pi!r} is not a number")
        if not math.isfinite(c_pi) or c_pi < 0:
            ap.error(f"--c-pi must be finite and >= 0, got {args.c_pi!r}")
    for name, v in (("--samples", args.samples), ("--starts", args.starts)):
        if v < 1:
            ap.error(f"{name} must be >= 1, got {v}")
    res = cartpole_stability(lams, c_pi, n_samples=args.samples, n_starts=args.starts,
                             seed=args.seed)
    if args.json:
        print(json.dumps(res.to_json(), allow_nan=False))
    else:
        _print_table(res)
    return res


if __name__ == "__main__":
    main()
