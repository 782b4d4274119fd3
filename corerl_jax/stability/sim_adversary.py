"""An adversarial learner for ANY env against a ``stability.cells`` certificate (JAX).

The executed action is CORE-RL's, ``clip((u_rl + lam prior(obs)) / (1 + lam), low, high)``,
with the sweep's prior pytree and the env's own ``next_state``; ``u_rl`` ranges over the
env's action bounds, as in the sweep.

:func:`attack` runs ``stability.adversary``'s two searches (``u_rl = mid + half tanh(z)``)
from the boundary of the true plant's, the design model's and the largest bound's cells, on
the support ratio (> 1: a proven exit). :func:`reach` measures from ``x*`` how much of the
set a learner can use, which bounds from below every set that certifies the claim.
"""

from __future__ import annotations

import functools
import itertools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from corerl_jax.priors import from_sim
from corerl_jax.stability.system import SimSystem

__all__ = ["attack", "attack_many", "reach", "reach_horizon", "reach_many"]

ATTACK_HORIZON = 100
# Gradient steps. More did not search better: on the cartpole and the extending.md
# pendulum, the attack's support ratios were the same at 10, 20 and 40 steps and the
# reach the same or larger at 15 and 30 than at 60 (benchmarks/reports/stability_systems.md);
# each step is a gradient through the whole horizon, most of a simulator's minutes.
ATTACK_ITERS = 20
ATTACK_STARTS = 16
REACH_ITERS = 20
REACH_RANDOM = 2
N_EXACT = 6


def _executed(env, prior, lam, x, u_rl, low, high):
    u_prior = prior(env.observe(x))
    return jnp.clip((u_rl + lam * u_prior) / (1.0 + lam), low, high)


def _rollout(env, prior, lam, x0, u_seq, low, high):
    def step(x, u):
        nxt = env.next_state(x, _executed(env, prior, lam, x, u, low, high))
        return nxt, nxt

    _, xs = jax.lax.scan(step, x0, u_seq)
    return jnp.concatenate([x0[None], xs])


def _measure(M, x_eq, xs):
    return jnp.max(jnp.abs((xs - x_eq[None]) @ M.T), axis=-1)


@functools.partial(jax.jit, static_argnums=(0, 10))
def _ascent(env, stack, prior, lam, M, x_eq, s0s, z0, low, high, iters):
    """Gradient ascent on ``max_t measure``, per plant ``p`` with its ``lam[p]``, ``M[p]``,
    ``s0s[p]``, ``z0[p]``: the best iterate's trajectories ``[P, S, T + 1, n]``."""
    mid, half = (low + high) / 2, (high - low) / 2

    def per_plant(p, lam, M, s0s, z0):
        e = from_sim.with_params(env, p)

        def traj(s0, z):
            return _rollout(e, prior, lam, s0, mid[None] + half[None] * jnp.tanh(z), low, high)

        def one(s0, z):
            def score(z):
                xs = traj(s0, z)
                return jnp.max(_measure(M, x_eq, xs)), xs

            vg = jax.value_and_grad(score, has_aux=True)

            def body(carry, eta):
                z, best, best_xs = carry
                (v, xs), gz = vg(z)
                better = v > best  # the best iterate so far (its forward pass is the grad's)
                best_xs = jnp.where(better, xs, best_xs)
                return (z + eta * gz / (jnp.max(jnp.abs(gz)) + 1e-30),
                        jnp.maximum(v, best), best_xs), None

            # the last step size 0 scores the final iterate without moving it
            etas = jnp.concatenate([jnp.geomspace(1.0, 0.01, iters), jnp.zeros(1)])
            xs0 = jnp.zeros((z.shape[0] + 1, s0.shape[0]), s0.dtype)
            (_, _, xs), _ = jax.lax.scan(body, (z, -jnp.inf, xs0), etas)
            return xs

        return jax.vmap(one)(s0s, z0)

    return jax.vmap(per_plant)(stack, lam, M, s0s, z0)


@functools.partial(jax.jit, static_argnums=(0, 9))
def _greedy(env, stack, prior, lam, M, x_eq, s0s, corners, low, horizon):
    """The greedy bang-bang learner, per plant with its own ``lam[p]``, ``M[p]`` and starts
    ``s0s[p]``: trajectories ``[P, S, T + 1, n]``."""
    high = jnp.max(corners, axis=0)

    def per_plant(p, lam, M, s0s):
        e = from_sim.with_params(env, p)

        def one(s0):
            def step(x, _):
                nxt = jax.vmap(lambda u: e.next_state(
                    x, _executed(e, prior, lam, x, u, low, high)))(corners)
                x1 = nxt[jnp.argmax(_measure(M, x_eq, nxt))]
                return x1, x1

            _, xs = jax.lax.scan(step, s0, None, length=horizon)
            return jnp.concatenate([s0[None], xs])

        return jax.vmap(one)(s0s)

    return jax.vmap(per_plant)(stack, lam, M, s0s)


def _bounds(sys_: SimSystem):
    """The learner's authority (the env's action bounds, also the mix's clip), its corners."""
    lo, hi = sys_.learner_low, sys_.learner_high
    low, high = jnp.asarray(lo, jnp.float32), jnp.asarray(hi, jnp.float32)
    corners = np.array(list(itertools.product(*zip(lo, hi, strict=True))))
    return low, high, jnp.asarray(corners, jnp.float32)


def _run(sys_, prior, lams, ts, M, s0s, z0, iters, horizon, greedy_starts=None):
    """Both searches' trajectories ``[P, S, T + 1, n]`` (float64) on plants ``ts [P]`` with
    ``lams [P]``, ``M [P, D, n]``, ``s0s [P, S, n]``, ``z0 [P, S, T, m]``, in ONE call of each
    program (a small system's step costs its launches, not its batch). The deterministic
    greedy learner runs from the first ``greedy_starts`` starts only."""
    low, high, corners = _bounds(sys_)
    stack = sys_.params(ts)
    f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    env = from_sim._template(sys_.env)
    asc = _ascent(env, stack, prior, f32(lams), f32(M), f32(sys_.x_eq), f32(s0s), f32(z0),
                  low, high, int(iters))
    gr = _greedy(env, stack, prior, f32(lams), f32(M), f32(sys_.x_eq),
                 f32(s0s[:, :greedy_starts]), corners, low, int(horizon))
    return np.asarray(asc, np.float64), np.asarray(gr, np.float64)


def reach_horizon(cert) -> int:
    """Steps for the reach: five time constants of the slowest cell, within [100, 1000]."""
    rho = max(float(np.abs(np.linalg.eigvals(c.A)).max()) for c in cert.cells)
    return int(min(1000, max(100, math.ceil(5.0 / max(1.0 - rho, 1e-9)))))


def _l1_starts(sys_, lam, ts, horizon):
    """``z = 3 sign`` ``[P, 2 n, T, m]`` of each coordinate's reversed impulse response."""
    A, B, _ = sys_.linearize(ts)
    kappa = lam / (1.0 + lam)
    out = []
    for Ai, Bi in zip(A, B, strict=True):
        Acl, g, v = Ai + kappa * Bi @ sys_.K, np.empty((horizon, sys_.n, sys_.m)), Bi.copy()
        for k in range(horizon):
            g[k], v = v, Acl @ v
        seq = np.sign(g[::-1] + 1e-300).transpose(1, 0, 2)  # [n, T, m]
        out.append(3.0 * np.concatenate([seq, -seq]))
    return np.stack(out)


def reach_many(sys_: SimSystem, prior, lams, bounds=None, *, horizon: int = 300,
               iters: int = REACH_ITERS, seed: int = 0) -> list[dict[str, Any]]:
    """:func:`reach` at every ``lams[k]`` with ``bounds[k]`` (None: default scale), all in
    one call of each search (one compile, one batch); the same result per lam as alone."""
    ts = np.array([0.0, 1.0]) if sys_.segment else np.zeros(1)
    bounds = [None] * len(lams) if bounds is None else list(bounds)
    P, scales, z0s = len(ts), [], []
    for lam, b in zip(lams, bounds, strict=True):
        scales.append(np.ones(sys_.n) if b is None else np.maximum(np.asarray(b), 1e-12))
        l1 = _l1_starts(sys_, float(lam), ts, horizon)  # [P, 2n, T, m]
        rng = np.random.default_rng(seed)
        z0s += [np.concatenate([l1[i], rng.normal(size=(REACH_RANDOM, horizon, sys_.m))])
                for i in range(P)]  # each plant's own l1 starts
    z0 = np.stack(z0s)
    lam_p = np.repeat(np.asarray(lams, np.float64), P)
    M = np.repeat(np.stack([np.diag(1.0 / sc) for sc in scales]), P, axis=0)
    s0s = np.tile(sys_.x_eq, (len(z0), z0.shape[1], 1))
    asc, gr = _run(sys_, prior, lam_p, np.tile(ts, len(lams)), M, s0s, z0, iters, horizon,
                   greedy_starts=1)
    out = []
    for k, scale in enumerate(scales):
        runs = [np.concatenate([asc[k * P + i].reshape(-1, sys_.n),
                                gr[k * P + i].reshape(-1, sys_.n)]) for i in range(P)]
        per = np.stack([np.abs(r - sys_.x_eq).max(axis=0) for r in runs])  # [P, n]
        worst = per.max(axis=0)
        out.append({"reach": worst.tolist(),
                    "reach_per_plant": {f"{t:g}": p.tolist() for t, p in zip(ts, per,
                                                                              strict=True)},
                    "reach_horizon": int(horizon),
                    "reach_fraction": float((worst / scale).max())})
    return out


def reach(sys_: SimSystem, prior, lam: float, bounds=None, *, horizon: int = 300,
          iters: int = REACH_ITERS, seed: int = 0) -> dict[str, Any]:
    """The largest ``|x_i - x*_i|`` a learner reaches from ``x*`` on the true simulator and
    the design model; ``bounds``: the certified ones (the ascent's scale)."""
    return reach_many(sys_, prior, [lam], [bounds], horizon=horizon, iters=iters, seed=seed)[0]


def attack_many(certs, sys_: SimSystem, prior, *, horizon: int = ATTACK_HORIZON,
                iters: int = ATTACK_ITERS, n_starts: int = ATTACK_STARTS,
                n_directions: int = 48, seed: int = 0) -> list[dict[str, Any]]:
    """:func:`attack` on every certificate of ``certs`` (each at its own ``lam``), all in
    one call of each search; the same result per certificate as alone."""
    n = sys_.n
    cells = []  # per attacked cell: its certificate, index, measure, starts, sequences
    for c, cert in enumerate(certs):
        cs_all = cert.cells
        worst = int(np.argmax([(cs.bounds / cert.bounds).max() for cs in cs_all]))
        rng = np.random.default_rng(seed)
        for j in sorted({0, len(cs_all) - 1, worst}):
            cs = cs_all[j]
            D = np.vstack([np.eye(n), sys_.K, rng.normal(size=(n_directions, n))])
            D /= np.linalg.norm(D, axis=1, keepdims=True)
            M = D / cs.support(D)[:, None]
            d0 = np.vstack([np.eye(n), -np.eye(n), sys_.K, -sys_.K,
                            rng.normal(size=(max(n_starts - 2 * n - 2 * sys_.m, 0), n))])
            s0s = sys_.x_eq + cs.boundary_point(d0[:max(n_starts, 2 * n)])
            z0 = rng.normal(size=(len(s0s), horizon, sys_.m))
            cells.append((c, j, M, s0s, z0, [cs.plants[0], cs.nominal, cs.plants[1]]))
    per = 3  # plants per cell: its two ends and its middle
    rep = lambda a: np.repeat(np.stack(a), per, axis=0)  # noqa: E731
    asc, gr = _run(sys_, prior, rep([float(certs[c[0]].lam) for c in cells]),
                   np.concatenate([c[5] for c in cells]), rep([c[2] for c in cells]),
                   rep([c[3] for c in cells]), rep([c[4] for c in cells]), iters, horizon)
    reports = [{"support_ratio_max": 0.0, "gauge_max": 0.0, "gauge_lower_max": 0.0,
                "cells": []} for _ in certs]
    for k, (c, j, M, _, _, _) in enumerate(cells):
        cs, part, r = certs[c].cells[j], slice(k * per, (k + 1) * per), reports[c]
        xs = np.concatenate([asc[part, :, 1:, :].reshape(-1, n),
                             gr[part, :, 1:, :].reshape(-1, n)])
        dx = xs - sys_.x_eq
        ratio = np.abs(dx @ M.T).max(axis=1)
        top = np.argsort(ratio)[::-1][:N_EXACT]
        gauges = [cs.gauge_bounds(dx[i]) for i in top]
        cell = {"cell": j, "plants": list(cs.plants), "support_ratio_max": float(ratio.max()),
                "gauge_max": float(max(h for _, h in gauges)),
                "gauge_lower_max": float(max(lo for lo, _ in gauges))}
        r["cells"].append(cell)
        for key in ("support_ratio_max", "gauge_max", "gauge_lower_max"):
            r[key] = max(r[key], cell[key])
    for r in reports:
        r["broken"] = bool(r["gauge_lower_max"] > 1.0 or r["support_ratio_max"] > 1.0)
        r.update(horizon=int(horizon), iters=int(iters), n_starts=int(n_starts))
    return reports


def attack(cert, sys_: SimSystem, prior, lam: float, *, horizon: int = ATTACK_HORIZON,
           iters: int = ATTACK_ITERS, n_starts: int = ATTACK_STARTS, n_directions: int = 48,
           seed: int = 0) -> dict[str, Any]:
    """Try to drive a state of a certified cell's set out of it (see the module);
    ``lam``: the certificate's."""
    if float(lam) != float(cert.lam):
        raise ValueError(f"attack: lam {lam} is not the certificate's ({cert.lam})")
    return attack_many([cert], sys_, prior, horizon=horizon, iters=iters, n_starts=n_starts,
                       n_directions=n_directions, seed=seed)[0]
