"""An adversarial learner against a certified set, on the true NONLINEAR cartpole (JAX).

A certificate (``stability.robust``) claims that from any state of ``E = {s' P s <= c}`` no
learner action sequence within the action bounds leaves ``E`` under the mixed, clipped
action. Two independent searches try to break that claim, and measure how tight it is:

* **gradient ascent** over whole action sequences ``u_rl[0:T] = u_max tanh(z)``: normalized
  gradient steps on ``max_t V(s_t) / c`` (the certificate's own measure) and on
  ``max_t theta_t^2``, through ``envs_jax.cartpole.dynamics`` (float64), vmapped over many
  start states ON the set's boundary (the coordinate extremes and random points) and over
  the plants given (the true cartpole and the prior's crude model by default);
* **greedy bang-bang**: at every step the action in ``{-u_max, +u_max}`` that maximizes
  ``V`` of the next state (no gradients, a different search).

The executed action is the one CORE-RL executes: ``clip((u_rl + lam clip(K s)) / (1 +
lam))``. From the origin the same ascent gives the reachable ``|theta|`` and ``|x|``
(``theta_reachable``), the measure of how much of the set the learner can actually use.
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

__all__ = ["attack", "boundary_states", "mixed_step", "rollout"]

DEFAULT_HORIZON = 150  # steps (3 s) per attack
DEFAULT_ITERS = 60
DEFAULT_STARTS = 24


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
    """``n`` states on ``{s' P s = level}``: the +- extremes of every coordinate first
    (``+- sqrt(level) W e_i / sqrt(W_ii)``, ``W = P^-1``), then uniformly random directions."""
    P = np.asarray(P, np.float64)
    W = np.linalg.inv(P)
    ext = [sg * math.sqrt(level) * W[:, i] / math.sqrt(W[i, i]) for i in range(4)
           for sg in (1.0, -1.0)]
    L = np.linalg.cholesky(W)
    d = np.random.default_rng(seed).normal(size=(max(n - len(ext), 0), 4))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rand = math.sqrt(level) * d @ L.T
    return np.vstack([np.asarray(ext), rand])[:n]


@functools.partial(jax.jit, static_argnames=("horizon", "iters"))
def _attack_jax(stack, K, u_max, lam, P, level, s0s, z0, z_origin, *, horizon, iters):
    """All searches, vmapped over the stacked plants ``stack`` (one compile per shape)."""

    def measures(p, s0, z):
        traj = rollout(p, K, u_max, lam, s0, u_max * jnp.tanh(z))
        v = jnp.einsum("ti,ij,tj->t", traj, P, traj) / level
        return traj, v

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
            s1 = nxt[jnp.argmax(jnp.einsum("ci,ij,cj->c", nxt, P, nxt))]
            return s1, s1

        _, traj = jax.lax.scan(step, s0, None, length=horizon)
        traj = jnp.concatenate([s0[None], traj])
        return traj, jnp.einsum("ti,ij,tj->t", traj, P, traj) / level

    def per_plant(p):
        out = {f"ascent{w}": jax.vmap(lambda s0, z, w=w: ascend(p, s0, z, w))(s0s, z0)
               for w in (0, 1)}
        out["greedy"] = jax.vmap(lambda s0: greedy(p, s0))(s0s)
        origin = jnp.zeros((z_origin.shape[0], 4), s0s.dtype)
        out["reach"] = jnp.concatenate(
            [jax.vmap(lambda s0, z, w=w: ascend(p, s0, z, w))(origin, z_origin)[0]
             for w in (1, 2)])
        return out

    return jax.vmap(per_plant)(stack)


def attack(P, level: float, K, u_max: float, lam: float,
           plants: Sequence[cartpole.Params] | None = None, *, n_starts: int = DEFAULT_STARTS,
           horizon: int = DEFAULT_HORIZON, iters: int = DEFAULT_ITERS, seed: int = 0
           ) -> dict[str, Any]:
    """Try to drive a state of ``{s' P s <= level}`` out of it (float64, jitted once).

    ``plants``: ``cartpole.Params`` to attack on (default: the true cartpole and the prior's
    crude model). Returns ``level_ratio_max`` (max ``V(s_t)/level`` over all searches; > 1
    means the certificate is broken), ``theta_max``, ``x_max`` (largest ``|theta|``,
    ``|x|`` reached from the boundary, including the start), ``theta_reachable``,
    ``x_reachable`` (from the origin), per-search ratios and the worst start state.
    """
    from corerl_jax.priors import cartpole as cartpole_priors

    if plants is None:
        plants = (cartpole.Params(), cartpole_priors.cartpole_crude_params())
    s0s = boundary_states(P, level, n_starts, seed)
    rng = np.random.default_rng(seed)
    z0 = rng.normal(size=(len(s0s), int(horizon)))
    z_origin = rng.normal(size=(2, 2 * int(horizon)))  # longer: the set fills up slowly
    with jax.enable_x64(True):
        stack = jax.tree.map(lambda *v: jnp.asarray(v, jnp.float64), *plants)
        f64 = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731
        out = _attack_jax(stack, f64(np.ravel(np.asarray(K, np.float64))), f64(u_max),
                          f64(lam), f64(P), f64(level), f64(s0s), f64(z0), f64(z_origin),
                          horizon=int(horizon), iters=int(iters))
        out = jax.tree.map(np.asarray, out)
    ratios = {k: float(out[k][1].max()) for k in ("ascent0", "ascent1", "greedy")}
    trajs = np.concatenate([out[k][0].reshape(-1, 4) for k in ("ascent0", "ascent1", "greedy")])
    v_all = out["ascent0"][1]  # [plants, starts, T + 1]
    worst = np.unravel_index(np.argmax(v_all), v_all.shape)
    reach = out["reach"].reshape(-1, 4)
    return {"level_ratio_max": max(ratios.values()), "ratios": ratios,
            "theta_max": float(np.abs(trajs[:, THETA_INDEX]).max()),
            "x_max": float(np.abs(trajs[:, X_INDEX]).max()),
            "theta_reachable": float(np.abs(reach[:, THETA_INDEX]).max()),
            "x_reachable": float(np.abs(reach[:, X_INDEX]).max()),
            "worst_start": s0s[worst[1]].tolist(), "n_starts": int(n_starts),
            "horizon": int(horizon), "iters": int(iters), "n_plants": len(plants)}
