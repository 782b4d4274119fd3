"""The cartpole plant family in exact quasi-LPV form, which ``stability.robust`` and
``stability.zonotope`` share so that neither imports the other's internals.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from envs_jax import cartpole

__all__ = ["GRID", "continuous_matrices", "discrete_matrices", "lpv_coefficients",
           "plant_family", "plant_params", "prune"]

GRID = (7, 5)  # plants x angles of the LMI's vertex grid (verification: 2x denser, +1)


def plant_params(t, model_error: float, true_params: cartpole.Params | None = None):
    """Plant ``t`` in [0, 1] (true cartpole to crude model): ``(masscart, masspole,
    length)``, ``(1 + t model_error)`` times the true ones, float64 of ``t``'s shape."""
    p = cartpole.Params() if true_params is None else true_params
    s = 1.0 + np.asarray(t, np.float64) * float(model_error)
    return float(p.masscart) * s, float(p.masspole) * s, float(p.length) * s


def lpv_coefficients(theta, omega, masscart, masspole, length,
                     gravity: float = 9.8) -> np.ndarray:
    """The six coefficients ``[c_x_th, c_x_om, c_x_F, c_th_th, c_th_om, c_th_F]`` with
    ``x_acc = c_x_th theta + c_x_om theta_dot + c_x_F F`` and the same for ``theta_acc``,
    EXACT for ``envs_jax.cartpole.continuous_dynamics`` at ``(theta, omega = theta_dot)``
    (broadcast; shape ``[..., 6]``)."""
    th, om = np.asarray(theta, np.float64), np.asarray(omega, np.float64)
    mc, mp, ln = (np.asarray(v, np.float64) for v in (masscart, masspole, length))
    M, ml = mc + mp, mp * ln
    c, nu, sinc = np.cos(th), om * np.sin(th), np.sinc(th / np.pi)
    D = ln * (4.0 / 3.0 - mp * c**2 / M)
    c_tt, c_to, c_tF = gravity * sinc / D, -c * ml * nu / (M * D), -c / (M * D)
    c_xt = -(ml * c / M) * c_tt
    c_xo = ml * nu / M - (ml * c / M) * c_to
    c_xF = 1.0 / M - (ml * c / M) * c_tF
    return np.stack(np.broadcast_arrays(c_xt, c_xo, c_xF, c_tt, c_to, c_tF), axis=-1)


def continuous_matrices(coef) -> tuple[np.ndarray, np.ndarray]:
    """``F [4, 4]``, ``b [4]`` of ``ds/dt = F s + b F_force`` for one coefficient vector."""
    F = np.zeros((4, 4))
    F[0, 1] = F[2, 3] = 1.0
    F[1, 2], F[1, 3], F[3, 2], F[3, 3] = coef[0], coef[1], coef[3], coef[4]
    return F, np.array([0.0, coef[2], 0.0, coef[5]])


def discrete_matrices(coef, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Euler step ``s+ = A s + B a``: ``A = I + tau F``, ``B = tau b`` (``[4, 4]``, ``[4]``)."""
    F, b = continuous_matrices(coef)
    return np.eye(4) + tau * F, tau * b


def plant_family(region: Sequence[float], model_error: float, grid: Sequence[int] = GRID,
                 plants: str = "segment") -> np.ndarray:
    """Coefficient vectors ``[N, 6]`` on a grid of plants x angles x the two signs of
    ``nu = theta_dot sin theta`` at ``|theta_dot| = omega_max`` (the coefficients are affine
    in ``nu`` and even in ``theta``). ``plants``: "segment" (true to crude) or "true"."""
    th_max, om_max = (float(v) for v in region)
    n_t, n_th = (int(v) for v in grid)
    ts = np.linspace(0.0, 1.0, n_t) if plants == "segment" else np.zeros(1)
    if plants not in ("segment", "true"):
        raise ValueError(f"plants must be 'segment' or 'true', got {plants!r}")
    T, TH, SG = np.meshgrid(ts, np.linspace(0.0, th_max, n_th), [-1.0, 1.0], indexing="ij")
    mc, mp, ln = plant_params(T, model_error)
    return lpv_coefficients(TH, SG * om_max, mc, mp, ln).reshape(-1, 6)


def prune(V: np.ndarray) -> np.ndarray:
    """The points of ``V`` that are not convex combinations of the others (LP per point)."""
    from scipy.optimize import linprog

    V = np.unique(np.round(V, 14), axis=0)
    keep = []
    for i in range(len(V)):
        others = np.delete(V, i, axis=0)
        r = linprog(np.zeros(len(others)), A_eq=np.vstack([others.T, np.ones(len(others))]),
                    b_eq=np.r_[V[i], 1.0], bounds=[(0, None)] * len(others), method="highs")
        if r.status != 0:
            keep.append(i)
    return V[keep]
