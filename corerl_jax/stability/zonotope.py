"""Peak-to-peak invariant sets of the mixed policy, one per cell of the plant family.

``stability.robust``'s ellipsoid needs ONE quadratic for every plant switching at every
step (none exists at lam <= 8), yet a physical plant is one unknown member of the family.
So the family ``t in [0, 1]`` is cut into ``n_cells`` intervals, each with a convex
``S_j``: for every plant of the cell and every learner sequence within the action bounds,
a state in ``S_j`` stays there under the mixed, clipped action on the NONLINEAR cartpole;
``theta_bound = max_j theta(S_j)``. One cell (derivation in ``docs/stability.md``):

* **nominal loop** ``A0 = A_m + kappa B_m K`` at the middle plant, ``kappa = lam/(1+lam)``;
* **bounded disturbances** through the velocity rows: the learner ``|w| <= u_max/(1+lam)``,
  the prior's dead zone ``<= kappa max(0, Ybar - u_max)``, the force's plant error ``eta
  B_m F + zeta B_perp F`` and the rest of the exact LPV coefficients, sampled on ``|theta|
  <= thbar``, ``|theta_dot| <= ombar`` and re-checked on a 2x denser grid;
* **the set** ``S = (1 - alpha)^-1 (W + A0 W + ... + A0^(s-1) W)`` (Rakovic et al. 2005),
  invariant when ``A0^s W`` lies in ``alpha W``;
* **a fixed point**: the amplitudes depend on the set's support values (``thbar``,
  ``ombar``, ``Ybar = max |Ks|``), the set is linear in them; iterate, inflate, and check
  that the amplitudes needed are below those used.

The l1 bound of a linear loop is exact for its worst input: these sets are tight against
the adversary on a fixed plant, the ellipsoid is not.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import time
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from corerl_jax.stability.common import STATE_NAMES, THETA_INDEX, X_INDEX
from corerl_jax.stability.lpv import discrete_matrices, lpv_coefficients, plant_params

__all__ = ["DEFAULT_CELLS", "CellSet", "ZonotopeCertificate", "cell_set", "certify_cells"]

DEFAULT_CELLS = 32  # 16 cells: |theta| bounds 1.2x larger; 64: 10 % smaller, twice the time
ALPHA = 1e-3  # Rakovic's alpha: the set is (1 - alpha)^-1 times the s-step reach
DELTA = 1e-7  # the two full-dimensional generators (m, rad): no physical meaning
MAX_STEPS = 40_000  # A0^s must shrink W into alpha W within this many steps
_INFLATE = np.array([1.001, 1.02, 1.05, 1.02])  # margin of the checked amplitudes
_SAMPLES = (25, 9)  # angle/rate points per half-axis, plants per cell (check: 2x)


def _coefficients(th: float, om: float, ta: float, tb: float, model_error: float,
                  dens: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact coefficients ``[N, 6]`` on a grid of the cell's plants x ``|theta| <= th`` x
    ``|theta_dot| <= om``, and the grid's theta, theta_dot."""
    n, nt = _SAMPLES[0] * dens, _SAMPLES[1] * dens
    T, TH, OM = np.meshgrid(np.linspace(ta, tb, nt), np.linspace(-th, th, 2 * n - 1),
                            np.linspace(-om, om, 2 * n - 1), indexing="ij")
    c = lpv_coefficients(TH, OM, *plant_params(T, model_error))
    return c.reshape(-1, 6), TH.ravel(), OM.ravel()


def _orbit(A: np.ndarray, G: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """``A^i G`` for ``i < steps`` as ``[steps, k, n]`` (the columns of ``G [n, k]`` as
    rows), and ``A^steps``."""
    n = A.shape[0]
    out = np.empty((steps, G.shape[1], n))
    M = np.eye(n)
    for i in range(steps):
        out[i] = (M @ G).T
        M = A @ M
    return out, M


def _by_rows(d, f, tail: tuple[int, ...], rows: int = 64) -> np.ndarray:
    """``f`` of the directions ``d [..., n]``, ``rows`` at a time: ``f``'s ``[rows,
    n_generators]`` temporary for all directions at once would be gigabytes."""
    d = np.asarray(d, np.float64)
    D = d.reshape(-1, d.shape[-1])
    out = np.empty((len(D), *tail))
    for i in range(0, len(D), rows):
        out[i:i + rows] = f(D[i:i + rows])
    out = out.reshape(d.shape[:-1] + tail)
    return out[()] if out.ndim == 0 else out  # one direction: a scalar, as before


@dataclasses.dataclass(frozen=True, eq=False)
class CellSet:
    """One cell's invariant set ``S = (1 - alpha)^-1 sum_{i<steps} A^i W``, ``W = {W_gens z :
    |z|_inf <= 1}``: ``plants`` ``[t_a, t_b]``; ``bounds`` the largest ``|s_i|`` in S (state
    order, named by ``names``); ``k_bound`` the largest |K s| (N); ``margins`` needed / used
    amplitude per disturbance (< 1)."""

    plants: tuple[float, float]
    nominal: float
    A: np.ndarray
    W_gens: np.ndarray
    steps: int
    alpha: float
    bounds: np.ndarray
    k_bound: float
    margins: np.ndarray
    names: tuple[str, ...] = STATE_NAMES

    @functools.cached_property
    def generators(self) -> np.ndarray:
        """All generators ``[steps * k, n]`` of S (scaled by ``(1 - alpha)^-1``)."""
        gens, _ = _orbit(self.A, self.W_gens, self.steps)
        return gens.reshape(-1, self.A.shape[0]) / (1.0 - self.alpha)

    def support(self, d) -> np.ndarray:
        """``max_{s in S} d's`` for directions ``d`` ``[..., n]`` (S is symmetric)."""
        return _by_rows(d, lambda D: np.abs(D @ self.generators.T).sum(-1), ())

    def boundary_point(self, d) -> np.ndarray:
        """The points of S that maximize ``d's`` (on the boundary), ``[..., n]``."""
        return _by_rows(d, lambda D: np.sign(D @ self.generators.T) @ self.generators,
                        (self.A.shape[0],))

    def gauge_bounds(self, s, tol: float = 1e-6, max_iter: int = 200
                     ) -> tuple[float, float]:
        """Bounds ``(lo, hi)`` on the smallest ``r`` with ``s`` in ``r S`` to ``tol`` (``hi <=
        1``: in S; ``lo > 1``: not), by Kelley's cutting planes on the dual ``max d's s.t.
        h(d) <= 1``: the LP over known vertices gives ``hi``, its solution ``d`` gives ``lo
        = d's / h(d)`` and a new vertex."""
        from scipy.optimize import linprog

        s = np.asarray(s, np.float64)
        if not np.any(s):
            return 0.0, 0.0
        rng = np.random.default_rng(0)
        n = s.shape[-1]
        d0 = np.vstack([np.eye(n), -np.eye(n), rng.normal(size=(64 - 2 * n, n)), s[None]])
        verts = list(self.boundary_point(d0))
        lo = float(np.max(d0 @ s / self.support(d0)))
        hi = float("inf")
        for _ in range(max_iter):
            r = linprog(-s, A_ub=np.asarray(verts), b_ub=np.ones(len(verts)),
                        bounds=[(None, None)] * n, method="highs")
            if r.status != 0:
                break
            d = r.x
            hi = min(hi, float(-r.fun))
            lo = max(lo, float(d @ s / self.support(d)))
            if hi - lo <= tol * hi:
                break
            verts.append(self.boundary_point(d))
        return lo, hi

    def facets(self, n_vertices: int = 1500, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``(normals [F, n], offsets [F])`` of the hull of ``n_vertices`` random support
        points (and the axes'), in the state's own units: ``normals @ s <= offsets`` is a
        polytope inside S (its vertices are points of S), so a state inside it is in S."""
        from scipy.spatial import ConvexHull

        scale = self.bounds  # qhull wants the set's axes of similar size
        n = self.A.shape[0]
        d = np.random.default_rng(seed).normal(size=(n_vertices, n)) / scale
        hull = ConvexHull(self.boundary_point(np.vstack([d, np.eye(n), -np.eye(n)])) / scale)
        return hull.equations[:, :n] / scale, -hull.equations[:, n]

    def contains_many(self, states, n_vertices: int = 1500, seed: int = 0) -> np.ndarray:
        """Exact membership of states ``[N, n]`` (bool ``[N]``): the hull of ``n_vertices``
        support points and its facets' support values decide most; :meth:`gauge_bounds`
        the few between."""
        X = np.atleast_2d(np.asarray(states, np.float64))
        normals, offsets = self.facets(n_vertices, seed)
        proj = X @ normals.T
        inner = (proj <= offsets * (1 - 1e-9)).all(axis=1)
        outer = (proj > self.support(normals) * (1 + 1e-9)).any(axis=1)
        out = inner.copy()
        for i in np.flatnonzero(~inner & ~outer):
            out[i] = self.gauge_bounds(X[i])[1] <= 1.0
        return out

    def gauge(self, s, tol: float = 1e-6) -> float:
        """The smallest ``r`` with ``s`` in ``r S`` (``<= 1``: in S), to ``tol``."""
        return self.gauge_bounds(s, tol)[1]

    def polygon(self, idx: Sequence[int]) -> np.ndarray:
        """Boundary ``[2, m]`` of the projection of S on coordinates ``idx`` (closed)."""
        g = self.generators[:, list(idx)]
        g = g[np.linalg.norm(g, axis=1) > 0]
        g = np.where((g[:, 1] < 0) | ((g[:, 1] == 0) & (g[:, 0] < 0)), -1.0, 1.0)[:, None] * g
        g = g[np.argsort(np.arctan2(g[:, 1], g[:, 0]))]
        start = -g.sum(0)
        pts = np.vstack([start, start + np.cumsum(2 * g, axis=0)])
        pts = np.vstack([pts, pts[-1] - np.cumsum(2 * g, axis=0)])
        step = max(1, len(pts) // 2000)
        return np.vstack([pts[::step], pts[:1]]).T

    def to_json(self) -> dict[str, Any]:
        """The cell's set as JSON (enough to rebuild S) with its bounds and margins."""
        return {"plants": list(self.plants), "nominal_plant": self.nominal,
                "A": self.A.tolist(), "W": self.W_gens.tolist(), "steps": self.steps,
                "alpha": self.alpha,
                "bounds": dict(zip(self.names, self.bounds.tolist(), strict=True)),
                "k_bound": self.k_bound, "margins": self.margins.tolist()}


def cell_set(lam: float, K, ta: float, tb: float, *, u_max: float, tau: float,
             model_error: float, iters: int = 400) -> tuple[CellSet | None, str]:
    """The invariant set of the cell ``[ta, tb]`` at ``lam``, or ``(None, reason)``."""
    K = np.ravel(np.asarray(K, np.float64))
    kappa, w_max = lam / (1.0 + lam), u_max / (1.0 + lam)
    tm = 0.5 * (ta + tb)
    c0 = lpv_coefficients(0.0, 0.0, *(float(v) for v in plant_params(tm, model_error)))
    A, B = discrete_matrices(c0, tau)
    A0 = A + kappa * np.outer(B, K)
    rho = float(np.abs(np.linalg.eigvals(A0)).max())
    if rho >= 1.0:
        return None, f"the nominal closed loop is unstable (spectral radius {rho:.6f})"
    E = np.eye(4)
    b_perp = np.array([0.0, -B[3], 0.0, B[1]])
    b_perp *= tau / np.linalg.norm(b_perp)
    unit = np.stack([B, b_perp, tau * E[1], tau * E[3], DELTA * E[0], DELTA * E[2]], 1)
    proj = np.array([[B[1], b_perp[1]], [B[3], b_perp[3]]]) / tau
    # Steps until A0^s maps W into alpha W (checked with the final amplitudes below).
    M, steps = np.eye(4), 0
    while steps < MAX_STEPS:
        M = A0 @ M
        steps += 1
        if steps % 500 == 0 and np.abs(M).max() < ALPHA * DELTA * 1e-3:
            break
    gens, M = _orbit(A0, unit, steps)  # [s, 6, 4] and A0^s
    dirs = np.stack([E[0], E[1], E[2], E[3], K])
    H = np.abs(np.einsum("skj,dj->skd", gens, dirs)).sum(0) / (1.0 - ALPHA)  # [6, 5]

    def needed(a, dens):
        b = a @ H
        th, om, Y = b[2], b[3], b[4]
        c, TH, OM = _coefficients(th, om, ta, tb, model_error, dens)
        dc = c - c0
        eta, zeta = np.abs(np.linalg.solve(proj, np.stack([dc[:, 2], dc[:, 5]]))).max(1)
        F = kappa * min(u_max, Y) + w_max  # largest force magnitude
        return b, np.array([w_max + kappa * max(0.0, Y - u_max) + eta * F, zeta * F,
                            np.abs(dc[:, 0] * TH + dc[:, 1] * OM).max(),
                            np.abs(dc[:, 3] * TH + dc[:, 4] * OM).max(), 1.0, 1.0])

    a = np.array([w_max, 0.0, 0.0, 0.0, 1.0, 1.0])
    for _ in range(iters):
        b, new = needed(a, 1)
        if not (np.isfinite(b).all() and b[2] < 1.0 and b[3] < 20.0):
            return None, (f"the disturbance bounds diverge (|theta| > {min(b[2], 1.0):.2g} "
                          "rad): the learner's share is too large for the prior")
        if np.allclose(new, a, rtol=1e-7):
            break
        a = new
    else:
        return None, f"the disturbance bounds did not converge in {iters} iterations"
    a = a * np.r_[_INFLATE, 1.0, 1.0]
    b, need = needed(a, 2)
    margins = need[:4] / a[:4]
    if (margins > 1.0).any():
        return None, f"the fixed point failed its dense re-check (needed/used {margins})"
    g = unit * a[None, :]
    gamma = np.linalg.solve(g[:, 2:6], M @ g)  # A0^s W in the span of W's last 4
    if np.abs(gamma).sum(1).max() > ALPHA:
        return None, f"A0^s W is not inside alpha W after {steps} steps"
    return CellSet(plants=(float(ta), float(tb)), nominal=float(tm), A=A0, W_gens=g,
                   steps=steps, alpha=ALPHA, bounds=b[:4].copy(), k_bound=float(b[4]),
                   margins=margins), ""


@dataclasses.dataclass(frozen=True, eq=False)
class CellsCertificate:
    """A per-cell certificate at one ``lam``: one invariant set per cell of plants;
    subclasses say what a set means in the JSON (``MEANING``) and add their bounds."""

    MEANING: ClassVar[str] = ""

    lam: float
    certified: bool
    reason: str
    cells: tuple[CellSet, ...] = ()
    seconds: float = 0.0
    kind: str = "zonotope_cells"

    @property
    def bounds(self) -> np.ndarray | None:
        """Largest coordinates over all cells' sets ``[n]``, or None."""
        return None if not self.cells else np.max([c.bounds for c in self.cells], axis=0)

    def cell_of(self, t: float) -> CellSet:
        """The set of the cell holding plant ``t``."""
        for c in self.cells:
            if c.plants[0] <= t <= c.plants[1]:
                return c
        raise ValueError(f"plant t = {t} is outside the family [0, 1]")

    def sets_json(self) -> dict[str, Any] | None:
        """The CLI's ``sets`` entry: every cell's :meth:`CellSet.to_json`, or None."""
        return None if not self.certified else {
            "kind": self.kind, "cells": [c.to_json() for c in self.cells],
            "meaning": self.MEANING}


@dataclasses.dataclass(frozen=True, eq=False)
class ZonotopeCertificate(CellsCertificate):
    """The cartpole's per-cell certificate, with ``RobustCertificate``'s fields where they
    mean the same (``certified``, ``reason``, ``bounds [4]``, ``theta_bound``, ``x_bound``)."""

    MEANING: ClassVar[str] = (
        "for plant t in cells[j].plants: S_j = (1 - alpha)^-1 * sum_{i < steps}"
        " A^i W, W = {W z : |z|_inf <= 1} (W: 4 x 6 generators), invariant")

    @property
    def theta_bound(self) -> float | None:
        """Largest |theta| (rad) over all cells' sets, or None."""
        return None if not self.certified else float(self.bounds[THETA_INDEX])

    @property
    def x_bound(self) -> float | None:
        """Largest |x| (m) over all cells' sets, or None."""
        return None if not self.certified else float(self.bounds[X_INDEX])


def certify_cells(lam: float, K, *, u_max: float, tau: float, model_error: float,
                  n_cells: int = DEFAULT_CELLS, plants: str = "segment"
                  ) -> ZonotopeCertificate:
    """The per-cell certificate at ``lam`` (not certified, with the first reason, if a cell
    has no set); ``plants``: "segment" (``n_cells`` cells) or "true" (one degenerate cell)."""
    if plants not in ("segment", "true"):
        raise ValueError(f"plants must be 'segment' or 'true', got {plants!r}")
    if n_cells < 1:
        raise ValueError(f"n_cells must be >= 1, got {n_cells}")
    t0 = time.perf_counter()
    edges = np.zeros(2) if plants == "true" else np.linspace(0.0, 1.0, int(n_cells) + 1)
    cells = []
    for ta, tb in itertools.pairwise(edges):
        cs, why = cell_set(float(lam), K, float(ta), float(tb), u_max=u_max, tau=tau,
                           model_error=model_error)
        if cs is None:
            return ZonotopeCertificate(lam=float(lam), certified=False,
                                       reason=f"plants [{ta:.3g}, {tb:.3g}]: {why}",
                                       seconds=time.perf_counter() - t0)
        cells.append(cs)
    return ZonotopeCertificate(lam=float(lam), certified=True, reason="", cells=tuple(cells),
                               seconds=time.perf_counter() - t0)


def summary(certs: Sequence[ZonotopeCertificate]) -> list[dict[str, Any]]:
    """Per lam: certified, theta_bound, x_bound, seconds (for tables)."""
    return [{"lam": c.lam, "certified": c.certified, "theta_bound": c.theta_bound,
             "x_bound": c.x_bound, "seconds": c.seconds} for c in certs]
