"""The robust certificate (corerl_jax.stability.robust) and its adversary (stability.adversary)."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from corerl_jax import stability as st
from corerl_jax.priors import cartpole as cartpole_priors
from corerl_jax.stability import adversary as adv
from corerl_jax.stability import robust as rb
from envs_jax import cartpole

REGION = (0.1, 1.0)
U_MAX, TAU = 10.0, 0.02


@pytest.fixture(scope="module")
def K():  # noqa: N802 (the gain's symbol)
    return np.ravel(st.cartpole_design().K)


@pytest.fixture(scope="module")
def cert16(K):
    """The certificate at lam = 16 with one region and one rate (one SDP solve)."""
    return rb.certify(16.0, K, u_max=U_MAX, tau=TAU, model_error=0.6, regions=(REGION,),
                      rates=(0.207,))


def test_lpv_coefficients_are_exact_for_the_simulator():
    """F(rho) s + b(rho) a equals envs_jax.cartpole.continuous_dynamics: no remainder."""
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, size=(500, 4)) * np.array([3.0, 2.0, 0.6, 3.0])
    a = rng.uniform(-10, 10, size=500)
    t = rng.uniform(0, 1, size=500)
    mc, mp, ln = rb.plant_params(t, 0.6)
    coef = rb.lpv_coefficients(s[:, 2], s[:, 3], mc, mp, ln)
    with jax.enable_x64(True):
        for i in range(0, 500, 25):
            p = cartpole.make_params(masscart=mc[i], masspole=mp[i], length=ln[i])
            p = jax.tree.map(lambda v: jnp.asarray(v, jnp.float64), p)
            ref = np.asarray(cartpole.continuous_dynamics(p, jnp.asarray(s[i]), a[i]))
            F, b = rb.continuous_matrices(coef[i])
            np.testing.assert_allclose(F @ s[i] + b * a[i], ref, rtol=1e-12, atol=1e-12)


def test_family_endpoints_are_the_true_and_the_crude_model():
    crude = cartpole_priors.cartpole_crude_params()
    mc, mp, ln = rb.plant_params(np.array([0.0, 1.0]), cartpole_priors.DEFAULT_MODEL_ERROR)
    assert (mc[0], mp[0], ln[0]) == (1.0, 0.1, 0.5)
    np.testing.assert_allclose([mc[1], mp[1], ln[1]],
                               [crude.masscart, crude.masspole, crude.length], rtol=1e-12)
    fam = rb.plant_family(REGION, 0.6, grid=(3, 2))
    assert fam.shape == (3 * 2 * 2, 6)
    with pytest.raises(ValueError, match="plants"):
        rb.plant_family(REGION, 0.6, plants="box")


def test_lmi_feasible_certificate_holds_on_the_nonlinear_plant(cert16, K):
    c = cert16
    assert c.certified and c.reason == ""
    assert 0 < c.theta_bound < 0.5 and c.region == REGION
    assert c.check["lmi"] <= 0 and c.check["sector"] >= 0 and rb.passes(c.check)
    np.testing.assert_allclose(c.bounds, np.sqrt(np.diag(np.linalg.inv(c.P))), rtol=1e-9)
    # Monte Carlo of the claim itself: states in E (boundary and inside), random plants of
    # the family, random learner actions within the bounds, the saturated prior, the mix
    # and the clip, one exact Euler step of the simulator -> still in E.
    rng = np.random.default_rng(1)
    s = adv.boundary_states(c.P, c.level, 400, seed=3)
    s = np.vstack([s, s[:200] * rng.uniform(0, 1, (200, 1))])
    t = rng.uniform(0, 1, len(s))
    u_rl = rng.choice([-U_MAX, U_MAX], len(s)) * rng.uniform(0.5, 1, len(s))
    mc, mp, ln = rb.plant_params(t, 0.6)
    with jax.enable_x64(True):
        def step(s_i, u, mc_i, mp_i, ln_i):
            p = cartpole.Params(masscart=mc_i, masspole=mp_i, length=ln_i)
            return adv.mixed_step(p, jnp.asarray(K), U_MAX, 16.0, s_i, u)

        nxt = np.asarray(jax.vmap(step)(jnp.asarray(s), jnp.asarray(u_rl), jnp.asarray(mc),
                                        jnp.asarray(mp), jnp.asarray(ln)))
    V = np.einsum("ni,ij,nj->n", nxt, c.P, nxt)
    assert V.max() <= c.level * (1 + 1e-9)
    # ... and the prior does saturate somewhere in the set (the sector condition is used).
    assert np.abs(s @ K).max() > U_MAX


def test_lmi_infeasible_cases(K):
    c0 = rb.certify(0.0, K, u_max=U_MAX, tau=TAU, model_error=0.6, regions=(REGION,))
    assert not c0.certified and "unstable" in c0.reason
    assert c0.theta_bound is None and c0.P is None
    c4 = rb.certify(4.0, K, u_max=U_MAX, tau=TAU, model_error=0.6, regions=(REGION,),
                    rates=(0.207, 0.313))
    assert not c4.certified and "infeasible" in c4.reason


def test_verify_rejects_a_tampered_solution(K):
    V = rb.prune(rb.plant_family(REGION, 0.6))
    sol = rb.solve_lmi(V, K, U_MAX, TAU, 16.0, REGION, 0.207)
    assert sol is not None
    dense = rb.plant_family(REGION, 0.6, grid=(15, 11))
    ok = rb.verify(sol, dense, K, U_MAX, TAU, 16.0, REGION)
    assert ok["lmi"] <= 0
    # The same set with more learner authority (lam = 4) is not invariant: the check sees it.
    assert rb.verify(sol, dense, K, U_MAX, TAU, 4.0, REGION)["lmi"] > 1e-3


def test_adversary_cannot_break_the_certificate(cert16, K):
    c = cert16
    rep = adv.attack(c.P, c.level, K, U_MAX, 16.0, n_starts=12, horizon=60, iters=25,
                     reach_horizon=100)
    assert rep["level_ratio_max"] <= 1 + 1e-9
    assert set(rep["ratios"]) == {"ascent0", "ascent1", "greedy", "greedy_switch"}
    assert rep["theta_max"] <= c.theta_bound * (1 + 1e-9)
    assert 0 < rep["theta_reachable"] <= c.theta_bound
    assert rep["n_plants"] == 3


def test_l1_sequence_is_the_linear_peak(K):
    """On the linearisation the bang-bang sequence reaches sum |impulse response| (the l1
    peak), more than random sequences within the bounds."""
    p = cartpole.Params()
    A, B = (np.asarray(v, np.float64) for v in cartpole.linearize(p))
    B = np.ravel(B)
    Acl = A + 16.0 / 17.0 * np.outer(B, K)
    T = 300
    seq = adv.l1_sequence(p, K, 16.0, T)
    assert set(np.unique(seq)) <= {-1.0, 1.0}

    def theta_end(u):
        s = np.zeros(4)
        for uk in u:
            s = Acl @ s + B * uk
        return s[2]

    g, v = [], B.copy()
    for _ in range(T):
        g.append(v[2])
        v = Acl @ v
    assert theta_end(seq) == pytest.approx(np.abs(g).sum(), rel=1e-9)
    rng = np.random.default_rng(0)
    assert all(abs(theta_end(rng.uniform(-1, 1, T))) < theta_end(seq) for _ in range(5))


def test_reach_from_the_origin_stays_in_the_certified_set(cert16, K):
    """Per plant and with the plant switching every step, the adversary's reach from the
    origin is inside the certified bound (switching included: the claim is per step), and
    the switching reach is at least the one-plant reach."""
    rep = adv.reach(K, U_MAX, 16.0, 0.6, ts=(0.0, 1.0), horizon=200, iters=15)
    assert 0 < rep["theta_reachable"] <= rep["theta_reachable_switching"]
    assert rep["theta_reachable_switching"] <= cert16.theta_bound
    assert set(rep["per_plant"]) == {"0", "1"} and rep["worst_plant"] in (0.0, 1.0)
    # more learner authority (lam = 4) reaches further
    rep4 = adv.reach(K, U_MAX, 4.0, 0.6, ts=(0.0, 1.0), horizon=200, iters=15)
    assert rep4["theta_reachable"] > 2 * rep["theta_reachable"]


def test_adversary_breaks_a_wrong_certificate(cert16, K):
    """Used with more learner authority than it was made for, or shrunk, the set is left:
    both searches find it (so a wrong certificate would be caught)."""
    c = cert16
    rep = adv.attack(c.P, c.level, K, U_MAX, 1.0, n_starts=12, horizon=60, iters=25,
                     reach_horizon=50)
    assert rep["ratios"]["ascent0"] > 1.05 and rep["ratios"]["greedy"] > 1.05
    assert rep["ratios"]["greedy_switch"] > 1.05
    small = adv.attack(c.P, 0.05 * c.level, K, U_MAX, 16.0, n_starts=12, horizon=60,
                       iters=25, reach_horizon=50)
    assert small["level_ratio_max"] > 1.05


def test_boundary_states_are_on_the_boundary(cert16):
    s = adv.boundary_states(cert16.P, 2.0, 20, seed=0)
    np.testing.assert_allclose(np.einsum("ni,ij,nj->n", s, cert16.P, s), 2.0, rtol=1e-9)
    # the first two are the +- theta-extreme... (coordinate order x, x_dot, theta, theta_dot)
    assert np.abs(s[4, 2]) == pytest.approx(np.sqrt(2.0) * cert16.theta_bound, rel=1e-9)


def test_cli_robust_json(capsys):
    res = st.main(["--env", "cartpole", "--method", "robust", "--lams", "0,16",
                   "--no-adversary", "--json"])
    lines = capsys.readouterr().out.strip().splitlines()
    out = json.loads(lines[-1])
    assert out["lams"] == [0.0, 16.0] and out["certified"] == [False, True]
    assert out["theta_bound"][0] is None and 0 < out["theta_bound"][1] < 0.5
    assert out["sets"][0] is None
    # The headline set at lam = 16 is the per-cell one (tighter than the ellipsoid).
    sets = out["sets"][1]
    assert sets["kind"] == "zonotope_cells" and len(sets["cells"]) == 32
    cell = sets["cells"][0]
    assert np.asarray(cell["A"]).shape == (4, 4) and np.asarray(cell["W"]).shape == (4, 6)
    assert cell["plants"][0] == 0.0 and sets["cells"][-1]["plants"][1] == 1.0
    assert max(c["bounds"]["theta"] for c in sets["cells"]) == pytest.approx(
        out["theta_bound"][1], rel=1e-12)
    # The common ellipsoid stays in the output with its {P, level}.
    common = out["per_lam"][1]["common_set"]
    P = np.asarray(common["sets"]["P"])
    assert P.shape == (4, 4) and common["sets"]["level"] == 1.0
    assert np.sqrt(np.linalg.inv(P)[2, 2]) == pytest.approx(common["theta_bound"], rel=1e-9)
    assert out["theta_bound"][1] < common["theta_bound"]
    assert out["per_lam"][0]["common_set"]["sets"] is None
    assert out["theta_adversarial"] == [None, None]
    # state_bound: the four coordinates' extents (the issue's key for every system)
    assert out["per_lam"][0]["state_bound"] is None
    sb = out["per_lam"][1]["state_bound"]
    assert sb[2] == out["theta_bound"][1] and sb[0] == out["x_bound"][1] and len(sb) == 4
    for p in out["per_lam"]:
        for k in ("certified", "theta_bound", "x_bound", "sets", "theta_adversarial"):
            assert k in p
    assert res.certificates[1].certified and res.primary(1) is res.cells[1]


@pytest.mark.parametrize("argv, what", [
    (["--method", "lmi"], "--method"),
    (["--method", "robust", "--plants", "box"], "--plants"),
    (["--method", "robust", "--c-pi", "3"], "--c-pi"),
])
def test_cli_robust_errors(argv, what, capsys):
    with pytest.raises(SystemExit) as e:
        st.main(argv)
    assert e.value.code == 2
    assert what in capsys.readouterr().err


def test_recheck_has_no_tolerance():
    """A largest eigenvalue of 1e-9 (or any margin 1e-12 on the wrong side) is no proof."""
    ok = {"lmi": -1e-12, "s_procedure": -1e-12, "sector": 0.0, "region": 0.0}
    assert rb.passes(ok)
    for key, bad in (("lmi", 1e-9), ("s_procedure", 1e-12), ("sector", -1e-12),
                     ("region", -1e-12)):
        assert not rb.passes({**ok, key: bad}), key


def test_no_import_circle_between_robust_and_zonotope():
    """The plant model lives in stability.lpv; zonotope imports neither robust nor adversary."""
    import ast
    import inspect

    from corerl_jax.stability import lpv, zonotope

    for mod, banned in ((zonotope, {"corerl_jax.stability.robust"}),
                        (lpv, {"corerl_jax.stability.robust", "corerl_jax.stability.zonotope"})):
        tree = ast.parse(inspect.getsource(mod))
        names = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        names |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        assert not names & banned, (mod.__name__, names & banned)
