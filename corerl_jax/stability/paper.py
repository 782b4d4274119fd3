"""The paper's stability region of the mixed policy (section 5, Theorem 2).

NumPy float64 on the host (JAX float64 for the model-error search), vectorized over
``lam``; derivation in ``docs/stability.md``. The plant is the H-infinity prior's
DISCRETE-time crude model (``priors.cartpole.cartpole_hinf_design``: ``u = +K s``,
``A_cl = A + B2 K``, ``P`` the discrete game-Riccati solution). CORE-RL executes

    a = clip(u_prior + u_e / (1 + lam)),   u_e = u_rl - u_prior,   u_prior = clip(K s),

so, wherever the prior is not saturated (``|K s| <= u_max``), the true step is

    s+ = f_true(s, a) = A_cl s + w,   w = d(s, a) + B2 v,   |v| = |a - K s| <= V_lam,
    d(s, a) = f_true(s, a) - A s - B2 a,   V_lam = min(C_pi / (1 + lam), 2 u_max)

(the clip is 1-Lipschitz and ``|a|, |K s| <= u_max``).

**Two radii.** (a) The paper's continuous-time formula with the discrete ``P`` and ``d``
(only indicative: it is another system's formula):

    r_c(lam) = (2 ||P|| C_D + 2/(1+lam) ||P B2|| C_pi) / sigma_m,
    sigma_m = sigma_min(C1'C1 + P B1 B1' P / gamma^2).

(b) Its discrete-time counterpart. With ``V(s) = s'Ps``,

    Delta V = V(s+) - V(s) = -s' Qt s + 2 s' A_cl' P w + w' P w,
    Qt = P - A_cl' P A_cl = C1'C1 + K'D12'D12 K + A_cl' P B1 (gamma^2 I - B1'P B1)^{-1} B1'P A_cl

(the game Riccati identity, so ``Qt >= C1'C1 > 0``). Bounding the terms over the set C,

    Delta V <= -q ||s||^2 + beta ||s|| + g,   q = lambda_min(Qt),
    beta = 2 (C_D,lin + ||A_cl' P B2|| V_lam),   g = (C_D,P + ||P^{1/2} B2|| V_lam)^2,

with ``C_D,lin = sup ||A_cl' P d||``, ``C_D,P = sup ||P^{1/2} d||`` (at most ``||P A_cl||
C_D`` and ``||P||^{1/2} C_D``), so ``Delta V < 0`` whenever ``||s|| > r(lam) = (beta +
sqrt(beta^2 + 4 q g)) / (2 q)``.

**The forward-invariant set** is ``{V <= c}`` with the smaller of two valid levels:
``c_ball = max(lambda_max(P) r^2, (||P^{1/2} A_cl|| r + W_P)^2)`` (the ball's sublevel set
enlarged by the worst one-step jump from it) and ``c_contract = (W_P / (1 - rho_P))^2``,
``W_P = C_D,P + ||P^{1/2} B2|| V_lam``, ``rho_P = ||P^{1/2} A_cl P^{-1/2}|| < 1``. Its bound
on coordinate ``i`` is ``sqrt(c (P^{-1})_ii)`` (theta and x: the paper's Fig. 4b).

All this holds only on C (the box where ``C_D`` was estimated, the prior unsaturated); for
the default cartpole design the region is far larger than that box, so it is vacuous.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from corerl_jax.priors.linear import as_matrix, plant_matrices
from corerl_jax.stability.common import (
    DEFAULT_ASCENT_STEPS,
    DEFAULT_BOX,
    DEFAULT_LAMS,
    DEFAULT_SAMPLES,
    DEFAULT_SEED,
    DEFAULT_STARTS,
    THETA_INDEX,
    X_INDEX,
    _lams,
    _nonneg,
    _spd_sqrt,
)
from corerl_jax.stability.model_error import (
    ModelErrorEstimate,
    _box_bounds,
    cartpole_model_error,
    prior_trajectory_model_error,
)


# =====================================================================================
# Constants of the bound
# =====================================================================================
@dataclasses.dataclass(frozen=True, eq=False)
class StabilityConstants:
    """Every number the radii need (float64), named as in the module docstring (``P_norm =
    lambda_max(P)``, ``PAcl_norm = ||P A_cl||``, ``q_min = lambda_min(P - A_cl' P A_cl)``,
    ...), ``Q_tilde`` (:func:`hinf_q_tilde`) with its ``identity_residual`` (NaN if
    singular), and ``u_max`` (``inf``: no clipping argument)."""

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



def hinf_q_tilde(A, B1, B2, C1, D12, K, P, gamma) -> np.ndarray:
    """``C1'C1 + K'D12'D12 K + A_cl' P B1 (gamma^2 I - B1'P B1)^{-1} B1'P A_cl``: equal to
    ``P - A_cl' P A_cl`` for the discrete game Riccati solution; ``LinAlgError`` if
    ``gamma^2 I - B1'P B1`` is singular."""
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
    """``sup ||u_rl - u_prior||`` over ``[-u_max, u_max]^m``: ``2 u_max sqrt(m)`` (the
    actor's tanh output; the exploration noise is unbounded)."""
    u_max = _nonneg("u_max", u_max)
    return 2.0 * u_max * math.sqrt(int(action_size))


# =====================================================================================
# Radii and levels, vectorized over lam
# =====================================================================================

def deviation_bound(c: StabilityConstants, lams) -> np.ndarray:
    """``V_lam = min(C_pi / (1 + lam), 2 u_max)``: bound on ``|a - K s|`` (prior unsaturated)."""
    return np.minimum(c.C_pi / (1.0 + _lams(lams)), 2.0 * c.u_max)


def continuous_radius(c: StabilityConstants, lams) -> np.ndarray:
    """The paper's Theorem 2, ``(2 ||P|| C_D + 2/(1+lam) ||P B2|| C_pi) / sigma_m``, with the
    discrete ``P`` and ``C_D`` (only indicative)."""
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
    """The radius ``r(lam)`` beyond which ``Delta V < 0`` for every admissible ``w``
    (``inf`` if ``q_min <= 0``); ``form="simple"`` bounds ``||w|| <= C_D + ||B2|| V_lam``
    and uses Cauchy-Schwarz throughout."""
    beta, g = _discrete_terms(c, lams, form)
    if c.q_min <= 0:
        return np.full(np.shape(beta), np.inf)
    return (beta + np.sqrt(beta**2 + 4.0 * c.q_min * g)) / (2.0 * c.q_min)


def invariant_level(c: StabilityConstants, lams) -> np.ndarray:
    """Level ``c(lam)`` of the forward-invariant set ``{s'Ps <= c}``: ``min(c_ball,
    c_contract)``."""
    r = discrete_radius(c, lams)
    w_p = c.C_D_P + c.P_sqrt_B2_norm * deviation_bound(c, lams)
    c_ball = np.maximum(c.P_norm * r**2, (c.P_sqrt_Acl_norm * r + w_p) ** 2)
    c_contract = (w_p / (1.0 - c.rho_P)) ** 2 if c.rho_P < 1 else np.full(np.shape(r), np.inf)
    return np.minimum(c_ball, c_contract)


def continuous_level(c: StabilityConstants, lams) -> np.ndarray:
    """``lambda_max(P) r_c^2``: the smallest sublevel set of V holding the paper's ball."""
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
# The whole analysis
# =====================================================================================
@dataclasses.dataclass(frozen=True, eq=False)
class StabilityResult:
    """Radii, levels and coordinate bounds per ``lam`` (float64 arrays of ``lams``' shape),
    the constants, and optionally the model-error estimate, the box of C and the
    along-trajectory ``||d||`` statistics."""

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
    """``priors.cartpole.cartpole_hinf_design(model_error)``, cached per process."""
    from corerl_jax.priors.cartpole import DEFAULT_MODEL_ERROR  # heavy (control, scipy)

    return _design(DEFAULT_MODEL_ERROR if model_error is None else float(model_error))


@functools.lru_cache(maxsize=4)
def _design(model_error: float):
    from corerl_jax.priors import cartpole as cartpole_priors

    return cartpole_priors.cartpole_hinf_design(model_error)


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
    process; ``c_pi`` defaults to :func:`c_pi_from_action_bounds`, ``model_error`` to the
    prior's."""
    if model_error is None:
        from corerl_jax.priors import cartpole as cartpole_priors

        model_error = cartpole_priors.DEFAULT_MODEL_ERROR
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
