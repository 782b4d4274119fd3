"""LQR / H-infinity priors synthesized from any registered env's own simulator.

:func:`synthesize` follows the paper (sec. 6.1): a crude model, its equilibrium, its
``jax.jacfwd`` linearization, the gain mapped to the observation (:class:`AffinePrior`),
and a check on the TRUE simulator, whose failure is a config error unless
``require_stable: false``.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import sys

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from corerl_jax.priors import cartpole, linear

DEFAULT_MODEL_ERROR = cartpole.DEFAULT_MODEL_ERROR  # the cartpole's: masses, lengths x 1.6
ROOT_ITERS = 20
ROOT_TOL = 1e-5  # ||f(x*, u*) - x*|| at an equilibrium (float32 simulators)
CHECK_STATES = 64  # initial states of the task's distribution in the check
CONVERGENCE_RATIO = 0.5  # |x_H - x*| <= 0.5 |x_E - x*| (or below CONVERGED_NORM)
CONVERGED_NORM = 1e-3
# Option names of lqr_from_sim / hinf_from_sim (prior.options in a config).
OPTIONS = ("model_error", "mass_error", "length_error", "state_weight", "control_weight",
           "equilibrium", "gamma_margin", "check_states", "horizon", "require_stable",
           "seed")


# =====================================================================================
# The prior pytree
# =====================================================================================
@struct.dataclass
class AffinePrior:
    """``u = clip(u0 + K (obs - obs0), low, high)``; float32 ``K [A, O]``, ``obs0 [O]``, ``u0``."""

    K: jax.Array
    obs0: jax.Array
    u0: jax.Array
    low: jax.Array
    high: jax.Array

    def __call__(self, obs: jax.Array) -> jax.Array:
        du = jnp.matmul(self.K, obs - self.obs0, precision=jax.lax.Precision.HIGHEST)  # no TF32
        return jnp.clip(self.u0 + du, self.low, self.high)

    def linear_feedback(self):
        """This law as a ``LinearFeedback``."""
        from corerl_jax.priors.feedback import LinearFeedback

        return LinearFeedback(*(np.asarray(v, np.float64) for v in
                                (self.K, self.obs0, self.u0, self.low, self.high)))


# =====================================================================================
# Crude model, equilibrium, linearization
# =====================================================================================
def _scaled_fields(params, mass: float, length: float):
    if not dataclasses.is_dataclass(params):
        raise ValueError("sim prior: the env's params are not a dataclass with mass/length"
                         " fields; give the env a crude_params(mass_error, length_error) method"
                         " or use model_error: 0")
    changes = {}
    for f in dataclasses.fields(params):
        scale = mass if "mass" in f.name else length if "length" in f.name else None
        if scale is not None:
            changes[f.name] = getattr(params, f.name) * scale
    if not changes and (mass != 1.0 or length != 1.0):
        raise ValueError(f"sim prior: {type(params).__name__} has no field named *mass* or"
                         " *length* to perturb; give the env a crude_params(mass_error,"
                         " length_error) method or use model_error: 0")
    return dataclasses.replace(params, **changes)


def crude_env(env, mass_error: float, length_error: float):
    """The env on a crude model: masses x ``1 + mass_error``, lengths x ``1 + length_error``.

    The env's own ``crude_params`` if it has one, else brax systems by
    ``brax_adapter.scale_physics`` and dataclass params by field name.
    """
    for name, v in (("mass_error", mass_error), ("length_error", length_error)):
        if not (isinstance(v, int | float) and math.isfinite(v) and v > -1):
            raise ValueError(f"prior.options.{name}: expected a number > -1, got {v!r}")
    if hasattr(env, "crude_params"):
        params = env.crude_params(mass_error, length_error)
    else:
        from envs_jax import brax_adapter

        if isinstance(env, brax_adapter.BraxEnv):
            params = brax_adapter.scale_physics(env.params, mass_error, length_error)
        else:
            params = _scaled_fields(env.params, 1.0 + mass_error, 1.0 + length_error)
    crude = with_params(env, params)
    crude._sim_prior_template = _template(env)  # share the compiled programs with env
    return crude


def with_params(env, params):
    """``env`` simulating ``params``: a shallow copy; ``params`` may be tracers."""
    out = copy.copy(env)
    out.params = params
    return out


def _template(env):
    """The object that keys the compiled programs: the TRUE env a crude copy came from."""
    return getattr(env, "_sim_prior_template", env)


@functools.partial(jax.jit, static_argnums=(0, 3))
def _initial_states(env, params, key, n):
    return jax.vmap(with_params(env, params).sample_initial_state)(jax.random.split(key, n))


def equilibrium_guess(env, n: int = 64, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``n`` initial states of the task and the middle of the action range."""
    x0s = _initial_states(_template(env), env.params, jax.random.PRNGKey(seed), n)
    u = 0.5 * (np.asarray(env.action_low) + np.asarray(env.action_high))
    return np.asarray(x0s.mean(axis=0), np.float64), np.asarray(u, np.float64)


@functools.partial(jax.jit, static_argnums=0)
def _linear_model(env, params, x, u):
    """``(f(x, u) - x, df/dx, df/du, d observe/dx, observe(x))`` by ONE ``jacfwd`` program."""
    e = with_params(env, params)
    n = x.shape[0]
    f = lambda z: e.next_state(z[:n], z[n:])  # noqa: E731
    z = jnp.concatenate([x, u])
    J = jax.jacfwd(f)(z)
    return f(z) - x, J[:, :n], J[:, n:], jax.jacfwd(e.observe)(x), e.observe(x)


def find_equilibrium(env, x_guess, u, iters: int = ROOT_ITERS, tol: float = ROOT_TOL
                     ) -> tuple[np.ndarray, float]:
    """``(x* [n], residual)`` with ``f(x*, u) = x*`` near ``x_guess``; ``ValueError`` above ``tol``.

    Min-norm Gauss-Newton steps leave directions the dynamics do not pin where the guess has them.
    """
    u = jnp.asarray(u, jnp.float32)
    x = np.asarray(x_guess, np.float64)
    for i in range(iters + 1):
        r, A, _, _, _ = (np.asarray(a, np.float64) for a in _linear_model(
            _template(env), env.params, jnp.asarray(x, jnp.float32), u))
        _require_finite(env, r, A, x, u)
        J = A - np.eye(x.shape[0])
        if np.linalg.norm(r) <= tol or i == iters:
            break
        x = x - np.linalg.lstsq(J, r, rcond=1e-6)[0]
    res = float(np.linalg.norm(r))
    if not res <= tol:
        raise ValueError(f"prior.options.equilibrium: no equilibrium found near {x_guess} "
                         f"(residual {res:.2e} > {tol:.0e} after {iters} Gauss-Newton steps);"
                         " give equilibrium: {state: [...], action: [...]}")
    return x, res


def _require_finite(env, r, A, x, u) -> None:
    """``ValueError`` when the env's step or its derivative is not finite at ``(x, u)``."""
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(A))):
        raise ValueError(f"prior: the env {env.name!r} gives a non-finite step (NaN or inf in"
                         f" next_state or its derivative) at the finite state"
                         f" {np.round(np.asarray(x), 4).tolist()} and action"
                         f" {np.round(np.asarray(u), 4).tolist()}: fix the env's next_state"
                         " (prior.options cannot help)")


def linearize(env, x_eq, u_eq) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``A [n, n]``, ``B [n, m]``, ``C [o, n]`` and ``obs* [o]`` at ``(x*, u*)``, float64."""
    out = _linear_model(_template(env), env.params, jnp.asarray(x_eq, jnp.float32),
                        jnp.asarray(u_eq, jnp.float32))
    return tuple(np.asarray(a, np.float64) for a in out[1:])


# =====================================================================================
# Synthesis and the check on the true simulator
# =====================================================================================
@dataclasses.dataclass(frozen=True)
class StabilizationReport:
    """Outcome of :func:`check_stabilizes` on the true simulator (Python scalars).

    ``ok``: ``A + B K`` is Schur stable and every rollout stays finite, never terminates and
    is still converging after the episode (no saturated limit cycle).
    """

    ok: bool
    closed_loop_radius: float  # of A_true + B_true K (the crude model's: in the design)
    n_states: int
    n_terminated: int
    n_converged: int
    max_initial_deviation: float  # max_i |x_0,i - x*|
    max_final_deviation: float  # max_i |x_H,i - x*|
    horizon: int
    mean_return: float  # the prior's mean return over one episode (episode_steps)

    def summary(self) -> str:
        """One line: stabilizes or not, and the numbers behind it."""
        verdict = "stabilizes" if self.ok else "does NOT stabilize"
        return (f"{verdict} the true simulator: {self.n_converged}/{self.n_states} initial"
                f" states converge, {self.n_terminated} terminate, |x_H - x*| <="
                f" {self.max_final_deviation:.2e} after {self.horizon} steps (from <="
                f" {self.max_initial_deviation:.2e}); true closed-loop radius"
                f" {self.closed_loop_radius:.4f}; prior return {self.mean_return:.1f}")


@dataclasses.dataclass(frozen=True)
class SimPriorDesign:
    """What :func:`synthesize` built (NumPy float64 unless said otherwise).

    The crude (``A, B``) and true (``A_true, B_true``) linearizations, ``K [m, n]``, the
    float32 ``prior``; for ``hinf`` also ``B1, C1, D12, P, gamma``; the true-system ``report``.
    """

    kind: str
    x_eq: np.ndarray
    u_eq: np.ndarray
    A: np.ndarray
    B: np.ndarray
    A_true: np.ndarray
    B_true: np.ndarray
    C: np.ndarray
    obs_eq: np.ndarray
    K: np.ndarray
    prior: AffinePrior
    report: StabilizationReport
    crude_radius: float  # of A + B K
    open_loop_radius: float  # of A_true (> 1: the task is open-loop unstable)
    B1: np.ndarray | None = None
    C1: np.ndarray | None = None
    D12: np.ndarray | None = None
    P: np.ndarray | None = None
    gamma: float | None = None


@functools.partial(jax.jit, static_argnums=(0, 4))
def _rollouts(env, params, prior, x0s, horizon):
    env = with_params(env, params)
    low, high = jnp.asarray(env.action_low), jnp.asarray(env.action_high)

    def one(x0):
        def step(carry, t):
            es, dead, ret = carry
            es_next = env.step(es, jnp.clip(prior(es.obs), low, high))
            terminated = es_next.done * (1.0 - es_next.info["truncation"])
            ret = ret + jnp.where((dead == 0) & (t < env.episode_steps), es_next.reward, 0.0)
            dead = jnp.maximum(dead, terminated)
            # keep running past the time limit: only the state matters after it
            es_next = es_next.replace(info={**es_next.info, "episode_step": jnp.int32(0)})
            return (es_next, dead, ret), es_next.pipeline_state

        init = (env.reset_to(x0), jnp.zeros((), jnp.float32), jnp.zeros((), jnp.float32))
        (_, dead, ret), xs = jax.lax.scan(step, init, jnp.arange(horizon))
        return xs[env.episode_steps - 1], xs[-1], dead, ret

    return jax.vmap(one)(x0s)


def check_stabilizes(env, design_prior, x_eq, K, *, n_states: int = CHECK_STATES,
                     horizon: int | None = None, seed: int = 0) -> StabilizationReport:
    """The prior alone on the TRUE env from ``n_states`` initial states (horizon: 5 episodes)."""
    horizon = max(5 * env.episode_steps, 500) if horizon is None else int(horizon)
    x_eq = np.asarray(x_eq, np.float64)
    A_t, B_t, _, _ = linearize(env, x_eq, design_prior.u0)
    radius = linear.spectral_radius(A_t + B_t @ K)
    x0s = _initial_states(_template(env), env.params, jax.random.PRNGKey(seed), n_states)
    if horizon < env.episode_steps:
        raise ValueError(f"prior.options.horizon: expected >= the episode ({env.episode_steps}"
                         f" steps), got {horizon}")
    x_end, xs, dead, ret = (np.asarray(a, np.float64) for a in _rollouts(
        _template(env), env.params, design_prior, x0s, horizon))
    d0 = np.linalg.norm(np.asarray(x0s, np.float64) - x_eq, axis=-1)
    d_end = np.linalg.norm(x_end - x_eq, axis=-1)
    dH = np.linalg.norm(xs - x_eq, axis=-1)
    finite = np.isfinite(xs).all(axis=-1) & np.isfinite(x_end).all(axis=-1)
    # still converging after the episode (no saturated limit cycle), as the cartpole's check
    converging = (dH <= CONVERGENCE_RATIO * d_end) | (dH <= CONVERGED_NORM)
    converged = finite & (dead == 0) & converging
    return StabilizationReport(
        ok=bool(radius < 1.0 and converged.all()), closed_loop_radius=radius,
        n_states=n_states, n_terminated=int((dead > 0).sum()), n_converged=int(converged.sum()),
        max_initial_deviation=float(d0.max()),
        max_final_deviation=float(np.nanmax(np.where(finite, dH, np.inf))), horizon=horizon,
        mean_return=float(ret.mean()))


def _weights(state_weight, control_weight, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    q = np.ones(n) if state_weight is None else np.asarray(state_weight, np.float64)
    if q.ndim == 0:
        q = np.full(n, float(q))
    if q.shape != (n,) or not np.all(np.isfinite(q)) or np.any(q < 0):
        raise ValueError(f"prior.options.state_weight: expected {n} numbers >= 0 (one per"
                         f" state) or one number, got {state_weight!r}")
    r = float(control_weight)
    if not math.isfinite(r) or r <= 0:
        raise ValueError(f"prior.options.control_weight: expected a number > 0, got"
                         f" {control_weight!r}")
    return np.diag(q), r * np.eye(m)


def synthesize(env, kind: str = "lqr", *, model_error: float = DEFAULT_MODEL_ERROR,
               mass_error: float | None = None, length_error: float | None = None,
               state_weight=None, control_weight: float = 1.0, equilibrium: dict | None = None,
               gamma_margin: float = linear.DEFAULT_GAMMA_MARGIN,
               check_states: int = CHECK_STATES, horizon: int | None = None,
               seed: int = 0) -> SimPriorDesign:
    """An LQR (``"lqr"``) or H-infinity (``"hinf"``) prior of the TRUE ``env`` from its simulator.

    The design sees only the crude model (:func:`crude_env`); ``Q = diag(state_weight)``,
    ``R = control_weight I``; ``equilibrium`` ``{"state": [n], "action": [m]}`` may leave
    either out (found, or the action range's middle); ``hinf``'s disturbance enters like the
    input. Raises ``ValueError`` when the synthesis fails, or with the env's
    ``no_linear_prior`` reason (gymnax's MountainCarContinuous-v0) in one line.
    """
    if kind not in ("lqr", "hinf"):
        raise ValueError(f"sim prior: kind must be 'lqr' or 'hinf', got {kind!r}")
    why = getattr(env, "no_linear_prior", "")  # an env may say why no linear law applies
    if why:
        raise ValueError(f"prior {kind}_from_sim: {why}")
    me = float(model_error)
    crude = crude_env(env, me if mass_error is None else float(mass_error),
                      me if length_error is None else float(length_error))
    eq = dict(equilibrium or {})
    unknown = sorted(set(eq) - {"state", "action"})
    if unknown:
        raise ValueError(f"prior.options.equilibrium: unknown key(s) {unknown}; expected"
                         " state and/or action")
    x_guess, u_eq = equilibrium_guess(crude, seed=seed)
    if "action" in eq:
        u_eq = _vector(eq["action"], env.act_size, "prior.options.equilibrium.action")
    if "state" in eq:
        x_eq = _vector(eq["state"], env.physical_state_size, "prior.options.equilibrium.state")
    else:
        x_eq, _ = find_equilibrium(crude, x_guess, u_eq)
    A, B, C, obs_eq = linearize(crude, x_eq, u_eq)
    _require_finite(crude, np.concatenate([A.ravel(), B.ravel()]), C, x_eq, u_eq)
    n, m = B.shape
    Q, R = _weights(state_weight, control_weight, n, m)
    extra = {}
    if kind == "lqr":
        K = linear.lqr_gain(A, B, Q, R)
    else:
        C1 = np.vstack([np.sqrt(Q), np.zeros((m, n))])
        D12 = np.vstack([np.zeros((n, m)), np.sqrt(R)])
        res = linear.hinf_state_feedback(A, B, B, C1, D12, gamma_margin=gamma_margin)
        K = res.K
        extra = {"B1": B.copy(), "C1": C1, "D12": D12, "P": res.P, "gamma": res.gamma}
    if np.linalg.matrix_rank(C, tol=1e-6) < n:
        raise ValueError(f"sim prior: the observation does not determine the state near the"
                         f" equilibrium (d obs/dx [{C.shape[0]}, {n}] has rank"
                         f" {np.linalg.matrix_rank(C, tol=1e-6)} < {n})")
    K_obs = K @ np.linalg.pinv(C)
    prior = AffinePrior(K=jnp.asarray(K_obs, jnp.float32), obs0=jnp.asarray(obs_eq, jnp.float32),
                        u0=jnp.asarray(u_eq, jnp.float32),
                        low=jnp.asarray(env.action_low, jnp.float32),
                        high=jnp.asarray(env.action_high, jnp.float32))
    A_t, B_t, _, _ = linearize(env, x_eq, u_eq)
    report = check_stabilizes(env, prior, x_eq, K, n_states=check_states, horizon=horizon,
                              seed=seed)
    return SimPriorDesign(kind=kind, x_eq=np.asarray(x_eq), u_eq=np.asarray(u_eq), A=A, B=B,
                          A_true=A_t, B_true=B_t, C=C, obs_eq=obs_eq, K=K, prior=prior,
                          report=report, crude_radius=linear.spectral_radius(A + B @ K),
                          open_loop_radius=linear.spectral_radius(A_t), **extra)


def _vector(value, size: int, field: str) -> np.ndarray:
    try:
        v = np.asarray(value, np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{field}: expected {size} numbers, got {value!r}") from None
    if v.shape != (size,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{field}: expected {size} finite numbers, got {value!r}")
    return v


# =====================================================================================
# Config factories: prior.kind lqr_from_sim | hinf_from_sim
# =====================================================================================
def checked_options(options: dict, allowed, kind: str) -> tuple[dict, bool]:
    """``(options without require_stable, require_stable)``; unknown options raise."""
    options = dict(options)
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"prior.options: unknown option(s) {unknown} for {kind};"
                         f" expected some of {list(allowed)}")
    require = options.pop("require_stable", True)
    if not isinstance(require, bool):
        raise ValueError(f"prior.options.require_stable: expected true or false, got"
                         f" {require!r}")
    return options, require


def _from_options(env, kind: str, options: dict) -> AffinePrior:
    options, require = checked_options(options, OPTIONS, f"{kind}_from_sim")
    d = synthesize(env, kind, **options)
    line = (f"prior: {kind}_from_sim on {env.name} (open-loop radius"
            f" {d.open_loop_radius:.3f}, crude-model closed loop {d.crude_radius:.3f})"
            f" {d.report.summary()}")
    if require and not d.report.ok:
        if not np.isfinite(d.report.mean_return):  # the check's episodes went non-finite
            raise ValueError(f"{line}; the prior's episodes on the true simulator are"
                             " non-finite (NaN or inf): check the env's next_state and reward"
                             " away from the equilibrium (prior.options cannot help)")
        raise ValueError(f"{line}; change prior.options (model_error, state_weight,"
                         " control_weight) or set require_stable: false")
    print(line, file=sys.stderr)
    return d.prior


def zero_prior(env, options: dict) -> AffinePrior:
    """Factory of ``prior.kind: zero``: the middle of the action range whatever the
    observation (``K = 0``); no options. A neutral prior where no law is known (at
    ``lam = 0`` the prior is not used at all)."""
    if options:
        raise ValueError(f"prior.options: the zero prior takes no options, got"
                         f" {sorted(options)}")
    low = jnp.asarray(env.action_low, jnp.float32)
    high = jnp.asarray(env.action_high, jnp.float32)
    return AffinePrior(K=jnp.zeros((env.act_size, env.obs_size), jnp.float32),
                       obs0=jnp.zeros((env.obs_size,), jnp.float32), u0=0.5 * (low + high),
                       low=low, high=high)


def lqr_from_sim(env, options: dict) -> AffinePrior:
    """Factory of ``prior.kind: lqr_from_sim``."""
    return _from_options(env, "lqr", options)


def hinf_from_sim(env, options: dict) -> AffinePrior:
    """Factory of ``prior.kind: hinf_from_sim``."""
    return _from_options(env, "hinf", options)
