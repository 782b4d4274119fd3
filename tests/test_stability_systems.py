"""The robust certificate of a user's own system (corerl_jax.stability.{system, cells,
sim_adversary, from_config}) and the linear-feedback protocol (corerl_jax.priors.feedback)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from corerl_jax.priors import feedback as fb_lib
from corerl_jax.priors import from_sim, linear
from corerl_jax.stability import cells as cells_lib
from corerl_jax.stability import from_config
from corerl_jax.stability import sim_adversary as sa
from corerl_jax.stability import system as sys_lib
from envs_jax.base import PureEnv
from tests.byo_system import PDPrior, TorquePendulum

ROOT = Path(__file__).resolve().parents[1]
BYO_CONFIG = ROOT / "tests" / "configs" / "byo_pendulum_lqr.yaml"
ME = 0.3


@pytest.fixture(scope="module")
def pendulum():
    """The docs/extending.md pendulum and an LQR prior on its crude model (the gain of
    ``from_sim.synthesize`` without its slow check on the true simulator)."""
    env = TorquePendulum()
    A, B, _, _ = from_sim.linearize(from_sim.crude_env(env, ME, ME), np.zeros(2),
                                       np.zeros(1))
    K = linear.lqr_gain(A, B, np.eye(2), np.eye(1))
    prior = from_sim.AffinePrior(K=jnp.asarray(K, jnp.float32), obs0=jnp.zeros(2),
                                 u0=jnp.zeros(1), low=env.action_low, high=env.action_high)
    system = sys_lib.sim_system(env, fb_lib.linear_feedback(prior), mass_error=ME,
                                length_error=ME)
    return env, prior, system


@pytest.fixture(scope="module")
def certs(pendulum):
    return {lam: cells_lib.certify_system(pendulum[2], lam) for lam in (1.0, 4.0, 16.0)}


def test_protocol_of_the_linear_priors():
    lp = linear.make_linear_prior([[1.0, 2.0]], 3.0)
    f = fb_lib.linear_feedback(lp)
    np.testing.assert_allclose(f.K, [[1.0, 2.0]], rtol=1e-7)
    np.testing.assert_array_equal(f.obs0, [0.0, 0.0])
    np.testing.assert_array_equal(f.low, [-3.0])
    obs = np.array([0.5, -2.0])
    np.testing.assert_allclose(f(obs), np.asarray(lp(jnp.asarray(obs))), rtol=1e-6)
    ap = from_sim.AffinePrior(K=jnp.ones((1, 2)), obs0=jnp.array([0.1, 0.0]), u0=jnp.array([0.5]),
                              low=jnp.array([-1.0]), high=jnp.array([2.0]))
    g = fb_lib.linear_feedback(ap)
    np.testing.assert_allclose(g(np.array([1.0, 1.0])), np.asarray(ap(jnp.ones(2))), rtol=1e-6)


def test_protocol_refuses_priors_that_are_not_linear_feedback():
    from corerl_jax.priors.car_following import make_car_prior

    pd = PDPrior(kp=jnp.float32(1.0), kd=jnp.float32(1.0), u_max=jnp.float32(1.0))
    for prior in (pd, make_car_prior("bang_bang")):
        with pytest.raises(fb_lib.NotLinearFeedbackError, match="not a linear state-feedback"):
            fb_lib.linear_feedback(prior)
    with pytest.raises(ValueError, match="u0 must lie"):
        fb_lib.LinearFeedback(K=[[1.0]], obs0=[0.0], u0=[2.0], low=[-1.0], high=[1.0])
    with pytest.raises(ValueError, match="obs0"):
        fb_lib.LinearFeedback(K=[[1.0, 1.0]], obs0=[0.0, 0.0, 0.0], u0=[0.0], low=[-1.0],
                              high=[1.0])


def test_design_model_error_from_the_options():
    f = fb_lib.LinearFeedback(K=[[1.0]], obs0=[0.0], u0=[0.0], low=[-1.0], high=[1.0])
    assert from_config.design_model_error("lqr_from_sim", {}, f) == (0.6, 0.6)
    assert from_config.design_model_error("hinf_from_sim", {"model_error": 0.3,
                                                            "mass_error": 0.1}, f) == (0.1, 0.3)
    assert from_config.design_model_error("mypkg:make", {}, f) == (0.0, 0.0)
    g = fb_lib.LinearFeedback(K=[[1.0]], obs0=[0.0], u0=[0.0], low=[-1.0], high=[1.0],
                              model_error=(0.2, 0.4))
    assert from_config.design_model_error("mypkg:make", {}, g) == (0.2, 0.4)


class _Big(PureEnv):
    name, obs_size, act_size, episode_steps = "big", 13, 1, 10

    def __init__(self):
        super().__init__(None)


def test_refusals_state_too_large_and_no_equilibrium(pendulum):
    f = fb_lib.LinearFeedback(K=np.zeros((1, 13)), obs0=np.zeros(13), u0=[0.0], low=[-1.0],
                              high=[1.0])
    with pytest.raises(sys_lib.StateTooLargeError, match="too large"):
        sys_lib.sim_system(_Big(), f)
    env = pendulum[0]
    tilted = fb_lib.LinearFeedback(K=[[-30.0, -10.0]], obs0=[0.5, 0.0], u0=[0.0], low=[-5.0],
                                   high=[5.0])  # the pendulum is not at rest at 0.5 rad
    with pytest.raises(sys_lib.NoEquilibriumError, match="no equilibrium"):
        sys_lib.sim_system(env, tilted)


def test_linearization_is_the_simulator_jacobian(pendulum):
    env, _, system = pendulum
    A, B, off = system.linearize([0.0, 1.0])
    p = env.params
    A_ref = np.array([[1.0, p.dt], [p.dt * p.gravity / p.length, 1.0 - p.dt * p.damping]])
    np.testing.assert_allclose(A[0], A_ref, rtol=1e-6)
    np.testing.assert_allclose(B[0], [[0.0], [p.dt / (p.mass * p.length**2)]], rtol=1e-6)
    np.testing.assert_allclose(B[1], [[0.0], [p.dt / (1.3**3)]], rtol=1e-5)  # m l^2 x 1.3^3
    assert np.abs(off).max() == 0.0


def test_user_pendulum_is_certified_for_lam_4_and_bounds_shrink(certs):
    assert not certs[1.0].certified and certs[1.0].reason
    c4, c16 = certs[4.0], certs[16.0]
    assert c4.certified and c16.certified and len(c4.cells) == cells_lib.DEFAULT_CELLS
    assert all(b16 < 0.5 * b4 for b4, b16 in zip(c4.state_bound, c16.state_bound, strict=True))
    assert c4.state_bound[0] < 1.0  # inside the env's non-terminal region |theta| <= 1
    assert all((c.margins <= 1.0).all() for c in c4.cells)


def test_the_certified_claim_one_step_monte_carlo(pendulum, certs):
    """States in a cell's set, random plants of the cell and learner actions within the
    bounds, the executed mix, ONE step of the simulator: still in the set."""
    env, prior, system = pendulum
    cert, lam = certs[4.0], 4.0

    @jax.jit
    def step(params, s, u_rl):
        a = jnp.clip((u_rl + lam * jax.vmap(prior)(s)) / (1 + lam), -5.0, 5.0)
        return jax.vmap(lambda p, x, u: from_sim.with_params(env, p).next_state(x, u))(
            params, s, a)

    rng = np.random.default_rng(3)
    for j in (0, len(cert.cells) - 1):
        cs = cert.cells[j]
        d = rng.normal(size=(300, 2))
        s = cs.boundary_point(d)
        s = np.vstack([s, s[:100] * rng.uniform(0, 1, (100, 1))])
        t = rng.uniform(*cs.plants, len(s))
        u_rl = rng.choice([-5.0, 5.0], len(s)) * rng.uniform(0.5, 1, len(s))
        nxt = step(system.params(t), jnp.asarray(s, jnp.float32),
                   jnp.asarray(u_rl, jnp.float32)[:, None])
        assert cs.contains_many(np.asarray(nxt, np.float64)).all()


def test_adversary_does_not_break_it_and_reaches_close_to_the_bound(pendulum, certs):
    _, prior, system = pendulum
    c = certs[4.0]
    att = sa.attack(c, system, prior, 4.0, horizon=40, iters=15, n_starts=8)
    assert not att["broken"] and att["gauge_lower_max"] <= 1.0
    rep = sa.reach(system, prior, 4.0, c.bounds, horizon=100, iters=20)
    ratio = np.asarray(c.state_bound) / np.asarray(rep["reach"])
    assert (ratio >= 1.0).all() and ratio.max() < 1.6  # tight: within 1.6x of the reach


def test_all_lambdas_in_one_batch_give_each_ones_own_result(pendulum, certs):
    # the CLI batches every lambda (and every attacked cell) into one call of each search;
    # each lambda's reach and attack must be what it gets alone, not its neighbours'
    _, prior, system = pendulum
    c4, c16 = certs[4.0], certs[16.0]
    both = sa.reach_many(system, prior, [4.0, 16.0], [c4.bounds, c16.bounds], horizon=60,
                         iters=8)
    for got, lam, c in zip(both, (4.0, 16.0), (c4, c16), strict=True):
        alone = sa.reach(system, prior, lam, c.bounds, horizon=60, iters=8)
        np.testing.assert_allclose(got["reach"], alone["reach"], rtol=1e-5)
    assert both[0]["reach"][0] > 1.5 * both[1]["reach"][0]  # lambda matters: 4 reaches more
    atts = sa.attack_many([c4, c16], system, prior, horizon=30, iters=6, n_starts=8)
    for got, c in zip(atts, (c4, c16), strict=True):
        alone = sa.attack(c, system, prior, c.lam, horizon=30, iters=6, n_starts=8)
        assert [x["cell"] for x in got["cells"]] == [x["cell"] for x in alone["cells"]]
        np.testing.assert_allclose(got["support_ratio_max"], alone["support_ratio_max"],
                                   rtol=1e-5)
    with pytest.raises(ValueError, match="not the certificate's"):
        sa.attack(c4, system, prior, 16.0)


def test_cli_refuses_a_pd_prior_in_one_line(tmp_path, capsys):
    cfg = tmp_path / "pd.yaml"
    cfg.write_text(BYO_CONFIG.read_text().replace(
        "kind: lqr_from_sim\n  options: {model_error: 0.3}",
        "kind: tests.byo_system:make_prior"))
    from corerl_jax.stability import cli

    with pytest.raises(SystemExit) as e:
        cli.main(["--config", str(cfg), "--method", "robust", "--lams", "4", "--json"])
    assert e.value.code == 2
    assert "linear state-feedback" in capsys.readouterr().err  # the refusal, not a config error


@pytest.mark.cli
def test_cli_config_json_for_the_user_pendulum():
    """The issue's done-when, end to end: lam >= 4 certified, bounds shrinking, unbroken."""
    p = subprocess.run([sys.executable, "-m", "corerl_jax.stability", "--config",
                        str(BYO_CONFIG), "--method", "robust", "--lams", "1,4,16", "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    per = {q["lam"]: q for q in res["per_lam"]}
    assert res["certified"] == [False, True, True]
    for key in ("lam", "certified", "state_bound", "sets", "reach"):
        assert key in per[4.0]
    assert all(a > b for a, b in zip(per[4.0]["state_bound"], per[16.0]["state_bound"],
                                     strict=True))
    assert not per[4.0]["broken"] and not per[16.0]["broken"]
    assert all(r >= 1.0 for r in per[4.0]["bound_over_reach"])
    assert per[1.0]["reach"] is not None  # the reach still bounds any set from below


@pytest.mark.cli
def test_cli_refusal_is_one_line(tmp_path):
    cfg = tmp_path / "pd.yaml"
    cfg.write_text(BYO_CONFIG.read_text().replace(
        "kind: lqr_from_sim\n  options: {model_error: 0.3}",
        "kind: tests.byo_system:make_prior"))
    # XLA's C++ log off, as in a user's shell (this process's jax set it to 1, which the
    # child would inherit, and the session's XLA cache makes it log its loads)
    env = {**os.environ, "TF_CPP_MIN_LOG_LEVEL": "3"}
    p = subprocess.run([sys.executable, "-m", "corerl_jax.stability", "--config", str(cfg),
                        "--method", "robust", "--lams", "4"], cwd=ROOT, capture_output=True,
                       text=True, timeout=600, env=env)
    lines = [ln for ln in p.stderr.splitlines() if "warp" not in ln]
    assert p.returncode == 2 and len(lines) == 1 and "linear state-feedback" in lines[0]


@pytest.mark.slow
def test_brax_inverted_pendulum_is_certified_for_some_lam():
    res = from_config.run_system(ROOT / "configs" / "inverted_pendulum_ddpg_cpu.yaml",
                                 [16.0], adversary=False)
    assert res["certified"] == [True]


def test_jax_is_not_left_in_x64():
    assert not jax.config.jax_enable_x64


def test_json_has_no_non_finite_floats():
    """A diverged reach (a simulator blown up at a small lambda) is null, not NaN."""
    out = from_config.finite({"reach": [float("nan"), 1.0], "r": float("inf"), "k": (2.0,)})
    assert out == {"reach": [None, 1.0], "r": None, "k": [2.0]}
    json.dumps(out, allow_nan=False)
