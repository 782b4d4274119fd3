"""Control priors: stabilization of the true cartpole, H-infinity synthesis checked
against independent computations, the LinearPrior pytree, and input validation."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from corerl_jax.priors import cartpole as pr
from corerl_jax.priors import linear as lin
from envs_jax import cartpole as cp


@pytest.fixture(scope="module")
def design():
    return pr.cartpole_hinf_design()


@pytest.fixture(scope="module")
def default_priors(design):
    return {
        "hinf": lin.make_linear_prior(design.K, design.params.force_mag),
        "lqr": pr.cartpole_prior("lqr"),
    }


def _hinf_norm_sweep(A, B, C, n_freq=20001):
    """max over omega in [0, pi] of sigma_max(C (e^{j omega} I - A)^{-1} B)."""
    z = np.exp(1j * np.linspace(0.0, np.pi, n_freq))
    n = A.shape[0]
    G = np.linalg.solve(z[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (len(z), *B.shape)))
    return float(np.linalg.svd(C @ G, compute_uv=False)[:, 0].max())


# --- stabilization of the TRUE nonlinear cartpole -------------------------------------
@pytest.mark.parametrize("kind", ["hinf", "lqr"])
def test_default_priors_stabilize_true_cartpole(default_priors, kind):
    prior = default_priors[kind]
    x0s = pr.stabilization_initial_states(n_theta=21, perturb=0.01)
    assert x0s.shape == (21 * 9, 4)
    assert np.isclose(x0s[:, 2].min(), -0.5) and np.isclose(x0s[:, 2].max(), 0.5)
    rep = pr.check_stabilizes(prior, cp.Params(), x0s)
    assert rep.ok, rep
    assert rep.closed_loop_radius < 1.0
    assert rep.max_abs_theta_end < pr.THETA_TOL and rep.max_abs_x < pr.X_BOUND
    # The prior alone earns a decent return on the standard initial distribution; doing
    # nothing (the pole falls) is far worse.
    x0 = jax.vmap(cp.sample_initial_state)(jax.random.split(jax.random.key(0), 256))
    ret = float(pr.evaluate_prior(prior, cp.Params(), x0).mean())
    zero = lin.make_linear_prior(np.zeros((1, 4)), 10.0)
    assert ret > -1200.0
    assert ret > 5 * float(pr.evaluate_prior(zero, cp.Params(), x0).mean())


def test_stability_check_rejects_bad_priors(default_priors):
    # Flipped sign convention: the pole falls.
    flipped = lin.make_linear_prior(-default_priors["lqr"].K, 10.0)
    assert not pr.check_stabilizes(flipped).ok
    # LQR on the authors' halved MATLAB model is unstable on the true cartpole (the
    # reference notes' measurement), while H-infinity on the same model is not.
    lqr_halved = pr.cartpole_prior("lqr", -0.5)
    rep = pr.check_stabilizes(lqr_halved)
    assert not rep.ok and rep.closed_loop_radius > 1.0
    assert pr.check_stabilizes(pr.cartpole_prior("hinf", -0.5)).ok


# --- H-infinity synthesis -----------------------------------------------------------
def test_hinf_closed_loop_norm_is_between_gamma_min_and_gamma(design):
    d = design
    A_cl = d.A + d.B2 @ d.K
    C_cl = d.C1 + d.D12 @ d.K
    assert np.max(np.abs(np.linalg.eigvals(A_cl))) < 1.0
    assert d.gamma == pytest.approx(d.gamma_min * (1 + pr.DEFAULT_GAMMA_MARGIN))
    norm = _hinf_norm_sweep(A_cl, d.B1, C_cl)
    assert norm <= d.gamma * (1 + 1e-3)
    # No controller beats gamma_min, so a too-high gamma_min (bad bisection) fails here.
    assert norm >= d.gamma_min * (1 - 1e-3)
    try:
        import control

        peak, _ = control.linfnorm(control.ss(A_cl, d.B1, C_cl, np.zeros((5, 1)), dt=0.02))
    except Exception as e:  # slycot missing or failing: the sweep above still checks
        pytest.skip(f"python-control linfnorm unavailable: {e}")
    assert peak == pytest.approx(norm, rel=1e-4)


def test_hinf_at_gamma_min_attains_gamma_min(design):
    d = design
    res = lin.hinf_state_feedback(d.A, d.B1, d.B2, d.C1, d.D12, gamma_margin=0.0)
    assert res.gamma == res.gamma_min == pytest.approx(d.gamma_min)
    assert (res.gamma_min - res.gamma_lower) <= 1e-4 * res.gamma_min
    norm = _hinf_norm_sweep(d.A + d.B2 @ res.K, d.B1, d.C1 + d.D12 @ res.K)
    assert norm == pytest.approx(res.gamma_min, rel=2e-3)


def test_hinf_riccati_solution_properties(design):
    d = design
    g, P = d.gamma, d.P
    np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-10 * np.abs(P).max())
    assert np.linalg.eigvalsh(P).min() > 0
    B = np.hstack([d.B1, d.B2])
    Rt = scipy.linalg.block_diag(-(g**2) * np.eye(1), d.D12.T @ d.D12)
    rhs = d.C1.T @ d.C1 + d.A.T @ P @ d.A
    rhs -= d.A.T @ P @ B @ np.linalg.solve(Rt + B.T @ P @ B, B.T @ P @ d.A)
    assert np.linalg.norm(rhs - P) <= 1e-9 * np.linalg.norm(P)
    assert np.linalg.eigvalsh(g**2 * np.eye(1) - d.B1.T @ P @ d.B1).min() > 0
    # The state-feedback gain equals the u rows of the joint saddle point.
    joint = -np.linalg.solve(Rt + B.T @ P @ B, B.T @ P @ d.A)
    np.testing.assert_allclose(d.K, joint[1:], rtol=1e-8)


def test_hinf_admissibility_is_monotone_in_gamma_and_tends_to_lqr(design):
    d = design
    plant = (d.A, d.B1, d.B2, d.C1, d.D12)
    for f in [1.0005, 1.01, 1.1, 2.0, 10.0, 100.0]:
        sol = lin.solve_hinf_riccati(*plant, f * d.gamma_min)
        assert sol.admissible, (f, sol.reason)
    for f in [0.98, 0.9, 0.5, 0.1]:
        assert not lin.solve_hinf_riccati(*plant, f * d.gamma_min).admissible, f
    # gamma -> inf: the game Riccati equation becomes the LQR one.
    Q, R = d.C1.T @ d.C1, d.D12.T @ d.D12
    P_lqr = scipy.linalg.solve_discrete_are(d.A, d.B2, Q, R)
    big = lin.solve_hinf_riccati(*plant, 1e4 * d.gamma_min)
    np.testing.assert_allclose(big.P, P_lqr, rtol=1e-5, atol=1e-5 * np.abs(P_lqr).max())
    np.testing.assert_allclose(big.K, lin.lqr_gain(d.A, d.B2, Q, R), rtol=1e-5)
    # ... and P decreases towards it as gamma grows.
    sizes = [
        np.linalg.eigvalsh(lin.solve_hinf_riccati(*plant, f * d.gamma_min).P).max()
        for f in [1.01, 1.1, 2.0, 10.0]
    ]
    assert all(a > b for a, b in itertools.pairwise(sizes))
    assert sizes[-1] >= np.linalg.eigvalsh(P_lqr).max() * (1 - 1e-9)


@pytest.mark.parametrize(
    "a, b1, b2, c, dd",
    [(1.2, 1.0, 1.0, 1.0, 1.0), (0.5, 0.3, 2.0, 2.0, 0.5), (-1.5, 1.0, 0.7, 1.0, 3.0)],
)
def test_hinf_gamma_min_matches_closed_form_scalar_optimum(a, b1, b2, c, dd):
    # Scalar plant, static gain k: ||T_wz||_inf = |b1| sqrt(c^2 + d^2 k^2) / (1 - |a + b2 k|)
    # (the peak of 1/|z - p| on the unit circle); gamma_min is its minimum over k.
    res = lin.hinf_state_feedback(
        [[a]], [[b1]], [[b2]], [[c], [0.0]], [[0.0], [dd]], gamma_tol=1e-7, gamma_margin=0.0
    )
    lo, hi = sorted([(-1 - a) / b2, (1 - a) / b2])
    k = np.linspace(lo, hi, 400001)[1:-1]
    norm = abs(b1) * np.sqrt(c**2 + dd**2 * k**2) / (1 - np.abs(a + b2 * k))
    assert res.gamma_min == pytest.approx(norm.min(), rel=1e-5)
    assert res.K[0, 0] == pytest.approx(k[norm.argmin()], abs=1e-3 * (hi - lo))


# --- LQR ----------------------------------------------------------------------------
def test_lqr_gain_matches_scipy_dare(design):
    rng = np.random.default_rng(0)
    cases = [(design.A, design.B2, np.eye(4), np.eye(1))]
    A = rng.normal(size=(3, 3))
    cases.append((A, rng.normal(size=(3, 2)), np.diag([1.0, 2.0, 0.5]), np.diag([1.0, 3.0])))
    for A, B, Q, R in cases:
        P = scipy.linalg.solve_discrete_are(A, B, Q, R)
        K_ref = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        K = lin.lqr_gain(A, B, Q, R)
        np.testing.assert_allclose(K, K_ref, rtol=1e-7, atol=1e-10)
        assert np.max(np.abs(np.linalg.eigvals(A + B @ K))) < 1.0  # u = +K x


# --- the crude model ----------------------------------------------------------------
def test_crude_params_and_design_data(design, default_priors):
    halved = pr.cartpole_crude_params(-0.5)  # the authors' MATLAB model
    assert halved.masscart + halved.masspole == pytest.approx(0.55)
    assert halved.length == pytest.approx(0.25)
    true = cp.Params()
    assert (halved.gravity, halved.tau, halved.force_mag) == (
        true.gravity,
        true.tau,
        true.force_mag,
    )
    p = pr.cartpole_crude_params(0.6, length_error=0.0)
    assert p.masspole == pytest.approx(0.16) and p.length == pytest.approx(0.5)
    d = design
    assert d.params == pr.cartpole_crude_params(pr.DEFAULT_MODEL_ERROR)
    assert d.A.dtype == np.float64 and d.A.shape == (4, 4) and d.B2.shape == (4, 1)
    np.testing.assert_allclose(d.B1, d.B2)
    A32, B32 = cp.linearize(d.params)
    np.testing.assert_allclose(d.A, A32, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(d.B2, B32, rtol=1e-6, atol=1e-7)
    assert d.P.shape == (4, 4) and d.gamma > d.gamma_min > 0
    np.testing.assert_allclose(default_priors["hinf"].K, d.K.astype(np.float32))
    assert default_priors["hinf"].K.dtype == jnp.float32


# --- the LinearPrior pytree ---------------------------------------------------------
def test_prior_jit_vmap_and_clip(default_priors):
    prior = default_priors["hinf"]
    obs = jax.random.uniform(jax.random.key(1), (64, 4), minval=-0.2, maxval=0.2)
    u = jax.jit(jax.vmap(prior))(obs)
    assert u.shape == (64, 1)
    loop = jnp.stack([lin.prior_action(prior, o) for o in obs])
    np.testing.assert_allclose(u, loop, rtol=1e-6)
    np.testing.assert_allclose(
        u, np.clip(np.asarray(obs) @ np.asarray(prior.K).T, -10, 10), rtol=1e-5, atol=1e-5
    )
    assert float(prior(jnp.array([0.0, 0.0, 1.0, 0.0]))[0]) == 10.0
    assert float(prior(jnp.array([0.0, 0.0, -1.0, 0.0]))[0]) == -10.0
    assert len(jax.tree.leaves(prior)) == 2


def test_vmap_over_stacked_priors_equals_loop(default_priors):
    ps = [default_priors["hinf"], default_priors["lqr"]]
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *ps)
    assert stacked.K.shape == (2, 1, 4)
    obs = jnp.array([0.01, -0.02, 0.03, 0.04])
    u = jax.vmap(lin.prior_action, in_axes=(0, None))(stacked, obs)
    np.testing.assert_allclose(u, jnp.stack([p(obs) for p in ps]), rtol=1e-6)
    x0s = jnp.asarray(pr.stabilization_initial_states(n_theta=5, perturb=0.0)[::9])
    rets = jax.vmap(pr.evaluate_prior, in_axes=(0, None, None))(stacked, cp.Params(), x0s)
    loop = jnp.stack([pr.evaluate_prior(p, cp.Params(), x0s) for p in ps])
    np.testing.assert_allclose(rets, loop, rtol=1e-5)


def test_evaluate_prior_matches_a_hand_loop(default_priors):
    prior, params = default_priors["lqr"], cp.Params()
    x0 = jnp.array([0.01, -0.01, 0.3, 0.005])
    x, total = x0, 0.0
    for _ in range(cp.EPISODE_STEPS):
        x = cp.dynamics(params, x, jnp.clip(prior.K @ x, -10.0, 10.0))
        total += float(-100.0 * abs(x[2]) - 2.0 * x[0] ** 2)
    ret = pr.evaluate_prior(prior, params, x0[None])
    assert ret.shape == (1,)
    assert float(ret[0]) == pytest.approx(total, rel=1e-4)


# --- bad input ----------------------------------------------------------------------
def test_bad_inputs_raise_value_errors_naming_the_field(design):
    d = design
    plant = {"A": d.A, "B1": d.B1, "B2": d.B2, "C1": d.C1, "D12": d.D12}

    def hinf(**kw):
        return lin.hinf_state_feedback(**{**plant, **kw})

    with pytest.raises(ValueError, match="A must be square"):
        hinf(A=np.ones((4, 3)))
    with pytest.raises(ValueError, match="B1 must have shape"):
        hinf(B1=np.ones((3, 1)))
    with pytest.raises(ValueError, match="D12 must have shape"):
        hinf(D12=np.ones((4, 1)))
    with pytest.raises(ValueError, match="C1 must be finite"):
        hinf(C1=np.full((5, 4), np.nan))
    with pytest.raises(ValueError, match="D12'C1 must be zero"):
        hinf(C1=np.ones((5, 4)))
    with pytest.raises(ValueError, match="D12'D12 must be positive definite"):
        hinf(D12=np.zeros((5, 1)))
    with pytest.raises(ValueError, match="gamma_margin"):
        hinf(gamma_margin=-0.1)
    with pytest.raises(ValueError, match="no admissible"):  # (A, B2) not stabilizable
        lin.hinf_state_feedback([[2.0]], [[1.0]], [[0.0]], [[1.0], [0.0]], [[0.0], [1.0]])
    with pytest.raises(ValueError, match="B must have shape"):
        lin.lqr_gain(d.A, np.ones((3, 1)), np.eye(4), np.eye(1))
    with pytest.raises(ValueError, match="kind"):
        pr.cartpole_prior("pid")
    for bad in [float("nan"), float("inf"), -1.0, "x"]:
        with pytest.raises(ValueError, match="model_error"):
            pr.cartpole_prior("lqr", bad)
    with pytest.raises(ValueError, match="mass_error"):
        pr.cartpole_crude_params(mass_error=float("nan"))
    with pytest.raises(ValueError, match="length_error"):
        pr.cartpole_hinf_design(length_error=-2.0)
    with pytest.raises(ValueError, match="state_weight"):
        pr.cartpole_prior("hinf", state_weight=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="control_weight"):
        pr.cartpole_prior("lqr", control_weight=0.0)
    with pytest.raises(ValueError, match="disturbance"):
        pr.cartpole_prior("hinf", disturbance="wind")
    with pytest.raises(ValueError, match="u_max"):
        lin.make_linear_prior(np.ones((1, 4)), [10.0, 10.0])
    with pytest.raises(ValueError, match="K must be a 2-D"):
        lin.make_linear_prior(np.ones(4), 10.0)
    with pytest.raises(ValueError, match="obs must have shape"):
        lin.prior_action(lin.make_linear_prior(np.ones((1, 4)), 10.0), jnp.ones(3))
