"""Per-cell invariant sets for ANY env and linear prior (``stability.system``).

``stability.zonotope``'s construction without a closed-form model: each cell of the
family gets a zonotope ``S_j`` such that for every plant of the cell and every learner
action within the env's bounds, a state in ``x* + S_j`` stays there under the clipped mix
on the simulator. About the middle plant linearized at ``(x*, u0)``: the nominal loop
``A0 = A_m + kappa B_m K``; a disturbance ``W`` from the learner's share ``(u_rl -
u0)/(1 + lam)``, the prior's dead zone and observation remainder, the clip's dead zone and
the simulator's remainder (``SimSystem.remainder_max``, sampled); ``S = (1 - alpha)^-1
sum_{i<s} A0^i W`` at the amplitudes' fixed point, re-checked on twice the samples.
"""

from __future__ import annotations

import dataclasses
import time
from typing import ClassVar

import numpy as np

from corerl_jax.stability.system import SimSystem, unit_samples
from corerl_jax.stability.zonotope import CellsCertificate, CellSet

__all__ = ["DEFAULT_CELLS", "SystemCertificate", "certify_system", "learner_share",
           "overpowered"]

DEFAULT_CELLS = 8
PLANTS = (3, 5)  # plants per cell in the fixed point and in the re-check
SAMPLES = (1024, 2048)  # random points of the box (after its vertices), same
ALPHA = 1e-3
DELTA = 1e-7  # floor of every box amplitude (full-dimensional W)
MAX_STEPS = 40_000
ITERS = 80
RTOL = 1e-4
GROWTH = 1e3  # the bounds diverge once they exceed the learner-only ones this many times
INFLATE = (1.001, 1.05)  # the learner's share, the sampled parts (prior, remainder)


@dataclasses.dataclass(frozen=True, eq=False)
class SystemCertificate(CellsCertificate):
    """The per-cell certificate of a :class:`SimSystem` at one ``lam``: ``cells`` about
    ``x_eq``, ``state_bound`` (the largest ``|x_i - x*_i|``), ``reason``, ``seconds``."""

    MEANING: ClassVar[str] = (
        "for plant t in cells[j].plants: x - x* in S_j = (1 - alpha)^-1 *"
        " sum_{i < steps} A^i W, W = {W z : |z|_inf <= 1}, invariant")

    @property
    def state_bound(self) -> list[float] | None:
        """:attr:`bounds` as a list (None if not certified)."""
        return None if not self.certified else self.bounds.tolist()


def overpowered(sys_: SimSystem, lam: float) -> str:
    """Why the learner outweighs the saturated prior at ``lam``, or ``""``: its share
    ``(u_rl - u0)/(1 + lam)`` at an end of its bounds beats the prior's largest
    counter-action ``lam/(1 + lam) (u - u0)``, so a constant push drives an integrator
    plant (a cart, a joint) out of any bounded set."""
    kappa = lam / (1.0 + lam)
    fb, u0 = sys_.feedback, sys_.u_eq
    for i in range(sys_.m):
        for push, counter in ((sys_.learner_high[i] - u0[i], u0[i] - fb.low[i]),
                              (u0[i] - sys_.learner_low[i], fb.high[i] - u0[i])):
            if push / (1.0 + lam) > kappa * counter:
                return (f"the learner can overpower the prior at lambda = {lam:g}: its share"
                        f" (u_rl - u0)/(1 + lam) reaches {push / (1.0 + lam):.4g} within the"
                        f" env's action bounds [{sys_.learner_low[i]:g},"
                        f" {sys_.learner_high[i]:g}], the saturated prior's"
                        f" lam/(1 + lam) (u - u0) at most {kappa * counter:.4g} (its bounds"
                        f" [{fb.low[i]:g}, {fb.high[i]:g}]), so the disturbance bounds diverge")
    return ""


def _orbit_sums(A0, G, dirs):
    """``steps`` until ``A0^s`` is negligible, ``H[k, d] = sum_i |dirs_d A0^i G_k| /
    (1 - alpha)`` and ``A0^steps``."""
    n = A0.shape[0]
    M, H, steps = np.eye(n), np.zeros((G.shape[1], dirs.shape[0])), 0
    while steps < MAX_STEPS:
        H += np.abs(dirs @ M @ G).T
        M = A0 @ M
        steps += 1
        if np.abs(M).max() < ALPHA * DELTA * 1e-3:
            break
    return steps, H / (1.0 - ALPHA), M


def learner_share(sys_: SimSystem, lam: float) -> np.ndarray:
    """The largest ``|w| = |u_rl - u0| / (1 + lam)`` ``[m]`` within the env's action bounds."""
    return np.maximum(sys_.learner_high - sys_.u_eq, sys_.u_eq - sys_.learner_low) / (1.0 + lam)


def _mix_bound(sys_: SimSystem, kappa, w_max, Y, r):
    """``F >= |mix - u0|`` before the clip ``[C, m]`` (the prior's part up to its wider
    side), and the clip's limits: ``lo``, ``hi`` (``[m]``, about ``u0``)."""
    fb = sys_.feedback
    p_max = np.maximum(fb.high - sys_.u_eq, sys_.u_eq - fb.low)
    F = kappa * np.minimum(p_max, Y + r) + w_max
    return F, sys_.learner_low - sys_.u_eq, sys_.learner_high - sys_.u_eq


def _action_range(sys_: SimSystem, kappa, w_max, Y, r):
    """The deviations ``a - u0`` the clipped mix can take: ``[C, m]`` low and high."""
    F, lo, hi = _mix_bound(sys_, kappa, w_max, Y, r)
    return np.maximum(lo, -F), np.minimum(hi, F)


def _needed(sys_, cells, a, kappa, w_max, dens, seed):
    """Amplitudes ``[C, m + n]`` the cells' sets need when built with ``a``; bounds ``b``."""
    n, m = sys_.n, sys_.m
    b = np.einsum("ck,ckd->cd", a, cells["H"])
    bx, Y = b[:, :n], b[:, n:]
    ux = unit_samples(n, SAMPLES[dens], seed)
    uu = np.random.default_rng(seed + 1).uniform(-1.0, 1.0, (len(ux), m))
    uu[: 2 ** min(n, 12)] = np.sign(uu[: 2 ** min(n, 12)])  # the vertices' actions: extremes
    dX = bx[:, None, :] * ux[None]
    r = sys_.obs_remainder_max(dX)
    lo, hi = _action_range(sys_, kappa, w_max, Y, r)
    dU = lo[:, None] + (uu[None] + 1.0) / 2.0 * (hi - lo)[:, None]
    c, e, finite = sys_.remainder_max(cells["params"][dens], cells["A"], cells["B"], dX, dU)
    u_lim = np.minimum(sys_.feedback.high - sys_.u_eq, sys_.u_eq - sys_.feedback.low)
    q = np.maximum(0.0, Y + r - u_lim) + r  # the prior's dead zone and observation remainder
    F, clo, chi = _mix_bound(sys_, kappa, w_max, Y, r)
    clip = np.maximum(0.0, F - np.minimum(chi, -clo))  # the dead zone of the mix's clip
    need = np.hstack([w_max + kappa * q + clip + c, np.maximum(e, DELTA)])
    return b, need, finite


def _prepare(sys_: SimSystem, lam: float, n_cells: int):
    """Per cell: plants, nominal loop, unit generators and orbit sums; or a reason."""
    kappa = lam / (1.0 + lam)
    edges = np.linspace(0.0, 1.0, n_cells + 1) if sys_.segment else np.zeros(2)
    ta, tb = edges[:-1], edges[1:]
    A, B, _ = sys_.linearize(0.5 * (ta + tb))
    cells = {"ta": ta, "tb": tb, "A": A, "B": B, "A0": [], "G": [], "H": [], "M": [],
             "steps": []}
    dirs = np.vstack([np.eye(sys_.n), sys_.K])
    for j in range(len(ta)):
        A0 = A[j] + kappa * B[j] @ sys_.K
        rho = float(np.abs(np.linalg.eigvals(A0)).max())
        if rho >= 1.0:
            return None, (f"plants [{ta[j]:.3g}, {tb[j]:.3g}]: the nominal closed loop is"
                          f" unstable (spectral radius {rho:.6f})")
        G = np.hstack([B[j], np.eye(sys_.n)])
        steps, H, M = _orbit_sums(A0, G, dirs)
        for k, v in (("A0", A0), ("G", G), ("H", H), ("M", M), ("steps", steps)):
            cells[k].append(v)
    cells["H"] = np.stack(cells["H"])
    cells["params"] = [sys_.params(ta[:, None] + (tb - ta)[:, None]
                                   * np.linspace(0.0, 1.0, p)[None]) for p in PLANTS]
    return cells, ""


def certify_system(sys_: SimSystem, lam: float, *, n_cells: int = DEFAULT_CELLS,
                   seed: int = 0) -> SystemCertificate:
    """The per-cell certificate at ``lam`` (see the module), or not certified with why."""
    t0 = time.perf_counter()
    lam = float(lam)

    def fail(why):
        return SystemCertificate(lam=lam, certified=False, reason=why,
                                 seconds=time.perf_counter() - t0)

    cells, why = _prepare(sys_, lam, int(n_cells))
    if cells is None:
        return fail(why)
    kappa = lam / (1.0 + lam)
    w_max = learner_share(sys_, lam)
    C, n, m = len(cells["ta"]), sys_.n, sys_.m
    a = np.hstack([np.tile(w_max, (C, 1)), np.full((C, n), DELTA)])
    b0 = None
    for _ in range(ITERS):
        b, new, finite = _needed(sys_, cells, a, kappa, w_max, 0, seed)
        b0 = b if b0 is None else b0
        if not (finite.all() and np.isfinite(b).all()) or (b > GROWTH * b0 + 1e-12).any():
            return fail(overpowered(sys_, lam) or "the disturbance bounds diverge: the"
                        " learner's share is too large for the prior (or the simulator leaves"
                        " its valid range)")
        if (new <= a * (1.0 + RTOL)).all():  # what the set needs, it has: a fixed point
            break
        a = np.maximum(new, a)  # monotone: the bounds only grow (float32 noise would cycle)
    else:
        return fail(overpowered(sys_, lam)
                    or f"the disturbance bounds did not converge in {ITERS} iterations")
    # margins: the learner's share is exact; what was sampled gets INFLATE[1]
    a = np.hstack([w_max * INFLATE[0] + (a[:, :m] - w_max) * INFLATE[1], a[:, m:] * INFLATE[1]])
    b, need, finite = _needed(sys_, cells, a, kappa, w_max, 1, seed + 7)
    margins = need / a
    if not finite.all() or (margins > 1.0).any():
        return fail(f"the fixed point failed its dense re-check (needed/used up to"
                    f" {margins.max():.6f})")
    out = []
    for j in range(C):
        g = cells["G"][j] * a[j][None, :]
        gamma = np.linalg.solve(np.diag(a[j, m:]), cells["M"][j] @ g)
        if np.abs(gamma).sum(1).max() > ALPHA:
            return fail(f"A0^s W is not inside alpha W after {cells['steps'][j]} steps")
        out.append(CellSet(plants=(float(cells["ta"][j]), float(cells["tb"][j])),
                           nominal=float(0.5 * (cells["ta"][j] + cells["tb"][j])),
                           A=cells["A0"][j], W_gens=g, steps=int(cells["steps"][j]),
                           alpha=ALPHA, bounds=b[j, :n].copy(), k_bound=float(b[j, n:].max()),
                           margins=margins[j], names=sys_.names))
    return SystemCertificate(lam=lam, certified=True, reason="", cells=tuple(out),
                             seconds=time.perf_counter() - t0)
