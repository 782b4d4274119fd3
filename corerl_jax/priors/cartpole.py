"""The paper's cartpole priors (section 6.1): LQR and H-infinity on a crude model.

Gains come from :mod:`corerl_jax.priors.linear` on the linearized cartpole with wrong
masses and pole length; :func:`check_stabilizes` runs the prior on the true cartpole.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from corerl_jax.priors.linear import (
    DEFAULT_GAMMA_MARGIN,
    DEFAULT_GAMMA_TOL,
    HinfResult,
    LinearPrior,
    as_matrix,
    checked_number,
    hinf_state_feedback,
    lqr_gain,
    make_linear_prior,
    prior_action,
    spectral_radius,
)
from envs_jax import cartpole

# --- defaults (see docs/priors.md for the measurements behind them) ---------------------
# Signed relative error of the crude model: its cart mass, pole mass and pole
# half-length are (1 + DEFAULT_MODEL_ERROR) times the true ones (the paper's "about 60%
# error in the mass and length values"). Both priors stabilize the true cartpole here.
DEFAULT_MODEL_ERROR = 0.6
DEFAULT_STATE_WEIGHT = (1.0, 1.0, 1.0, 1.0)  # C1'C1 = diag(.), as dare(A, B, I, I)
DEFAULT_CONTROL_WEIGHT = 1.0  # D12'D12
# Disturbance input B1 of the H-infinity design: "input" is B1 = B2 of the crude model
# (a force disturbance, which is how a mass error acts); "matlab" is the authors' MATLAB
# script's 0.001 * ones((4, 1)).
DISTURBANCES = ("input", "matlab")
KINDS = ("hinf", "lqr")

# --- what "stabilizes" means (see :func:`check_stabilizes`) --------------------------
STABILITY_HORIZON = 500  # steps simulated (5 episodes' worth)
THETA_TOL = 0.15  # rad: |theta_t| below this for every t from the episode end on
X_BOUND = 5.0  # m: |x_t| below this for every t
CONVERGENCE_RATIO = 0.5  # |s_500| <= 0.5 |s_100| (or below CONVERGED_NORM): no limit cycle
CONVERGED_NORM = 1e-3


# =====================================================================================
# Cartpole priors
# =====================================================================================
def _relative_error(name: str, value) -> float:
    return checked_number(name, value, lambda v: v > -1.0, "> -1 (a relative error)")


def cartpole_crude_params(
    model_error: float = DEFAULT_MODEL_ERROR,
    *,
    mass_error: float | None = None,
    length_error: float | None = None,
    true_params: cartpole.Params | None = None,
) -> cartpole.Params:
    """The crude cartpole model a prior is designed on (``cartpole.Params``, Python floats).

    Masses x ``1 + mass_error``, half-length x ``1 + length_error`` (both default to
    ``model_error``): 0 is the true model, -0.5 the authors' MATLAB model.
    """
    me = _relative_error("model_error", model_error)
    mass = me if mass_error is None else _relative_error("mass_error", mass_error)
    length = me if length_error is None else _relative_error("length_error", length_error)
    p = cartpole.Params() if true_params is None else true_params
    return cartpole.make_params(
        gravity=float(p.gravity),
        masscart=float(p.masscart) * (1.0 + mass),
        masspole=float(p.masspole) * (1.0 + mass),
        length=float(p.length) * (1.0 + length),
        force_mag=float(p.force_mag),
        tau=float(p.tau),
    )


def cartpole_linear_model(params: cartpole.Params) -> tuple[np.ndarray, np.ndarray]:
    """``envs_jax.cartpole.linearize`` in float64: ``A [4, 4]``, ``B [4, 1]``."""
    with jax.enable_x64(True):
        p64 = jax.tree.map(lambda v: jnp.asarray(v, jnp.float64), params)
        A, B = cartpole.linearize(p64)
        A, B = np.asarray(A, np.float64), np.asarray(B, np.float64)
    return A, B


def _weights(state_weight: Sequence[float], control_weight: float) -> tuple[np.ndarray, float]:
    q = np.asarray(state_weight, dtype=np.float64)
    if q.shape != (cartpole.OBS_SIZE,) or not np.all(np.isfinite(q)) or np.any(q < 0):
        raise ValueError(
            f"state_weight must be {cartpole.OBS_SIZE} finite numbers >= 0, got {state_weight!r}"
        )
    return q, checked_number("control_weight", control_weight, lambda v: v > 0, "> 0")


@dataclasses.dataclass(frozen=True)
class CartpoleHinfDesign:
    """What the H-infinity cartpole prior was built from (numpy float64).

    ``A [4, 4]``, ``B1 [4, m1]``, ``B2 [4, 1]``, ``C1 [5, 4]``, ``D12 [5, 1]``: the crude
    model; ``K [1, 4]`` (``u = +K s``), ``P``, ``gamma``, ``gamma_min`` as in ``HinfResult``.
    """

    params: cartpole.Params
    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    C1: np.ndarray
    D12: np.ndarray
    K: np.ndarray
    P: np.ndarray
    gamma: float
    gamma_min: float
    result: HinfResult


def cartpole_hinf_design(
    model_error: float = DEFAULT_MODEL_ERROR,
    *,
    mass_error: float | None = None,
    length_error: float | None = None,
    state_weight: Sequence[float] = DEFAULT_STATE_WEIGHT,
    control_weight: float = DEFAULT_CONTROL_WEIGHT,
    disturbance: str | np.ndarray = "input",
    gamma_margin: float = DEFAULT_GAMMA_MARGIN,
    gamma_tol: float = DEFAULT_GAMMA_TOL,
) -> CartpoleHinfDesign:
    """H-infinity design data of the cartpole prior (the stability analysis needs P, gamma).

    ``state_weight`` is ``q [4]`` (``C1'C1 = diag(q)``), ``control_weight`` ``r``;
    ``disturbance`` ``"input"`` (``B1 = B2``), ``"matlab"`` (``0.001 * ones((4, 1))``) or
    an explicit ``B1 [4, m1]``.
    """
    params = cartpole_crude_params(model_error, mass_error=mass_error, length_error=length_error)
    q, r = _weights(state_weight, control_weight)
    A, B2 = cartpole_linear_model(params)
    if isinstance(disturbance, str):
        if disturbance == "input":
            B1 = B2.copy()
        elif disturbance == "matlab":
            B1 = 0.001 * np.ones((cartpole.OBS_SIZE, 1))
        else:
            raise ValueError(
                f"disturbance must be one of {DISTURBANCES} or a [4, m1] array, got {disturbance!r}"
            )
    else:
        B1 = as_matrix("disturbance", disturbance, rows=cartpole.OBS_SIZE)
    n, m = B2.shape
    C1 = np.vstack([np.diag(np.sqrt(q)), np.zeros((m, n))])
    D12 = np.vstack([np.zeros((n, m)), np.sqrt(r) * np.eye(m)])
    res = hinf_state_feedback(A, B1, B2, C1, D12, gamma_tol=gamma_tol, gamma_margin=gamma_margin)
    return CartpoleHinfDesign(
        params=params,
        A=A,
        B1=B1,
        B2=B2,
        C1=C1,
        D12=D12,
        K=res.K,
        P=res.P,
        gamma=res.gamma,
        gamma_min=res.gamma_min,
        result=res,
    )


def cartpole_prior(
    kind: str = "hinf",
    model_error: float = DEFAULT_MODEL_ERROR,
    *,
    mass_error: float | None = None,
    length_error: float | None = None,
    state_weight: Sequence[float] = DEFAULT_STATE_WEIGHT,
    control_weight: float = DEFAULT_CONTROL_WEIGHT,
    disturbance: str | np.ndarray = "input",
    gamma_margin: float = DEFAULT_GAMMA_MARGIN,
    gamma_tol: float = DEFAULT_GAMMA_TOL,
) -> LinearPrior:
    """The cartpole prior ``"hinf"`` or ``"lqr"`` on the crude model, clipped to ``force_mag``."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if kind == "hinf":
        d = cartpole_hinf_design(
            model_error,
            mass_error=mass_error,
            length_error=length_error,
            state_weight=state_weight,
            control_weight=control_weight,
            disturbance=disturbance,
            gamma_margin=gamma_margin,
            gamma_tol=gamma_tol,
        )
        return make_linear_prior(d.K, d.params.force_mag)
    params = cartpole_crude_params(model_error, mass_error=mass_error, length_error=length_error)
    q, r = _weights(state_weight, control_weight)
    A, B = cartpole_linear_model(params)
    K = lqr_gain(A, B, np.diag(q), np.array([[r]]))
    return make_linear_prior(K, params.force_mag)


# =====================================================================================
# Evaluation on a (true) cartpole
# =====================================================================================
@functools.partial(jax.jit, static_argnames="steps")
def cartpole_trajectory(
    prior: LinearPrior, params: cartpole.Params, x0: jax.Array, steps: int = cartpole.EPISODE_STEPS
) -> tuple[jax.Array, jax.Array]:
    """The prior alone on ``params`` from ``x0 [4]``: ``(states [steps, 4], rewards [steps])``."""

    def step(x, _):
        x_next = cartpole.dynamics(params, x, prior_action(prior, x))
        return x_next, (x_next, cartpole.reward(x_next))

    _, (xs, rs) = jax.lax.scan(step, jnp.asarray(x0, jnp.float32), None, length=steps)
    return xs, rs


@functools.partial(jax.jit, static_argnames="steps")
def evaluate_prior(
    prior: LinearPrior,
    params: cartpole.Params,
    x0s: jax.Array,
    steps: int = cartpole.EPISODE_STEPS,
) -> jax.Array:
    """Episode returns of the prior alone from each initial state: ``x0s [N, 4] -> [N]``."""
    return jax.vmap(lambda x0: cartpole_trajectory(prior, params, x0, steps)[1].sum())(x0s)


def stabilization_initial_states(n_theta: int = 21, perturb: float = 0.01) -> np.ndarray:
    """Test grid ``[9 * n_theta, 4]``: ``theta0`` in ``[-0.5, 0.5]``, others 0 or ``+-perturb``."""
    thetas = np.linspace(-0.5, 0.5, n_theta)
    corners = [np.zeros(3)] + [
        np.array([a, b, c]) * perturb for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)
    ]
    return np.array([[c[0], c[1], t, c[2]] for t in thetas for c in corners], np.float32)


@dataclasses.dataclass(frozen=True)
class StabilizationReport:
    """Outcome of :func:`check_stabilizes` (Python floats; maxima over all ``x0``)."""

    ok: bool
    closed_loop_radius: float  # of A + B K on the linearization of the simulated system
    max_abs_theta_end: float  # |theta| at the end of the 100-step episode
    max_abs_theta_tail: float  # |theta_t| for EPISODE_STEPS <= t <= horizon
    max_abs_x: float  # |x_t| over the whole horizon
    max_convergence_ratio: float  # |s_horizon| / max(|s_100|, CONVERGED_NORM / ratio)
    all_finite: bool


@functools.partial(jax.jit, static_argnames="horizon")
def _stabilization_stats(prior, params, x0s, horizon):
    xs = jax.vmap(lambda x0: cartpole_trajectory(prior, params, x0, horizon)[0])(x0s)
    e = cartpole.EPISODE_STEPS - 1  # index of s_100
    n_end = jnp.linalg.norm(xs[:, e], axis=-1)
    n_last = jnp.linalg.norm(xs[:, -1], axis=-1)
    ratio = n_last / jnp.maximum(n_end, CONVERGED_NORM / CONVERGENCE_RATIO)
    return (
        jnp.abs(xs[:, e, 2]).max(),
        jnp.abs(xs[:, e:, 2]).max(),
        jnp.abs(xs[:, :, 0]).max(),
        ratio.max(),
        jnp.all(jnp.isfinite(xs)),
    )


def check_stabilizes(
    prior: LinearPrior,
    params: cartpole.Params | None = None,
    x0s=None,
    *,
    horizon: int = STABILITY_HORIZON,
) -> StabilizationReport:
    """Does the prior stabilize the true, nonlinear cartpole from every ``x0 [N, 4]``?

    Yes when ``A + B K`` is Schur stable and every nonlinear rollout with the force clipped
    stays finite, upright (``|theta_t| < THETA_TOL`` from step 100), on the rail
    (``|x_t| < X_BOUND``) and still converging at ``horizon`` (no saturated limit cycle).
    """
    params = cartpole.Params() if params is None else params
    x0s = stabilization_initial_states() if x0s is None else np.asarray(x0s, np.float32)
    if x0s.ndim != 2 or x0s.shape[1] != cartpole.OBS_SIZE:
        raise ValueError(f"x0s must have shape (N, {cartpole.OBS_SIZE}), got {x0s.shape}")
    if horizon < cartpole.EPISODE_STEPS:
        raise ValueError(f"horizon must be >= {cartpole.EPISODE_STEPS}, got {horizon}")
    A, B = cartpole_linear_model(params)
    radius = spectral_radius(A + B @ np.asarray(prior.K, np.float64))
    th_end, th_tail, max_x, ratio, finite = (
        v.item() for v in _stabilization_stats(prior, params, jnp.asarray(x0s), horizon)
    )
    ok = bool(
        finite
        and radius < 1.0
        and th_tail < THETA_TOL
        and max_x < X_BOUND
        and ratio <= CONVERGENCE_RATIO
    )
    return StabilizationReport(
        ok=ok,
        closed_loop_radius=radius,
        max_abs_theta_end=th_end,
        max_abs_theta_tail=th_tail,
        max_abs_x=max_x,
        max_convergence_ratio=ratio,
        all_finite=bool(finite),
    )
