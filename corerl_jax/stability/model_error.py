"""The model-error bound C_D = sup ||d|| of Theorem 2: dense sampling and projected gradient
ascent (JAX, float64) of ``d = f_true(s, a) - A s - B2 a`` over a box of states and actions."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from corerl_jax.priors.linear import as_matrix
from corerl_jax.stability.common import (
    _ASCENT_ETA,
    DEFAULT_ASCENT_STEPS,
    DEFAULT_BOX,
    DEFAULT_SAMPLES,
    DEFAULT_SEED,
    DEFAULT_STARTS,
    TRAJECTORY_STATES,
    _nonneg,
    _spd_sqrt,
)
from envs_jax import cartpole


# =====================================================================================
# Model error C_D: dense sampling and projected gradient ascent (JAX, float64)
# =====================================================================================
@dataclasses.dataclass(frozen=True, eq=False)
class ModelErrorEstimate:
    """``sup ||W_k d(z)||`` over a box ``[lo, hi]`` of ``z = (s, a)`` per weight ``W_k``: the
    estimates ``sampled[k]``, ``ascent[k]``, their max ``bound[k]``, the maximizer
    ``argmax[k]``, the counts and seed."""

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
    """Estimate ``sup_{lo <= z <= hi} ||W fn(z)||`` per weight ``W``: the max of two
    independent lower bounds, the largest of ``n_samples`` uniform points and projected
    gradient ascent of ``||W fn(z)||^2`` from ``n_starts`` starts (best iterate kept).

    Args:
      fn: JAX-traceable, ``[D] -> [k]``.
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
    """``C_D``, ``C_D_P``, ``C_D_lin`` of a ``priors.cartpole.CartpoleHinfDesign``: the sup of
    ``||d||``, ``||P^{1/2} d||``, ``||A_cl' P d||`` over ``|s_i| <= box_i``, ``|a| <= u_max``
    (a superset of C: the prior's saturation is ignored, so the bounds are conservative)."""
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
