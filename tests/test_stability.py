"""The stability region of the mixed policy (corerl_jax.stability): constants, C_D, radii."""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from corerl_jax import stability as st
from corerl_jax.mixing import mix
from corerl_jax.outputs.results import REQUIRED_COLUMNS, read_csv, write_csv
from corerl_jax.priors.linear import hinf_state_feedback

LAMS = np.array([0.0, 1.0, 2.0, 4.0, 8.0, 16.0])
JSON_KEYS = ("lams", "radius", "radius_continuous", "theta_bound", "x_bound", "C_D",
             "C_D_sampled", "C_D_ascent", "C_pi", "sigma_m", "P_norm", "PB2_norm")


@pytest.fixture(scope="module")
def design():
    return st.cartpole_design()


@pytest.fixture(scope="module")
def analysis():
    # The defaults the CLI uses, so the CLI test reuses this cached computation.
    return st.cartpole_stability(LAMS)


@pytest.fixture(scope="module")
def small():
    """A 2-state discrete H-infinity design (double integrator, B1 = B2)."""
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B2 = np.array([[0.005], [0.1]])
    C1 = np.vstack([np.eye(2), np.zeros((1, 2))])
    D12 = np.array([[0.0], [0.0], [1.0]])
    res = hinf_state_feedback(A, B2, B2, C1, D12)
    return A, B2, B2, C1, D12, res.K, res.P, res.gamma


def _decreasing(a):
    a = np.asarray(a)
    return bool(np.all(np.isfinite(a)) and np.all(a > 0) and np.all(np.diff(a) < 0))


# --------------------------------------------------------------------------- radii


def test_radii_positive_finite_decreasing(analysis):
    r = analysis
    for name in ("radius", "radius_simple", "radius_continuous", "level", "level_continuous",
                 "theta_bound", "x_bound", "theta_bound_continuous", "x_bound_continuous"):
        assert _decreasing(getattr(r, name)), name
    assert np.all(r.radius <= r.radius_simple)  # the tight form is tighter
    # Coordinate bounds of a sublevel set: sqrt(c (P^-1)_ii), and the ball lies inside it.
    pinv = np.linalg.inv(r.constants.P)
    np.testing.assert_allclose(r.theta_bound, np.sqrt(r.level * pinv[2, 2]), rtol=1e-12)
    np.testing.assert_allclose(r.x_bound, np.sqrt(r.level * pinv[0, 0]), rtol=1e-12)
    assert np.all(r.level_continuous >= r.constants.P_norm * r.radius_continuous**2 * (1 - 1e-12))


def test_continuous_formula_by_hand():
    # P = diag(2, 1), B1 = e1, B2 = e2, C1 = diag(1, 3), gamma = 2:
    # C1'C1 + P B1 B1' P / 4 = diag(1 + 1, 9) -> sigma_m = 2; ||P|| = 2, ||P B2|| = 1.
    # r_c = (2 * 2 * 0.5 + 2 / (1 + lam) * 1 * 3) / 2 = 1 + 3 / (1 + lam).
    c = st.stability_constants(np.array([[0.9, 0.1], [0.0, 0.8]]), [[1.0], [0.0]], [[0.0], [1.0]],
                               np.diag([1.0, 3.0]), np.zeros((2, 1)), [[-0.1, -0.2]],
                               np.diag([2.0, 1.0]), 2.0, C_D=0.5, C_pi=3.0)
    assert c.sigma_m == pytest.approx(2.0)
    assert c.P_norm == pytest.approx(2.0)
    assert c.PB2_norm == pytest.approx(1.0)
    lams = np.array([0.0, 1.0, 2.0, 5.0])
    np.testing.assert_allclose(st.continuous_radius(c, lams), [4.0, 2.5, 2.0, 1.5], rtol=1e-12)
    np.testing.assert_allclose(st.continuous_level(c, lams), 2.0 * np.array([16, 6.25, 4, 2.25]))


def test_discrete_radius_zero_without_disturbance(small):
    c = st.stability_constants(*small, C_D=0.0, C_pi=0.0)
    assert c.q_min > 0 and c.rho_P < 1
    for fn in (st.discrete_radius, st.continuous_radius, st.invariant_level):
        np.testing.assert_array_equal(fn(c, LAMS), np.zeros_like(LAMS))
    np.testing.assert_array_equal(st.discrete_radius(c, LAMS, "simple"), np.zeros_like(LAMS))


def _worst_case_dv(c, b2, s, C_D, v_max, rng, n_dirs=96):
    """max over w = d + b2 v, ||d|| = C_D (sampled directions and the gradient-aligned one),
    v = +-v_max, of V(A_cl s + w) - V(s); ``s [S, n] -> [S]`` (Delta V is convex in w, so
    its max over the ball is on the sphere and at an end of the v interval)."""
    n = s.shape[1]
    dirs = rng.normal(size=(n_dirs, n))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    worst = np.full(s.shape[0], -np.inf)
    for v in (-v_max, v_max):
        g = (s @ c.Acl.T + v * b2) @ c.P  # gradient direction of V at A_cl s + b2 v
        aligned = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
        d = np.concatenate([np.broadcast_to(dirs, (s.shape[0], n_dirs, n)),
                            aligned[:, None, :]], axis=1) * C_D
        dv = st.lyapunov_difference(c, s[:, None, :], d + v * b2)
        worst = np.maximum(worst, dv.max(axis=1))
    return worst


def test_discrete_bound_holds_for_worst_case_w(small):
    rng = np.random.default_rng(7)
    C_D, C_pi = 0.05, 2.0
    c = st.stability_constants(*small, C_D=C_D, C_pi=C_pi)
    b2 = np.asarray(small[2])[:, 0]
    r = st.discrete_radius(c, LAMS)
    level = st.invariant_level(c, LAMS)
    P = c.P
    for lam, radius, lev in zip(LAMS, r, level, strict=True):
        v_max = float(st.deviation_bound(c, lam))
        # Outside the ball: Delta V < 0 for the worst w.
        dirs = rng.normal(size=(400, 2))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        s = dirs * radius * rng.uniform(1.001, 3.0, size=(400, 1))
        assert np.all(_worst_case_dv(c, b2, s, C_D, v_max, rng) < 0)
        # The sublevel set {V <= c} is forward invariant (boundary and interior points).
        L = np.linalg.cholesky(np.linalg.inv(P))
        ell = (dirs @ L.T) * math.sqrt(lev)  # V(ell) = lev
        inside = np.concatenate([ell, ell * rng.uniform(0, 1, size=(400, 1))])
        dv = _worst_case_dv(c, b2, inside, C_D, v_max, rng)
        V = np.einsum("si,ij,sj->s", inside, P, inside)
        assert np.all(V + dv <= lev * (1 + 1e-9))


def test_discrete_bound_on_cartpole_with_actual_d(analysis, design):
    """Outside the cartpole's discrete radius, Delta V < 0 for w = d(s', a') + B2 v with d
    taken at sampled points of C and at the maximizers found by the ascent."""
    c = analysis.constants
    rng = np.random.default_rng(3)
    fn = st.model_error_fn(design.A, design.B2)
    me = analysis.model_error
    z = rng.uniform(me.lo, me.hi, size=(256, 5))
    with jax.enable_x64(True):
        d = np.asarray(jax.vmap(fn)(jnp.asarray(np.vstack([z, *me.argmax]))))
    b2 = design.B2[:, 0]
    for lam, radius in zip(analysis.lams, analysis.radius, strict=True):
        v = float(st.deviation_bound(c, lam))
        w = np.concatenate([d + v * b2, d - v * b2])  # [W, 4]
        dirs = rng.normal(size=(200, 4))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        s = dirs * radius * rng.uniform(1.0001, 2.0, size=(200, 1))
        dv = st.lyapunov_difference(c, s[:, None, :], w[None, :, :])
        assert np.all(dv < 0)


def test_riccati_identity_on_cartpole_design(design, analysis):
    A, B1, B2, C1, D12, K, P, g = (design.A, design.B1, design.B2, design.C1, design.D12,
                                   design.K, design.P, design.gamma)
    Acl = A + B2 @ K
    Qt = st.hinf_q_tilde(A, B1, B2, C1, D12, K, P, g)
    lyap = P - Acl.T @ P @ Acl
    assert np.linalg.norm(Qt - lyap) <= 1e-9 * np.linalg.norm(P)
    # A_cl' P A_cl - P = -Qt <= -C1'C1 (so q_min >= lambda_min(C1'C1) = 1).
    assert np.linalg.eigvalsh(lyap - C1.T @ C1).min() >= -1e-8 * np.linalg.norm(P)
    c = analysis.constants
    assert c.identity_residual < 1e-9
    assert c.q_min == pytest.approx(1.0, rel=1e-6)
    assert c.sigma_m == pytest.approx(1.0, rel=1e-9)  # rank-1 PB1B1'P on top of C1'C1 = I
    assert 0 < c.rho_P < 1
    ph_inv = np.linalg.inv(np.linalg.cholesky(P))  # rho_P^2 = 1 - lambda_min(P^-1/2 Qt P^-1/2)
    mu = np.linalg.eigvalsh(ph_inv @ Qt @ ph_inv.T).min()
    assert c.rho_P**2 == pytest.approx(1 - mu, rel=1e-9)


def test_mixed_action_deviation_is_bounded(design):
    """a = clip(mix(u_rl, u_prior, lam)) = u_prior + u_e/(1+lam) clipped, and where the prior is
    not saturated, |a - K s| <= min(|u_e|/(1+lam), 20)."""
    rng = np.random.default_rng(0)
    K = design.K[0]
    s = rng.uniform(-1, 1, size=(4000, 4)) * np.array([1.0, 0.5, 0.05, 0.1])
    ks = s @ K
    u_prior = np.clip(ks, -10, 10)
    u_rl = rng.uniform(-30, 30, size=4000)  # actor + noise, possibly outside the bounds
    for lam in (0.0, 1.0, 4.0):
        a = np.clip(np.asarray(mix(jnp.asarray(u_rl), jnp.asarray(u_prior), lam)), -10, 10)
        np.testing.assert_allclose(a, np.clip(u_prior + (u_rl - u_prior) / (1 + lam), -10, 10),
                                   rtol=1e-5, atol=1e-4)
        lin = np.abs(ks) <= 10
        assert lin.sum() > 1000
        dev = np.abs(a - ks)[lin]
        assert np.all(dev <= np.minimum(np.abs(u_rl - u_prior)[lin] / (1 + lam), 20) + 1e-4)


def test_deviation_bound_and_c_pi():
    assert st.c_pi_from_action_bounds(10.0) == 20.0
    assert st.c_pi_from_action_bounds(1.0, 2) == pytest.approx(2 * math.sqrt(2))
    c = st.stability_constants(np.eye(1) * 0.5, [[1.0]], [[1.0]], [[1.0]], [[0.0]], [[0.0]],
                               [[1.0]], 2.0, C_D=0.1, C_pi=50.0, u_max=10.0)
    np.testing.assert_allclose(st.deviation_bound(c, [0.0, 1.0, 4.0]), [20.0, 20.0, 10.0])
    with pytest.raises(ValueError, match="lams"):
        st.discrete_radius(c, [-1.0])
    with pytest.raises(ValueError, match="positive definite"):
        st.stability_constants(np.eye(1), [[1.0]], [[1.0]], [[1.0]], [[0.0]], [[0.0]],
                               [[-1.0]], 2.0, C_D=0.1, C_pi=1.0)


# --------------------------------------------------------------------------- C_D


def test_model_error_bound_covers_fresh_samples(analysis, design):
    me = analysis.model_error
    c = analysis.constants
    for k, name in enumerate(me.names):
        assert me.ascent[k] >= me.sampled[k], name  # the ascent beats dense sampling
        assert me.bound[k] == max(me.sampled[k], me.ascent[k])
    assert (me["C_D"], me["C_D_P"], me["C_D_lin"]) == (c.C_D, c.C_D_P, c.C_D_lin)
    # The weighted sups are below their operator-norm bounds.
    assert math.sqrt(c.P_norm) * c.C_D * (1 + 1e-9) >= c.C_D_P
    assert c.C_D_lin <= c.PAcl_norm * c.C_D * (1 + 1e-9)
    rng = np.random.default_rng(2024)  # a fresh batch, not the estimator's seeds 0 and 1
    z = rng.uniform(me.lo, me.hi, size=(50_000, 5))
    with jax.enable_x64(True):
        d = np.asarray(jax.jit(jax.vmap(st.model_error_fn(design.A, design.B2)))(jnp.asarray(z)))
    Acl = design.A + design.B2 @ design.K
    assert np.linalg.norm(d, axis=1).max() <= c.C_D
    assert np.sqrt(np.einsum("ni,ij,nj->n", d, design.P, d)).max() <= c.C_D_P * (1 + 1e-12)
    assert np.linalg.norm(d @ (Acl.T @ design.P).T, axis=1).max() <= c.C_D_lin * (1 + 1e-12)
    # d lives in the velocity rows only (the Euler kinematics are exact).
    assert np.abs(d[:, [0, 2]]).max() < 1e-12
    # The prior's own episodes stay in the box, so their |d| is below C_D.
    t = analysis.trajectory_d
    assert 0 < t["median"] <= t["max"] <= c.C_D


def test_estimate_sup_norm_on_known_function():
    # ||(z0 - 0.3, 2 z1)|| on [-1, 1]^2: sup at (-1, +-1) = sqrt(1.69 + 4).
    def fn(z):
        return jnp.stack([z[0] - 0.3, 2.0 * z[1]])

    me = st.estimate_sup_norm(fn, [-1.0, -1.0], [1.0, 1.0], n_samples=2000, n_starts=16,
                              steps=100)
    assert me.ascent[0] == pytest.approx(math.sqrt(5.69), rel=1e-9)
    assert me.sampled[0] <= me.ascent[0]


# --------------------------------------------------------------------------- CLI


def test_cli_json(analysis, capsys):
    res = st.main(["--env", "cartpole", "--json"])
    out = json.loads(capsys.readouterr().out)  # exactly one JSON object on stdout
    for k in JSON_KEYS:
        assert k in out, k
    assert out["lams"] == LAMS.tolist()
    for k in ("radius", "radius_continuous", "theta_bound", "x_bound"):
        assert len(out[k]) == len(LAMS) and _decreasing(out[k]), k
    assert out["C_D"] == max(out["C_D_sampled"], out["C_D_ascent"])
    assert out["C_D_ascent"] >= out["C_D_sampled"] > 0
    assert out["C_pi"] == 20.0
    assert out["radius"] == pytest.approx(analysis.radius.tolist(), rel=1e-12)
    assert out["sigma_m"] == pytest.approx(1.0) and out["P_norm"] > out["PB2_norm"] > 0
    assert out["C_D"] == res.constants.C_D

    st.main(["--lams", "0,3", "--c-pi", "5", "--json"])
    out2 = json.loads(capsys.readouterr().out)
    assert out2["lams"] == [0.0, 3.0] and out2["C_pi"] == 5.0 and len(out2["radius"]) == 2
    assert out2["radius"][0] < out["radius"][0]  # smaller C_pi, smaller region

    st.main(["--lams", "0,1"])  # the human-readable table
    text = capsys.readouterr().out
    assert "sigma_m" in text and "r_discrete" in text


@pytest.mark.parametrize("argv, what", [
    (["--env", "pendulum"], "--env"),
    (["--prior", "lqr"], "--prior"),
    (["--lams", "-1"], "--lams"),
    (["--lams", "0,nan"], "--lams"),
    (["--lams", "inf"], "--lams"),
    (["--lams", "a,b"], "--lams"),
    (["--lams", ""], "--lams"),
    (["--lams", "1,,2"], "--lams"),
    (["--c-pi", "-3"], "--c-pi"),
    (["--c-pi", "x"], "--c-pi"),
])
def test_cli_errors(argv, what, capsys):
    with pytest.raises(SystemExit) as e:
        st.main(argv)
    assert e.value.code == 2
    assert what in capsys.readouterr().err


# --------------------------------------------------------------------------- plot/summary


def _synthetic_results(tmp_path, bound_theta):
    rows = {k: [] for k in (*REQUIRED_COLUMNS, "max_abs_theta", "max_abs_x", "diverged")}
    variants = [("lam=0", "fixed", 0.0), ("lam=4", "fixed", 4.0), ("lam=1", "fixed", 1.0),
                ("adaptive", "adaptive", math.nan)]
    for v, mode, lam in variants:
        for seed in range(2):
            for ep in range(5):
                theta = 0.5 + ep * 0.1 / (1 + (0 if math.isnan(lam) else lam)) + 0.01 * seed
                if v == "lam=0" and seed == 1 and ep == 3:
                    theta = 2.0 * bound_theta  # a run leaving the region
                diverged = float(v == "lam=1" and seed == 1 and ep == 4)
                vals = {"algo": "ddpg", "env": "cartpole", "variant": v, "lam_mode": mode,
                        "lam": lam, "lam_max": 15.0 if mode == "adaptive" else math.nan,
                        "seed": seed, "episode": ep, "episode_return": -100.0,
                        "prior_return": -110.0, "improvement": 10.0,
                        "lam_mean": 4.0 if math.isnan(lam) else lam, "eval_return": math.nan,
                        "max_abs_theta": math.nan if diverged else theta,
                        "max_abs_x": 1.0 + 0.2 * ep, "diverged": diverged}
                for k in rows:
                    rows[k].append(vals[k])
    path = write_csv(tmp_path / "results.csv", rows)
    return read_csv(path)


def test_plot_and_summary(tmp_path, analysis):
    cols = _synthetic_results(tmp_path, float(analysis.theta_bound.max()))
    summary = st.stability_summary(cols, analysis)
    assert [s["lam"] for s in summary] == [0.0, 1.0, 4.0]
    for s in summary:
        for k in ("lam", "max_abs_theta", "max_abs_x", "theta_bound", "x_bound", "inside"):
            assert k in s
    by = {s["lam"]: s for s in summary}
    assert by[4.0]["inside"] and by[4.0]["max_abs_theta"] == pytest.approx(0.59)
    assert by[4.0]["inside_box"] is False  # 0.59 > the box's 0.5
    assert not by[0.0]["inside"]  # one run went to twice the largest theta bound
    assert by[1.0]["n_diverged"] == 1 and not by[1.0]["inside"]
    i4 = int(np.flatnonzero(analysis.lams == 4.0)[0])
    assert by[4.0]["theta_bound"] == pytest.approx(analysis.theta_bound[i4], rel=1e-12)
    # The constants alone work too (no box known then).
    assert st.stability_summary(cols, analysis.constants)[2]["inside_box"] is None

    out = st.plot_stability(cols, analysis, tmp_path / "fig" / "stability.png")
    assert out.is_file() and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 10_000
