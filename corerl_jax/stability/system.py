"""Any env and linear prior as a plant family for the robust certificate (``stability.cells``).

The family runs from the TRUE simulator (``t = 0``) to the prior's design model (``t =
1``): masses x ``1 + t mass_error``, lengths x ``1 + t length_error``
(``priors.from_sim.crude_env``). All the certificate knows of the dynamics comes from the
simulator: the equilibrium ``x*`` (the state observed as the prior's ``obs0``, a fixed
point of the design model under ``u0``); ``A(t), B(t)`` by ``jax.jacfwd`` of the step; the
learner's authority, the env's action bounds; and the remainders of the step and of the
observation, bounded by their largest values on sampled states, vertices and plants. That
a sampled maximum is the maximum is an ASSUMPTION, as for the cartpole (docs/stability.md);
the certificate re-checks it on a denser, independent sample.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np

from corerl_jax.priors import from_sim
from corerl_jax.priors.feedback import LinearFeedback

__all__ = ["EQUILIBRIUM_TOL", "MAX_STATE_SIZE", "NoEquilibriumError", "SimSystem",
           "StateTooLargeError", "sim_system", "unit_samples"]

EQUILIBRIUM_TOL = 1e-4  # |f(x*, u0) - x*| on the design model (float32 simulators)
MAX_STATE_SIZE = 12  # physical states beyond this exceed the method's time budget
LINEARIZE_BATCH = 8  # plants per compiled Jacobian (the default cells')
_HI = jax.lax.Precision.HIGHEST  # the prior's K @ obs as the claim states it, in full f32


class NoEquilibriumError(ValueError):
    """The prior's (obs0, u0) is not an equilibrium of the system."""


class StateTooLargeError(ValueError):
    """The physical state is larger than the method's time budget allows."""


@dataclasses.dataclass(frozen=True, eq=False)
class SimSystem:
    """An env, its prior's :class:`LinearFeedback` and the plant family: the equilibrium
    ``x_eq [n]``, ``u_eq [m]``; ``C [o, n]`` = d observe / dx there; ``K [m, n] = K_obs C``;
    the design model's ``mass_error``, ``length_error``; ``residual = |f(x*, u0) - x*|``;
    ``learner_low/high [m]``, the env's action bounds (the prior saturates at its own)."""

    env: object
    feedback: LinearFeedback
    x_eq: np.ndarray
    u_eq: np.ndarray
    C: np.ndarray
    K: np.ndarray
    mass_error: float
    length_error: float
    names: tuple[str, ...]
    residual: float
    learner_low: np.ndarray
    learner_high: np.ndarray

    @property
    def n(self) -> int:
        """The physical state's size."""
        return self.x_eq.size

    @property
    def m(self) -> int:
        """The action's size."""
        return self.u_eq.size

    @property
    def segment(self) -> bool:
        """Whether the family is a segment (False: the true simulator alone)."""
        return bool(self.mass_error or self.length_error)

    def params(self, ts) -> object:
        """The physical parameters of plants ``ts`` (any shape), stacked on ``ts``'s axes."""
        ts = np.asarray(ts, np.float64)
        flat = [from_sim.crude_env(self.env, float(t) * self.mass_error,
                                   float(t) * self.length_error).params for t in ts.ravel()]
        stack = jax.tree.map(lambda *v: jnp.stack([jnp.asarray(a) for a in v]), *flat)
        return jax.tree.map(lambda a: a.reshape(ts.shape + a.shape[1:]), stack)

    def linearize(self, ts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``A [P, n, n]``, ``B [P, n, m]`` and the offset ``f_t(x*, u0) - x* [P, n]`` of
        plants ``ts [P]`` (float64 copies of the float32 Jacobians)."""
        ts = np.asarray(ts, np.float64).ravel()
        # padded to a multiple of LINEARIZE_BATCH plants: one compiled Jacobian for the
        # equilibrium check (1 plant), the reach (2) and the cells (8)
        padded = np.concatenate([ts, np.full(-len(ts) % LINEARIZE_BATCH, ts[-1])])
        out = _jacobians(_template(self.env), self.params(padded), _f32(self.x_eq),
                         _f32(self.u_eq))
        return tuple(np.asarray(v, np.float64)[: len(ts)] for v in out)

    def remainder_max(self, params, A, B, dX, dU) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The remainder about each cell's ``A [C, n, n]``, ``B [C, n, m]`` over plants
        ``params [C, P]`` and samples ``dX [C, S, n]``, ``dU [C, S, m]``, split ``r = B c +
        r_perp`` (``c = pinv(B) r`` enters like the action): the largest ``|c|`` ``[C, m]``,
        ``|r_perp|`` ``[C, n]``, and whether all were finite ``[C]``."""
        Bp = np.linalg.pinv(B)
        c, e, fin = _remainder(_template(self.env), params, _f32(self.x_eq), _f32(self.u_eq),
                               _f32(A), _f32(B), _f32(Bp), _f32(dX), _f32(dU))
        return np.asarray(c, np.float64), np.asarray(e, np.float64), np.asarray(fin)

    def obs_remainder_max(self, dX) -> np.ndarray:
        """Per cell the largest ``|K_obs (observe(x* + dx) - obs0) - K dx|`` ``[C, m]``."""
        fb = self.feedback
        r = _obs_remainder(_template(self.env), _f32(self.x_eq), _f32(fb.obs0), _f32(fb.K),
                           _f32(self.K), _f32(dX))
        return np.asarray(r, np.float64)


def _f32(x) -> jax.Array:
    return jnp.asarray(x, jnp.float32)


def _template(env):
    return from_sim._template(env)


@functools.partial(jax.jit, static_argnums=0)
def _jacobians(env, params, x, u):
    n = x.shape[0]

    def one(p):
        e = from_sim.with_params(env, p)
        J = jax.jacfwd(lambda z: e.next_state(z[:n], z[n:]))(jnp.concatenate([x, u]))
        return J[:, :n], J[:, n:], e.next_state(x, u) - x

    return jax.vmap(one)(params)


@functools.partial(jax.jit, static_argnums=0)
def _remainder(env, params, x, u, A, B, Bp, dX, dU):
    def cell(pc, A, B, Bp, dX, dU):
        def plant(p):
            e = from_sim.with_params(env, p)
            nxt = jax.vmap(lambda dx, du: e.next_state(x + dx, u + du))(dX, dU)
            r = (nxt - x[None]) - jnp.dot(dX, A.T, precision=_HI) - jnp.dot(dU, B.T, precision=_HI)
            c = jnp.dot(r, Bp.T, precision=_HI)
            perp = r - jnp.dot(c, B.T, precision=_HI)
            return (jnp.max(jnp.abs(c), axis=0), jnp.max(jnp.abs(perp), axis=0),
                    jnp.all(jnp.isfinite(r)))

        c, e, fin = jax.vmap(plant)(pc)
        return jnp.max(c, axis=0), jnp.max(e, axis=0), jnp.all(fin)

    return jax.vmap(cell)(params, A, B, Bp, dX, dU)


@functools.partial(jax.jit, static_argnums=0)
def _obs_remainder(env, x, obs0, K_obs, K, dX):
    def one(dx):
        y = jnp.dot(K_obs, env.observe(x + dx) - obs0, precision=_HI)
        return jnp.abs(y - jnp.dot(K, dx, precision=_HI))

    return jnp.max(jax.vmap(jax.vmap(one))(dX), axis=1)


def unit_samples(n: int, count: int, seed: int) -> np.ndarray:
    """``count`` uniform points of ``[-1, 1]^n`` after every vertex (when ``2^n <= 4096``)."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1.0, 1.0, (count, n))
    if n <= 12:
        verts = np.array(list(itertools.product((-1.0, 1.0), repeat=n)))
        pts = np.vstack([verts, pts])
    return pts


def _state_of_obs(env, obs0: np.ndarray, iters: int = 30) -> np.ndarray:
    """The physical state whose observation is ``obs0`` (Gauss-Newton, min-norm steps)."""
    x = from_sim.equilibrium_guess(env)[0]
    obs = jax.jit(env.observe)
    jac = jax.jit(jax.jacfwd(env.observe))
    for _ in range(iters):
        r = np.asarray(obs(_f32(x)), np.float64) - obs0
        if np.linalg.norm(r) <= 1e-7 * (1 + np.linalg.norm(obs0)):
            break
        x = x - np.linalg.lstsq(np.asarray(jac(_f32(x)), np.float64), r, rcond=1e-6)[0]
    return x


def sim_system(env, feedback: LinearFeedback, *, mass_error: float = 0.0,
               length_error: float = 0.0) -> SimSystem:
    """The :class:`SimSystem` of ``env`` under ``feedback``; one-line refusals
    (:class:`StateTooLargeError`, :class:`NoEquilibriumError`, ``ValueError`` for sizes)."""
    n, m, o = env.physical_state_size, env.act_size, env.obs_size
    if n > MAX_STATE_SIZE:
        raise StateTooLargeError(f"{env.name}: a physical state of {n} > {MAX_STATE_SIZE}"
                                 " coordinates is too large for the robust method's time"
                                 " budget (its sampled bounds grow with 2^n vertices)")
    if feedback.K.shape != (m, o):
        raise ValueError(f"prior: K has shape {feedback.K.shape}, expected ({m}, {o}) for"
                         f" {env.name}'s {m} actions and {o} observations")
    learner_low = np.asarray(env.action_low, np.float64).reshape(-1)
    learner_high = np.asarray(env.action_high, np.float64).reshape(-1)
    if learner_low.shape != (m,) or learner_high.shape != (m,) or not np.all(
            np.isfinite(learner_low) & np.isfinite(learner_high) & (learner_low < learner_high)):
        raise ValueError(f"{env.name}: action_low/action_high must be {m} finite numbers each,"
                         f" low < high, got {learner_low} and {learner_high}: the learner's"
                         " authority is bounded by them")
    if not np.all((learner_low <= feedback.u0) & (feedback.u0 <= learner_high)):
        raise NoEquilibriumError(f"{env.name}: the prior's u0 = {feedback.u0} lies outside the"
                                 f" env's action bounds [{learner_low}, {learner_high}]: the"
                                 " equilibrium's action cannot be executed")
    x_eq = _state_of_obs(env, feedback.obs0)
    x_eq = np.where(np.abs(x_eq) < 1e-6, 0.0, x_eq)  # exact zeros where the guess had them
    obs_at = np.asarray(jax.jit(env.observe)(_f32(x_eq)), np.float64)
    names = tuple(getattr(env, "state_names", None) or [f"x{i}" for i in range(n)])
    sys_ = SimSystem(env=env, feedback=feedback, x_eq=x_eq, u_eq=feedback.u0.copy(),
                     C=np.zeros((o, n)), K=np.zeros((m, n)), mass_error=float(mass_error),
                     length_error=float(length_error), names=names, residual=0.0,
                     learner_low=learner_low, learner_high=learner_high)
    _, _, off = sys_.linearize([1.0])
    res = float(np.abs(off).max())
    if not np.allclose(obs_at, feedback.obs0, atol=1e-5) or not res <= EQUILIBRIUM_TOL:
        raise NoEquilibriumError(
            f"{env.name}: the prior's (obs0, u0) is no equilibrium of its design model"
            f" (|f(x*, u0) - x*| = {res:.2e} > {EQUILIBRIUM_TOL:.0e}, or no state observes"
            " obs0): the certificate is about a set around an equilibrium")
    C = np.asarray(jax.jit(jax.jacfwd(env.observe))(_f32(x_eq)), np.float64)
    return dataclasses.replace(sys_, C=C, K=feedback.K @ C, residual=res)
