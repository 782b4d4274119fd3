"""MuJoCo Playground's dm_control-suite tasks as PureEnvs (envs_jax.playground_adapter).

Playground is an optional extra (``pip install -e ".[playground]"``): without it every test
here is skipped but the first, which checks the error a user gets. Compiling an MJX step
takes tens of seconds on a small CPU: the prior checks (the LQR that stabilizes the
balance, the swing-ups) are marked slow.
"""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from corerl_jax import extend
from corerl_jax.config import ConfigError
from envs_jax import playground_adapter

needs_playground = pytest.mark.skipif(
    not playground_adapter.available(),
    reason='MuJoCo Playground is not installed (optional: pip install -e ".[playground]")')


def test_without_playground_naming_its_env_is_a_one_line_error(monkeypatch):
    playground_adapter.load_playground_env.cache_clear()
    monkeypatch.setitem(sys.modules, "mujoco_playground", None)  # import fails
    try:
        with pytest.raises(ValueError, match=r'pip install -e "\.\[playground\]"'):
            envs_jax.make("playground_cartpole_balance")
        with pytest.raises(ConfigError) as e:
            extend.make_env("playground_pendulum_swingup", {})
        msg = str(e.value)
        assert "\n" not in msg and msg.startswith("env: playground_pendulum_swingup needs")
        assert not playground_adapter.available()
    finally:
        playground_adapter.load_playground_env.cache_clear()


@needs_playground
def test_sizes_bounds_options_and_errors():
    sizes = {name: (e.obs_size, e.act_size, e.physical_state_size, e.episode_steps, e.dt)
             for name in playground_adapter.TASKS for e in [envs_jax.make(name)]}
    assert sizes == {"playground_cartpole_balance": (5, 1, 4, 1000, 0.01),
                     "playground_cartpole_swingup": (5, 1, 4, 1000, 0.01),
                     "playground_acrobot_swingup": (6, 1, 4, 1000, 0.01),
                     "playground_pendulum_swingup": (3, 1, 2, 1000, 0.02)}
    env = envs_jax.make("playground_cartpole_balance", episode_steps=50)
    assert env.episode_steps == 50 and env.name == "playground_cartpole_balance"
    np.testing.assert_array_equal(env.action_low, [-1.0])
    np.testing.assert_array_equal(env.action_high, [1.0])
    with pytest.raises(ValueError, match="episode_steps must be a positive integer"):
        envs_jax.make("playground_cartpole_balance", episode_steps=0)
    with pytest.raises(ValueError, match="task is fixed to 'CartpoleBalance'"):
        envs_jax.make("playground_cartpole_balance", task="PendulumSwingup")
    with pytest.raises(ValueError, match="impl must be 'jax'"):
        envs_jax.make("playground_cartpole_balance", config_overrides={"impl": "warp"})
    with pytest.raises(ValueError, match="unknown dm_control-suite task 'Nope'"):
        playground_adapter.PlaygroundEnv(task="Nope")
    # any dm_control-suite task by name through the generic class
    assert playground_adapter.PlaygroundEnv(task="CartpoleBalance").name == \
        "playground_CartpoleBalance"


@needs_playground
def test_a_step_is_playgrounds_step_and_termination_is_not_truncation():
    from mujoco import mjx

    env = envs_jax.make("playground_cartpole_balance", episode_steps=2)
    native = env.playground_env
    key, u = jax.random.PRNGKey(3), jnp.array([0.4])

    @jax.jit
    def ours(key, x_nan):
        s0 = env.reset(key)
        s1 = env.step(s0, u)
        s2 = env.step(s1, u)
        dead = env.step(env.reset_to(x_nan), u)
        return s0, s1, s2, dead

    @jax.jit
    def theirs(key):
        ps = native.reset(key)
        ns = native.step(ps, u)
        return ps, ns, native._get_obs(mjx.forward(native.mjx_model, ns.data), ns.info)

    s0, s1, s2, dead = ours(key, jnp.array([0.0, jnp.nan, 0.0, 0.0]))
    with jax.numpy_rank_promotion("allow"):  # MJX's code relies on it; the suite raises
        ps, ns, obs_next = theirs(key)
    np.testing.assert_allclose(s0.pipeline_state, jnp.concatenate([ps.data.qpos, ps.data.qvel]))
    np.testing.assert_allclose(s0.obs, ps.obs, atol=1e-7)
    np.testing.assert_allclose(s1.pipeline_state, jnp.concatenate([ns.data.qpos, ns.data.qvel]),
                               atol=1e-7)
    assert float(s1.reward) == pytest.approx(float(ns.reward), abs=1e-7)
    # the observation of the new state; Playground's own lags its orientation by a step
    np.testing.assert_allclose(s1.obs, obs_next, atol=1e-7)
    assert not np.allclose(s1.obs, ns.obs, atol=1e-6)
    # time limit: a truncation, not a termination
    assert (float(s1.done), float(s1.info["truncation"]), int(s1.info["episode_step"])) == \
        (0.0, 0.0, 1)
    assert (float(s2.done), float(s2.info["truncation"]), int(s2.info["episode_step"])) == \
        (1.0, 1.0, 0)
    # Playground's only termination (a NaN state): done without truncation
    assert (float(dead.done), float(dead.info["truncation"])) == (1.0, 0.0)
    assert float(env.terminated(dead.pipeline_state)) == 1.0


@needs_playground
def test_scale_physics_scales_masses_inertias_and_lengths():
    env = envs_jax.make("playground_cartpole_balance")
    m = env.params
    crude = playground_adapter.scale_physics(m, mass_error=0.5, length_error=0.2)
    np.testing.assert_allclose(crude.body_mass, 1.5 * m.body_mass, rtol=1e-6)
    np.testing.assert_allclose(crude.body_inertia, 1.5 * 1.44 * m.body_inertia, rtol=1e-6)
    np.testing.assert_allclose(crude.body_ipos, 1.2 * m.body_ipos, rtol=1e-6)
    np.testing.assert_allclose(crude.body_pos, 1.2 * m.body_pos, rtol=1e-6)
    np.testing.assert_allclose(crude.opt.gravity, m.opt.gravity)
    np.testing.assert_allclose(crude.actuator_gear, m.actuator_gear)
    assert float(crude.opt.timestep) == float(m.opt.timestep)
    np.testing.assert_allclose(env.crude_params(0.5, 0.2).body_mass, crude.body_mass)
    assert env.with_params(crude).params is crude
    with pytest.raises(ValueError, match="must be > -1"):
        playground_adapter.scale_physics(m, mass_error=-1.0)


@needs_playground
@pytest.mark.slow
def test_lqr_from_sim_stabilizes_the_cartpole_balance_from_its_initial_distribution():
    from corerl_jax.priors import from_sim

    env = envs_jax.make("playground_cartpole_balance", episode_steps=100)
    d = from_sim.synthesize(env, "lqr", model_error=0.6, check_states=8, horizon=500)
    assert d.open_loop_radius > 1.02  # the upright cartpole is unstable
    assert d.crude_radius < 1.0 and d.report.closed_loop_radius < 1.0
    # the crude model is not the true one
    assert not np.allclose(d.B, d.B_true, rtol=0.05)
    assert d.report.ok, d.report.summary()
    assert d.K.shape == (1, 4) and np.all(np.isfinite(d.A_true))
    np.testing.assert_allclose(d.x_eq[1:], 0.0, atol=1e-4)  # upright, at rest
    # the same through the registry, as a config names it
    prior = envs_jax.prior_factory("playground_cartpole_balance", "lqr_from_sim")(
        env, {"model_error": 0.6, "check_states": 8, "horizon": 500})
    np.testing.assert_allclose(prior.K, d.prior.K, rtol=1e-5)


@needs_playground
@pytest.mark.slow
@pytest.mark.parametrize("name", ["playground_pendulum_swingup", "playground_acrobot_swingup",
                                  "playground_cartpole_swingup"])
def test_a_linear_prior_at_the_top_does_not_swing_up(name):
    from corerl_jax.priors import from_sim

    env = envs_jax.make(name, episode_steps=200)
    upright = {"state": np.zeros(env.physical_state_size)}
    d = from_sim.synthesize(env, "lqr", model_error=0.0, equilibrium=upright,
                            check_states=16, horizon=1000)
    assert d.report.closed_loop_radius < 1.0  # it stabilizes the top locally ...
    assert not d.report.ok  # ... but not from the task's initial distribution
    assert d.report.n_converged < 16


@needs_playground
@pytest.mark.slow
def test_pendulum_energy_lqr_swings_up_from_the_initial_distribution():
    from corerl_jax.priors import swingup

    env = envs_jax.make("playground_pendulum_swingup", episode_steps=200)
    factory = envs_jax.prior_factory("playground_pendulum_swingup", "pendulum_energy_lqr")
    prior = factory(env, {"check_states": 8, "horizon": 600})  # model_error 0.1: swings up
    # the energy it aims at is the crude model's: 60% off, it no longer swings up
    with pytest.raises(ValueError, match="does NOT swing up the true pendulum"):
        factory(env, {"model_error": 0.6, "check_states": 8, "horizon": 600})
    # near the top it is the LQR law, far from it a full-torque energy pump
    top = jnp.array([0.05, np.cos(0.05), 0.0])
    np.testing.assert_allclose(prior(top), jnp.clip(prior.u0 + prior.K @ (top - prior.obs0),
                                                    -1, 1))
    assert abs(float(prior(jnp.array([1.0, 0.0, 2.0]))[0])) == 1.0
    with pytest.raises(ValueError, match="only for playground_pendulum_swingup"):
        swingup.design(envs_jax.make("playground_cartpole_balance"))
    with pytest.raises(ValueError, match="unknown option"):
        swingup.pendulum_energy_lqr(env, {"gain": 1.0})
