"""A robust invariant set of the mixed policy for the UNKNOWN cartpole (an LMI certificate).

Theorem 2 (``stability.paper``) ignores the prior's saturation and is vacuous for this
prior. This module certifies, per ``lam``, that for every plant between the true cartpole
and the crude model and every learner sequence within the action bounds, a state in ``E =
{s : s' P s <= 1}`` stays in ``E`` under the mixed, clipped action (``docs/stability.md``):

* **Exact quasi-LPV form.** An Euler step is ``s+ = s + tau (F(rho) s + b(rho) a)`` with six
  coefficients ``rho = c(params, theta, nu)``, ``nu = theta_dot sin theta`` (no remainder);
  on ``|theta| <= theta_max``, ``|theta_dot| <= omega_max`` they lie in a polytope, sampled
  on a grid of plants and angles.
* **Mixed action.** With ``u_prior = sat(K s)``, ``|u_rl| <= u_max`` the mix is a convex
  combination of admissible forces (the outer clip is inactive): ``a = kappa (K s - psi(K
  s)) + w``, ``kappa = lam/(1+lam)``, ``|w| <= u_max/(1+lam)``, ``psi`` the dead zone.
* **Saturation** by the generalized sector condition: where ``|(K - G) s| <= u_max``,
  ``psi (psi - G s) <= 0``, ``G`` a decision variable.
* **Invariance** by the S-procedure: ``V(s+) <= (1 - alpha) V(s) + mu w^2`` and
  ``mu u_max^2/(1+lam)^2 <= alpha`` give ``V(s+) <= 1`` on ``E``; linear in ``W = P^-1``,
  ``Z = G W``, ``S = 1/T``, written in delta form (``A = I + tau F``, the O(1) parts
  cancelled) because ``tau = 0.02`` makes the plain discrete LMI ill-posed; ``alpha = tau
  rate`` is line-searched.

:func:`verify` re-checks a solution in NumPy on a 2x denser grid; one that fails it is not
certified.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from corerl_jax.stability import zonotope
from corerl_jax.stability.common import STATE_NAMES, THETA_INDEX, X_INDEX, _lams
from corerl_jax.stability.lpv import (
    GRID,
    continuous_matrices,
    discrete_matrices,
    lpv_coefficients,
    plant_family,
    plant_params,
    prune,
)
from envs_jax import cartpole

__all__ = [
    "DEFAULT_RATES",
    "DEFAULT_REGIONS",
    "RobustCertificate",
    "RobustResult",
    "cartpole_robust",
    "certify",
    "discrete_matrices",
    "lpv_coefficients",
    "passes",
    "plant_family",
    "plant_params",
    "solve_lmi",
    "verify",
]

# Candidate regions (|theta| <= ., |theta_dot| <= .) of the quasi-LPV polytope; the best
# feasible one is kept per lambda.
DEFAULT_REGIONS = ((0.1, 1.0), (0.2, 1.5))
# Decay rates (1/s) of V tried (alpha = tau * rate per step); the slowest closed-loop mode
# allows at most about 2 (1 - 0.9956) / tau = 0.44; 0.1 and 0.42 never gave the best bound
# in the cases tried (docs/stability.md), so they are left out.
DEFAULT_RATES = (0.153, 0.207, 0.26, 0.313, 0.367)
STATE_SCALE = np.array([1.0, 1.0, 0.05, 0.3])  # conditioning of the SDP (x, x_dot, th, th_dot)
_X_WEIGHT = 1e-3  # objective: theta extent^2 + _X_WEIGHT * x extent^2


# =====================================================================================
# The LMI
# =====================================================================================
@functools.lru_cache(maxsize=16)
def _problem(vertices_key: bytes, n_vert: int, K_key: bytes, u_max: float, tau: float,
             region: tuple[float, float]):
    """The parametrized SDP for one vertex set (cvxpy, DPP: solved for many lam and rates)."""
    import cvxpy as cp

    V = np.frombuffer(vertices_key).reshape(n_vert, 6)
    K = np.frombuffer(K_key)
    Tm, Ti = np.diag(STATE_SCALE), np.diag(1.0 / STATE_SCALE)
    Ks = K @ Tm
    W = cp.Variable((4, 4), symmetric=True)
    S = cp.Variable(nonneg=True)
    Z = cp.Variable((1, 4))
    mu = cp.Variable(nonneg=True)
    rate = cp.Parameter(nonneg=True)
    kappa = cp.Parameter(nonneg=True)
    w2 = cp.Parameter(nonneg=True)  # (u_max / (1 + lam))^2
    z41, z11 = np.zeros((4, 1)), np.zeros((1, 1))
    G0 = cp.bmat([[-rate * W, -Z.T, z41], [-Z, cp.reshape(2 * S, (1, 1), order="C"), z11],
                  [z41.T, z11, cp.reshape(mu, (1, 1), order="C")]])
    cons = []
    for v in V:
        F, b = continuous_matrices(v)
        F, b = Ti @ F @ Tm, Ti @ b
        N = cp.hstack([F @ W + kappa * (np.outer(b, Ks) @ W), -kappa * (tau * b)[:, None] @
                       cp.reshape(S, (1, 1), order="C"), b[:, None]])
        EN = cp.vstack([N, np.zeros((2, 6))])
        cons.append(cp.bmat([[G0 - (EN + EN.T), N.T], [N, W / tau]]) >> 0)
    cons.append(mu * w2 <= rate)
    KWZ = Ks[None, :] @ W - tau * Z
    cons.append(cp.bmat([[W, KWZ.T], [KWZ, np.array([[u_max**2]])]]) >> 0)
    cons += [W[THETA_INDEX, THETA_INDEX] * STATE_SCALE[2] ** 2 <= region[0] ** 2,
             W[3, 3] * STATE_SCALE[3] ** 2 <= region[1] ** 2]
    obj = (W[THETA_INDEX, THETA_INDEX] * STATE_SCALE[2] ** 2
           + _X_WEIGHT * W[X_INDEX, X_INDEX] * STATE_SCALE[0] ** 2)
    prob = cp.Problem(cp.Minimize(obj), cons)
    return prob, (W, S, Z, mu), (rate, kappa, w2)


def solve_lmi(vertices: np.ndarray, K, u_max: float, tau: float, lam: float,
              region: Sequence[float], rate: float, solver: str = "CLARABEL"
              ) -> dict[str, Any] | None:
    """Solve the certificate's SDP at one ``lam`` and decay ``rate`` (1/s): ``{"W", "P",
    "G", "T", "mu", "alpha"}`` in state coordinates (``P = W^-1``, sector gain ``G``, its
    multiplier ``T = 1/S``), or ``None`` unless the solver reports "optimal"."""
    import cvxpy as cp

    V = np.ascontiguousarray(vertices, np.float64)
    K = np.ascontiguousarray(np.ravel(K), np.float64)
    prob, (W, S, Z, mu), (p_rate, p_kappa, p_w2) = _problem(
        V.tobytes(), V.shape[0], K.tobytes(), float(u_max), float(tau),
        (float(region[0]), float(region[1])))
    p_rate.value, p_kappa.value = float(rate), lam / (1.0 + lam)
    p_w2.value = (u_max / (1.0 + lam)) ** 2
    try:
        with warnings.catch_warnings():  # "inaccurate" solutions are rejected below anyway
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=solver)
    except cp.error.SolverError:
        return None
    if prob.status != "optimal" or W.value is None:
        return None
    Tm = np.diag(STATE_SCALE)
    Wv = Tm @ W.value @ Tm
    Wv = (Wv + Wv.T) / 2
    if np.linalg.eigvalsh(Wv).min() <= 0 or S.value is None or S.value <= 0:
        return None
    P = np.linalg.inv(Wv)
    Zv = tau * (Z.value @ Tm)
    return {"W": Wv, "P": (P + P.T) / 2, "G": (Zv @ P).ravel(), "T": 1.0 / (tau * S.value),
            "mu": tau * float(mu.value), "alpha": tau * float(rate)}


def verify(sol: dict[str, Any], coefs: np.ndarray, K, u_max: float, tau: float, lam: float,
           region: Sequence[float]) -> dict[str, float]:
    """Re-check a solution in NumPy, independently of the SDP's form and solver: ``lmi``, the
    largest eigenvalue over the coefficients of ``M'PM - Q`` (``M = [A_cl, -kappa B, B]``,
    ``Q = [[(1-alpha) P, -T G', 0], [-T G, 2T, 0], [0, 0, mu]]``, scaled by ``diag(P, T,
    mu)^-1/2``; <= 0), ``s_procedure`` ``mu w_max^2 - alpha`` (<= 0), ``sector`` and
    ``region`` margins (>= 0).
    """
    P, G, T, mu, alpha = sol["P"], sol["G"], sol["T"], sol["mu"], sol["alpha"]
    K = np.ravel(np.asarray(K, np.float64))
    kappa = lam / (1.0 + lam)
    Q = np.zeros((6, 6))
    Q[:4, :4] = (1 - alpha) * P
    Q[4, :4] = Q[:4, 4] = -T * G
    Q[4, 4], Q[5, 5] = 2 * T, mu
    d = 1.0 / np.sqrt(np.r_[np.diag(P), T, max(mu, 1e-300)])
    worst = -math.inf
    for c in coefs:
        A, B = discrete_matrices(c, tau)
        M = np.hstack([A + kappa * np.outer(B, K), -kappa * B[:, None], B[:, None]])
        R = (M.T @ P @ M - Q) * np.outer(d, d)
        worst = max(worst, float(np.linalg.eigvalsh((R + R.T) / 2).max()))
    W = np.linalg.inv(P)
    KG = K - G
    return {"lmi": worst, "s_procedure": mu * (u_max / (1 + lam)) ** 2 - alpha,
            "sector": u_max**2 - float(KG @ W @ KG),
            "region": min(region[0] ** 2 - W[THETA_INDEX, THETA_INDEX],
                          region[1] ** 2 - W[3, 3])}


def passes(check: dict[str, float]) -> bool:
    """Whether a :func:`verify` report proves the claim: every margin has its sign, with no
    tolerance (a largest eigenvalue of 1e-9 is not a proof that it is <= 0)."""
    return (check["lmi"] <= 0.0 and check["s_procedure"] <= 0.0 and check["sector"] >= 0.0
            and check["region"] >= 0.0)


# =====================================================================================
# Certificates per lambda
# =====================================================================================
@dataclasses.dataclass(frozen=True, eq=False)
class RobustCertificate:
    """The certificate at one ``lam``: ``P [4, 4]`` and ``level`` (``E = {s' P s <=
    level}``), ``bounds`` (``sqrt(level (P^-1)_ii)``), region, rate, ``G`` and the
    :func:`verify` report ``check``; not ``certified``: ``reason``, the set fields None."""

    lam: float
    certified: bool
    reason: str
    P: np.ndarray | None = None
    level: float | None = None
    bounds: np.ndarray | None = None
    region: tuple[float, float] | None = None
    rate: float | None = None
    G: np.ndarray | None = None
    check: dict[str, float] | None = None

    @property
    def theta_bound(self) -> float | None:
        """Largest |theta| (rad) in the set, or None."""
        return None if self.bounds is None else float(self.bounds[THETA_INDEX])

    @property
    def x_bound(self) -> float | None:
        """Largest |x| (m) in the set, or None."""
        return None if self.bounds is None else float(self.bounds[X_INDEX])


def certify(lam: float, K, *, u_max: float, tau: float, model_error: float,
            plants: str = "segment", regions: Sequence[Sequence[float]] = DEFAULT_REGIONS,
            rates: Sequence[float] = DEFAULT_RATES, solver: str = "CLARABEL"
            ) -> RobustCertificate:
    """The smallest-|theta| certified set at ``lam`` over ``regions`` x ``rates`` whose NumPy
    re-check passes, else a not-certified :class:`RobustCertificate` with the reason."""
    lam = float(_lams([lam])[0])
    K = np.ravel(np.asarray(K, np.float64))
    kappa = lam / (1.0 + lam)
    best, reason = None, "the LMI is infeasible for every region and decay rate tried"
    for region in regions:
        region = (float(region[0]), float(region[1]))
        fam = plant_family(region, model_error, plants=plants)
        # Necessary: the unsaturated closed loop is Schur stable for every sampled plant.
        rho = max(np.abs(np.linalg.eigvals(A + kappa * np.outer(B, K))).max()
                  for A, B in (discrete_matrices(c, tau) for c in fam))
        if rho >= 1.0:
            reason = (f"the closed loop A + B lam/(1+lam) K is unstable for a plant of the "
                      f"family (spectral radius {rho:.6f}): the learner has full authority"
                      if lam == 0 else f"closed loop unstable (spectral radius {rho:.6f})")
            continue
        V = prune(fam)
        dense = plant_family(region, model_error, grid=tuple(2 * g + 1 for g in GRID),
                             plants=plants)
        for rate in rates:
            sol = solve_lmi(V, K, u_max, tau, lam, region, rate, solver)
            if sol is None:
                continue
            chk = verify(sol, dense, K, u_max, tau, lam, region)
            ok = passes(chk)
            if not ok:
                reason = f"a solution failed the NumPy re-check ({chk})"
                continue
            bounds = np.sqrt(np.diag(sol["W"]))
            if best is None or bounds[THETA_INDEX] < best.bounds[THETA_INDEX]:
                best = RobustCertificate(lam=lam, certified=True, reason="", P=sol["P"],
                                         level=1.0, bounds=bounds, region=region,
                                         rate=float(rate), G=sol["G"], check=chk)
    return best if best is not None else RobustCertificate(lam=lam, certified=False,
                                                           reason=reason)


def _ratio(bound: float | None, adv: dict[str, Any] | None, key: str) -> float | None:
    """``bound / adv[key]`` (the certificate's slack over an adversary's reach), or None."""
    if bound is None or adv is None or not adv[key] > 0:
        return None
    return float(bound / adv[key])


def _field(adv: dict[str, Any] | None, key: str):
    """``adv[key]``, or None without an adversary's report."""
    return None if adv is None else adv[key]


def _ellipsoid_json(c: RobustCertificate, adv: dict[str, Any] | None) -> dict[str, Any]:
    """The common ellipsoid's fields (one set for every plant, also switching)."""
    return {
        "certified": c.certified, "theta_bound": c.theta_bound, "x_bound": c.x_bound,
        "sets": None if not c.certified else {"P": c.P.tolist(), "level": c.level},
        "theta_adversarial": _field(adv, "theta_max"),
        "x_adversarial": _field(adv, "x_max"),
        "level_ratio_adversarial": _field(adv, "level_ratio_max"),
        "bound_over_reachable": _ratio(c.theta_bound, adv, "theta_reachable"),
        "bound_over_reachable_switching":
            _ratio(c.theta_bound, adv, "theta_reachable_switching"),
        "bounds": None if c.bounds is None else dict(zip(STATE_NAMES, c.bounds.tolist(),
                                                       strict=True)),
        "region": None if c.region is None else list(c.region),
        "rate": c.rate, "G": None if c.G is None else c.G.tolist(),
        "check": c.check, "reason": c.reason or None,
    }


@dataclasses.dataclass(frozen=True, eq=False)
class RobustResult:
    """:func:`cartpole_robust`'s result per ``lam``: the common ellipsoids ``certificates``,
    the per-cell sets ``cells`` (None if not computed), the prior's ``K``, ``u_max``,
    ``tau``, the family, solve times and the adversaries' reports (``adversary`` of the
    :meth:`primary` certificate, ``ellipsoid_adversary`` where both exist)."""

    lams: np.ndarray
    certificates: tuple[RobustCertificate, ...]
    K: np.ndarray
    u_max: float
    tau: float
    model_error: float
    plants: str
    seconds: float
    adversary: tuple[dict[str, Any] | None, ...] | None = None
    cells: tuple[Any, ...] | None = None
    cells_seconds: float = 0.0
    ellipsoid_adversary: tuple[dict[str, Any] | None, ...] | None = None

    def primary(self, i: int):
        """The per-cell certificate where it exists (the tighter one), else the ellipsoid."""
        if self.cells is not None and self.cells[i].certified:
            return self.cells[i]
        return self.certificates[i]

    @property
    def primaries(self) -> tuple[Any, ...]:
        """:meth:`primary` for every lam, in order."""
        return tuple(self.primary(i) for i in range(len(self.certificates)))

    def to_json(self) -> dict[str, Any]:
        """The CLI's JSON object: per lam the primary certificate's ``certified,
        theta_bound, x_bound, sets, theta_adversarial``, the ellipsoid's ``common_set``."""
        per = []
        for i, e in enumerate(self.certificates):
            c = self.primary(i)
            adv = None if self.adversary is None else self.adversary[i]
            e_adv = adv if c is e else (None if self.ellipsoid_adversary is None
                                        else self.ellipsoid_adversary[i])
            cell = self.cells[i] if self.cells is not None else None
            is_cells = c is not e
            per.append({
                "lam": e.lam, "certified": c.certified,
                "kind": (c.kind if is_cells else "ellipsoid") if c.certified else None,
                "theta_bound": c.theta_bound, "x_bound": c.x_bound,
                "sets": (c.sets_json() if is_cells else
                         None if not c.certified else {"P": c.P.tolist(), "level": c.level}),
                "theta_adversarial": _field(adv, "theta_max"),
                "x_adversarial": _field(adv, "x_max"),
                "gauge_adversarial": _field(adv, "level_ratio_max"),
                "theta_reachable": _field(adv, "theta_reachable"),
                "x_reachable": _field(adv, "x_reachable"),
                "theta_reachable_switching":
                    _field(adv, "theta_reachable_switching"),
                "x_reachable_switching": _field(adv, "x_reachable_switching"),
                "worst_plant": _field(adv, "worst_plant"),
                "theta_reachable_per_plant": _field(adv, "per_plant"),
                "bound_over_reachable": _ratio(c.theta_bound, adv, "theta_reachable"),
                "bound_over_reachable_switching":
                    _ratio(c.theta_bound, adv, "theta_reachable_switching"),
                "bounds": None if c.bounds is None or not c.certified else
                dict(zip(STATE_NAMES, c.bounds.tolist(), strict=True)),
                "cells_reason": None if cell is None else (cell.reason or None),
                "common_set": _ellipsoid_json(e, e_adv if e.certified else None),
                "reason": None if c.certified else
                "; ".join(r for r in (cell.reason if cell is not None else "", e.reason) if r),
                "state_bound": None if c.bounds is None or not c.certified else
                c.bounds.tolist(),
            })
        return {"method": "robust", "env": "cartpole", "lams": [float(v) for v in self.lams],
                "K": self.K.tolist(), "u_max": self.u_max, "tau": self.tau,
                "model_error": self.model_error, "plants": self.plants,
                "seconds": self.seconds, "cells_seconds": self.cells_seconds,
                "per_lam": per,
                "certified": [p["certified"] for p in per],
                "theta_bound": [p["theta_bound"] for p in per],
                "x_bound": [p["x_bound"] for p in per],
                "sets": [p["sets"] for p in per],
                "theta_adversarial": [p["theta_adversarial"] for p in per]}


def cartpole_robust(lams=(0.0, 1.0, 2.0, 4.0, 8.0, 16.0), *, model_error: float | None = None,
                    plants: str = "segment", regions=DEFAULT_REGIONS, rates=DEFAULT_RATES,
                    solver: str = "CLARABEL", cells: bool = True,
                    n_cells: int | None = None) -> RobustResult:
    """Certificates for the cartpole H-infinity prior at every ``lam``, cached per process:
    the common ellipsoid and, with ``cells``, ``n_cells`` per-cell sets of
    ``stability.zonotope``; ``model_error`` the crude model's (default the prior's). No
    adversary reports (``stability.adversary`` adds them)."""
    lam = _lams(lams)
    return _cartpole_robust(tuple(float(v) for v in lam.ravel()), model_error, plants,
                            tuple(tuple(float(x) for x in r) for r in regions),
                            tuple(float(r) for r in rates), solver, bool(cells),
                            None if n_cells is None else int(n_cells))


@functools.lru_cache(maxsize=8)
def _cartpole_robust(lam: tuple[float, ...], model_error, plants, regions, rates, solver,
                     cells=True, n_cells=None):
    from corerl_jax.stability.paper import cartpole_design

    lam = np.asarray(lam, np.float64)
    design = cartpole_design(model_error)
    me = float(design.params.masscart / cartpole.Params().masscart - 1.0)
    p = cartpole.Params()
    t0 = time.perf_counter()
    certs = tuple(certify(float(v), design.K, u_max=float(p.force_mag), tau=float(p.tau),
                          model_error=me, plants=plants, regions=regions, rates=rates,
                          solver=solver) for v in lam.ravel())
    seconds = time.perf_counter() - t0
    zs, t1 = None, time.perf_counter()
    if cells:
        zs = tuple(zonotope.certify_cells(
            float(v), design.K, u_max=float(p.force_mag), tau=float(p.tau), model_error=me,
            n_cells=zonotope.DEFAULT_CELLS if n_cells is None else n_cells, plants=plants)
            for v in lam.ravel())
    return RobustResult(lams=lam.ravel(), certificates=certs, K=np.ravel(design.K).copy(),
                        u_max=float(p.force_mag), tau=float(p.tau), model_error=me,
                        plants=plants, seconds=seconds, cells=zs,
                        cells_seconds=time.perf_counter() - t1)
