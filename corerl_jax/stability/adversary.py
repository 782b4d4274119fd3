"""An adversarial learner against a certified set, on the true NONLINEAR cartpole (JAX).

A certificate claims that no learner sequence within the action bounds leaves its set
under CORE-RL's action ``clip((u_rl + lam clip(K s)) / (1 + lam))``. From the set's
boundary two independent searches try to break it (:func:`attack`): gradient ascent over
whole sequences ``u_rl = u_max tanh(z)`` on the set's measure and on ``max_t theta_t^2``,
and a greedy bang-bang learner (each step the extreme action that maximizes the next
measure), per plant and with the plant switching every step (the claim covers that too).

From the origin, :func:`reach` measures how much of the set a learner can use, over
``DEFAULT_REACH_HORIZON`` steps (the slow cart mode builds up over hundreds): per plant of
the family, ascent from the peak-to-peak optimal bang-bang sequence of its linearisation
(:func:`l1_sequence`) and from random ones; and with the plant switching per step. A state
any switching sequence reaches is in every set that certifies the claim and holds the
origin: the switching reach bounds the smallest certified set from below.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from corerl_jax.stability.common import THETA_INDEX, X_INDEX
from envs_jax import cartpole

__all__ = ["attack", "attack_cells", "boundary_states", "family_params", "l1_sequence",
           "mixed_step", "reach", "rollout"]

DEFAULT_HORIZON = 150  # steps (3 s) per attack from the boundary
DEFAULT_ITERS = 60
DEFAULT_STARTS = 24
DEFAULT_REACH_HORIZON = 1000  # steps (20 s) from the origin: 4.4 time constants of 0.9956
DEFAULT_REACH_PLANTS = (0.0, 0.25, 0.5, 0.75, 1.0)  # points t of the family's segment
# The switching search: 60 steps left it short (0.039 against 0.046 rad at lam = 10), 150
# with 8 random starts is where 300 steps no longer gain.
DEFAULT_SWITCH_ITERS = 150
DEFAULT_SWITCH_STARTS = 8


def mixed_step(params: cartpole.Params, K, u_max, lam, s, u_rl):
    """One step of the true plant under CORE-RL's executed action (JAX, any dtype)."""
    u_prior = jnp.clip(K @ s, -u_max, u_max)
    a = jnp.clip((u_rl + lam * u_prior) / (1.0 + lam), -u_max, u_max)
    return cartpole.dynamics(params, s, a)


def rollout(params, K, u_max, lam, s0, u_seq):
    """States ``[T + 1, 4]`` from ``s0 [4]`` under learner actions ``u_seq [T]``."""

    def step(s, u):
        nxt = mixed_step(params, K, u_max, lam, s, u)
        return nxt, nxt

    _, traj = jax.lax.scan(step, s0, u_seq)
    return jnp.concatenate([s0[None], traj])


def boundary_states(P, level: float, n: int, seed: int = 0) -> np.ndarray:
    """``n`` states ``[n, 4]`` on ``{s' P s = level}``: each coordinate's +- extremes first,
    then random directions."""
    P = np.asarray(P, np.float64)
    W = np.linalg.inv(P)
    ext = [sg * math.sqrt(level) * W[:, i] / math.sqrt(W[i, i]) for i in range(4)
           for sg in (1.0, -1.0)]
    L = np.linalg.cholesky(W)
    d = np.random.default_rng(seed).normal(size=(max(n - len(ext), 0), 4))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rand = math.sqrt(level) * d @ L.T
    return np.vstack([np.asarray(ext), rand])[:n]


def _measure(kind: str, M, s):
    """The set's measure of ``s [..., 4]``: ``s' M s`` ("ellipsoid", ``M = P / level``) or
    ``max_d |d's| / h(d)`` ("support", ``M = D / h``: a lower bound on the gauge)."""
    if kind == "ellipsoid":
        return jnp.einsum("...i,ij,...j->...", s, M, s)
    return jnp.max(jnp.abs(s @ M.T), axis=-1)


@functools.partial(jax.jit, static_argnames=("horizon", "iters", "kind"))
def _attack_jax(stack, K, u_max, lam, M, s0s, z0, *, horizon, iters, kind="ellipsoid"):
    """All searches, vmapped over the stacked plants ``stack`` (one compile per shape)."""

    def measures(p, s0, z):
        traj = rollout(p, K, u_max, lam, s0, u_max * jnp.tanh(z))
        return traj, _measure(kind, M, traj)

    def ascend(p, s0, z0, which):
        def obj(z):
            traj, v = measures(p, s0, z)
            return jnp.stack([jnp.max(v), jnp.max(traj[:, THETA_INDEX] ** 2),
                              jnp.max(traj[:, X_INDEX] ** 2)])[which]

        g = jax.grad(obj)

        def body(z, eta):
            gz = g(z)
            return z + eta * gz / (jnp.max(jnp.abs(gz)) + 1e-300), None

        z, _ = jax.lax.scan(body, z0, jnp.geomspace(1.0, 0.01, iters))
        return measures(p, s0, z)

    def greedy(p, s0):
        def step(s, _):
            nxt = jax.vmap(lambda u: mixed_step(p, K, u_max, lam, s, u))(
                jnp.stack([-u_max, u_max]))
            s1 = nxt[jnp.argmax(_measure(kind, M, nxt))]
            return s1, s1

        _, traj = jax.lax.scan(step, s0, None, length=horizon)
        traj = jnp.concatenate([s0[None], traj])
        return traj, _measure(kind, M, traj)

    def greedy_switch(s0):
        """Greedy over the plants AND the two extreme actions at every step."""
        def step(s, _):
            nxt = jax.vmap(lambda p: jax.vmap(lambda u: mixed_step(p, K, u_max, lam, s, u))(
                jnp.stack([-u_max, u_max])))(stack).reshape(-1, 4)
            s1 = nxt[jnp.argmax(_measure(kind, M, nxt))]
            return s1, s1

        _, traj = jax.lax.scan(step, s0, None, length=horizon)
        traj = jnp.concatenate([s0[None], traj])
        return traj, _measure(kind, M, traj)

    def per_plant(p):
        out = {f"ascent{w}": jax.vmap(lambda s0, z, w=w: ascend(p, s0, z, w))(s0s, z0)
               for w in (0, 1)}
        out["greedy"] = jax.vmap(lambda s0: greedy(p, s0))(s0s)
        return out

    out = jax.vmap(per_plant)(stack)
    out["greedy_switch"] = jax.tree.map(lambda a: a[None],
                                        jax.vmap(greedy_switch)(s0s))
    return out


def family_params(ts, model_error: float) -> list[cartpole.Params]:
    """``cartpole.Params`` of the family's plants ``t`` (``stability.lpv.plant_params``)."""
    from corerl_jax.stability.lpv import plant_params

    mc, mp, ln = plant_params(np.asarray(ts, np.float64), model_error)
    return [cartpole.Params(masscart=float(a), masspole=float(b), length=float(c))
            for a, b, c in zip(np.ravel(mc), np.ravel(mp), np.ravel(ln), strict=True)]


def l1_sequence(params: cartpole.Params, K, lam: float, horizon: int, index: int = THETA_INDEX
                ) -> np.ndarray:
    """The ``+-1`` sequence ``[horizon]`` (times ``u_max``) that maximizes state ``index`` at
    the last step on the linearised unsaturated mix: the sign of the reversed impulse
    response of ``A + lam/(1+lam) B K``."""
    A, B = (np.asarray(v, np.float64) for v in cartpole.linearize(params))
    B = np.ravel(B)
    Acl = A + lam / (1.0 + lam) * np.outer(B, np.ravel(K))
    g, v = np.empty(horizon), B.copy()
    for k in range(horizon):
        g[k], v = v[index], Acl @ v
    return np.sign(g[::-1] + 1e-300)


@functools.partial(jax.jit, static_argnames=("iters", "iters_switch"))
def _reach_jax(stack, K, u_max, lam, z_fixed, z_sw, y_sw, base, me, *, iters, iters_switch):
    """Ascent on ``max_t theta_t^2`` from the origin, per plant of ``stack`` (starts
    ``z_fixed [plants, n, T]``) and switching (``t_k = sigmoid(y_k)`` along the family)."""

    def ascend(obj, x0, n):
        g = jax.grad(obj)

        def body(x, eta):
            gx = g(x)
            scale = jnp.max(jnp.abs(jax.tree.leaves(gx)[0])) + 1e-300
            return jax.tree.map(lambda a, b: a + eta * b / scale, x, gx), None

        return jax.lax.scan(body, x0, jnp.geomspace(1.0, 0.01, n))[0]

    def traj_fixed(p, z):
        return rollout(p, K, u_max, lam, jnp.zeros(4, z.dtype), u_max * jnp.tanh(z))

    def per_plant(p, zs):
        obj = lambda z: jnp.max(traj_fixed(p, z)[:, THETA_INDEX] ** 2)  # noqa: E731
        return jax.vmap(lambda z: traj_fixed(p, ascend(obj, z, iters)))(zs)

    def traj_switch(zy):
        z, y = zy
        scale = 1.0 + jax.nn.sigmoid(y) * me

        def step(s, inp):
            u, sc = inp
            p = base.replace(masscart=base.masscart * sc, masspole=base.masspole * sc,
                             length=base.length * sc)
            nxt = mixed_step(p, K, u_max, lam, s, u)
            return nxt, nxt

        _, tr = jax.lax.scan(step, jnp.zeros(4, z.dtype), (u_max * jnp.tanh(z), scale))
        return jnp.concatenate([jnp.zeros((1, 4), z.dtype), tr])

    obj_sw = lambda zy: jnp.max(traj_switch(zy)[:, THETA_INDEX] ** 2)  # noqa: E731
    fixed = jax.vmap(per_plant)(stack, z_fixed)
    switched = jax.vmap(lambda z, y: traj_switch(ascend(obj_sw, (z, y), iters_switch)))(
        z_sw, y_sw)
    return fixed, switched


def reach(K, u_max: float, lam: float, model_error: float, *,
          ts: Sequence[float] = DEFAULT_REACH_PLANTS, horizon: int = DEFAULT_REACH_HORIZON,
          iters: int = DEFAULT_ITERS, iters_switch: int = DEFAULT_SWITCH_ITERS,
          n_random: int = 2, n_switch: int = DEFAULT_SWITCH_STARTS, seed: int = 0
          ) -> dict[str, Any]:
    """The largest ``|theta|`` and ``|x|`` a learner reaches from the origin (float64):
    ``theta_reachable`` on one plant ``ts`` at a time (each in ``per_plant``) and
    ``theta_reachable_switching`` with the plant switching per step (``iters_switch``
    steps: that search starts far from its optimum)."""
    plants = family_params(ts, model_error)
    rng = np.random.default_rng(seed)
    zs = []
    for p in plants:
        l1 = np.stack([sg * l1_sequence(p, K, lam, horizon) for sg in (1.0, -1.0)])
        zs.append(np.vstack([3.0 * l1, rng.normal(size=(n_random, horizon))]))
    z_fixed = np.stack(zs)  # [plants, 2 + n_random, T]
    z_sw = np.vstack([z_fixed[0, :2], z_fixed[-1, :2], rng.normal(size=(n_switch, horizon))])
    y_sw = rng.normal(size=z_sw.shape)  # the ends' l1 starts begin near t = 0 and t = 1
    y_sw[:2] -= 4.0
    y_sw[2:4] += 4.0
    with jax.enable_x64(True):
        f64 = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731
        stack = jax.tree.map(lambda *v: jnp.asarray(v, jnp.float64), *plants)
        base = jax.tree.map(f64, cartpole.Params())
        fixed, switched = _reach_jax(stack, f64(np.ravel(np.asarray(K, np.float64))),
                                     f64(u_max), f64(lam), f64(z_fixed), f64(z_sw), f64(y_sw),
                                     base, f64(model_error), iters=int(iters),
                                     iters_switch=int(iters_switch))
        fixed, switched = np.asarray(fixed), np.asarray(switched)
    per = np.abs(fixed[..., THETA_INDEX]).max(axis=(1, 2))
    th, x = float(per.max()), float(np.abs(fixed[..., X_INDEX]).max())
    # A fixed plant is one switching sequence, so the switching reach includes it.
    return {"theta_reachable": th, "x_reachable": x,
            "theta_reachable_switching": max(th, float(np.abs(switched[..., THETA_INDEX]).max())),
            "x_reachable_switching": max(x, float(np.abs(switched[..., X_INDEX]).max())),
            "per_plant": {f"{t:g}": float(v) for t, v in zip(ts, per, strict=True)},
            "worst_plant": float(ts[int(np.argmax(per))]), "reach_horizon": int(horizon)}


def attack(P, level: float, K, u_max: float, lam: float,
           plants: Sequence[cartpole.Params] | None = None, *, n_starts: int = DEFAULT_STARTS,
           horizon: int = DEFAULT_HORIZON, iters: int = DEFAULT_ITERS, seed: int = 0,
           model_error: float | None = None, reach_horizon: int = DEFAULT_REACH_HORIZON,
           with_reach: bool = True) -> dict[str, Any]:
    """Try to drive a state of ``{s' P s <= level}`` out of it on ``plants`` (default: the
    family's ends and midpoint). Returns ``level_ratio_max`` (max ``V(s_t)/level``; > 1
    breaks the certificate), per-search ``ratios``, ``theta_max``, ``x_max`` (from the
    boundary, starts included), the worst start and, ``with_reach``, :func:`reach`'s keys.
    """
    from corerl_jax.priors import cartpole as cartpole_priors

    if model_error is None:
        model_error = cartpole_priors.DEFAULT_MODEL_ERROR
    if plants is None:
        plants = family_params((0.0, 0.5, 1.0), model_error)
    s0s = boundary_states(P, level, n_starts, seed)
    rng = np.random.default_rng(seed)
    z0 = rng.normal(size=(len(s0s), int(horizon)))
    with jax.enable_x64(True):
        stack = jax.tree.map(lambda *v: jnp.asarray(v, jnp.float64), *plants)
        f64 = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731
        out = _attack_jax(stack, f64(np.ravel(np.asarray(K, np.float64))), f64(u_max),
                          f64(lam), f64(np.asarray(P, np.float64) / level), f64(s0s),
                          f64(z0), horizon=int(horizon), iters=int(iters))
        out = jax.tree.map(np.asarray, out)
    searches = ("ascent0", "ascent1", "greedy", "greedy_switch")
    ratios = {k: float(out[k][1].max()) for k in searches}
    trajs = np.concatenate([out[k][0].reshape(-1, 4) for k in searches])
    v_all = out["ascent0"][1]  # [plants, starts, T + 1]
    worst = np.unravel_index(np.argmax(v_all), v_all.shape)
    rep = {"level_ratio_max": max(ratios.values()), "ratios": ratios,
           "theta_max": float(np.abs(trajs[:, THETA_INDEX]).max()),
           "x_max": float(np.abs(trajs[:, X_INDEX]).max()),
           "worst_start": s0s[worst[1]].tolist(), "n_starts": int(n_starts),
           "horizon": int(horizon), "iters": int(iters), "n_plants": len(plants)}
    if with_reach:
        rep.update(reach(K, u_max, lam, float(model_error), horizon=int(reach_horizon),
                         iters=int(iters), seed=seed))
    return rep


def _cell_directions(cell, K, n_random: int, seed: int) -> np.ndarray:
    """Unit directions the cell attack measures support ratios along: axes, ``K``, random."""
    d = np.vstack([np.eye(4), np.ravel(np.asarray(K, np.float64))[None],
                   np.random.default_rng(seed).normal(size=(n_random, 4))])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def attack_cells(cert, K, u_max: float, lam: float, model_error: float, *,
                 cells: Sequence[int] | None = None, n_starts: int = DEFAULT_STARTS,
                 horizon: int = DEFAULT_HORIZON, iters: int = DEFAULT_ITERS,
                 n_directions: int = 48, n_exact: int = 8, seed: int = 0,
                 reach_horizon: int = DEFAULT_REACH_HORIZON,
                 iters_switch: int = DEFAULT_SWITCH_ITERS) -> dict[str, Any]:
    """Try to drive a state out of a ``stability.zonotope`` certificate's sets.

    Per cell of ``cells`` (default: both ends' and the largest |theta| bound's), from its
    boundary on its end and middle plants, :func:`attack`'s searches on the support ratio
    ``max_d d's_t / h(d)``, a lower bound on the gauge (> 1: a proven exit). The ``n_exact``
    states of largest ratio get their exact gauge: ``gauge_max`` <= 1 proves them inside,
    ``gauge_lower_max`` > 1 would break the certificate. Adds :func:`reach`'s keys."""
    if cells is None:
        worst = int(np.argmax([c.bounds[THETA_INDEX] for c in cert.cells]))
        cells = sorted({0, len(cert.cells) - 1, worst})
    rng = np.random.default_rng(seed)
    Kf = np.ravel(np.asarray(K, np.float64))
    per_cell, ratio_max, gauge_max, worst_start = [], 0.0, 0.0, None
    gauge_lower, theta_max, x_max = 0.0, 0.0, 0.0
    for j in cells:
        cs = cert.cells[j]
        D = _cell_directions(cs, Kf, n_directions, seed + j)
        M = D / cs.support(D)[:, None]
        d0 = np.vstack([np.eye(4), -np.eye(4), Kf[None], -Kf[None],
                        rng.normal(size=(max(n_starts - 10, 0), 4))])[:n_starts]
        s0s = cs.boundary_point(d0)
        z0 = rng.normal(size=(len(s0s), int(horizon)))
        plants = family_params((cs.plants[0], cs.nominal, cs.plants[1]), model_error)
        with jax.enable_x64(True):
            stack = jax.tree.map(lambda *v: jnp.asarray(v, jnp.float64), *plants)
            f64 = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731
            out = _attack_jax(stack, f64(Kf), f64(u_max), f64(lam), f64(M), f64(s0s),
                              f64(z0), horizon=int(horizon), iters=int(iters),
                              kind="support")
            out = jax.tree.map(np.asarray, out)
        # After the first step (the starts are on the boundary by construction).
        tr = np.concatenate([out[k][0][..., 1:, :].reshape(-1, 4) for k in out])
        rt = np.concatenate([out[k][1][..., 1:].reshape(-1) for k in out])
        top = np.argsort(rt)[::-1][:n_exact]
        gauges = [cs.gauge_bounds(tr[i]) for i in top]
        g_hi = max(hi for _, hi in gauges)
        g_lo = max(lo for lo, _ in gauges)
        gauge_lower = max(gauge_lower, g_lo)
        per_cell.append({"cell": int(j), "plants": list(cs.plants),
                         "support_ratio_max": float(rt.max()), "gauge_max": float(g_hi),
                         "gauge_lower_max": float(g_lo),
                         "theta_max": float(max(np.abs(tr[:, THETA_INDEX]).max(),
                                                np.abs(s0s[:, THETA_INDEX]).max())),
                         "theta_bound": float(cs.bounds[THETA_INDEX])})
        theta_max = max(theta_max, per_cell[-1]["theta_max"])
        x_max = max(x_max, float(np.abs(tr[:, X_INDEX]).max()),
                    float(np.abs(s0s[:, X_INDEX]).max()))
        if g_hi >= gauge_max:
            worst_start = tr[top[0]].tolist()
        ratio_max, gauge_max = max(ratio_max, float(rt.max())), max(gauge_max, g_hi)
    rep = {"gauge_max": gauge_max, "gauge_lower_max": gauge_lower,
           "support_ratio_max": ratio_max,
           "level_ratio_max": gauge_max,  # the measure the ellipsoid attack reports
           "theta_max": theta_max, "x_max": x_max, "cells": per_cell,
           "worst_state": worst_start, "n_starts": int(n_starts), "horizon": int(horizon),
           "iters": int(iters), "n_plants": 3}
    rep.update(reach(K, u_max, lam, float(model_error), horizon=int(reach_horizon),
                     iters=int(iters), iters_switch=int(iters_switch), seed=seed))
    return rep
