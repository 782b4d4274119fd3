"""gymnax's continuous-action envs as PureEnvs (envs_jax.gymnax_adapter, ``gymnax:<name>``).

gymnax is an optional extra (``pip install -e ".[gymnax]"``, also in ``[dev]``): without it
every test here is skipped but the first, which checks the error a user gets.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from corerl_jax import extend
from corerl_jax import sweep as sweep_lib
from corerl_jax.config import ConfigError
from corerl_jax.priors import from_sim
from envs_jax import gymnax_adapter

ROOT = Path(__file__).resolve().parents[1]
PENDULUM, CAR = "gymnax:Pendulum-v1", "gymnax:MountainCarContinuous-v0"
needs_gymnax = pytest.mark.skipif(
    not gymnax_adapter.available(),
    reason='gymnax is not installed (optional: pip install -e ".[gymnax]")')


def test_without_gymnax_naming_its_env_is_a_one_line_error(monkeypatch):
    gymnax_adapter.load_gymnax_env.cache_clear()
    gymnax_adapter.env_class.cache_clear()
    monkeypatch.setitem(sys.modules, "gymnax", None)  # import fails
    monkeypatch.setattr(envs_jax, "_REGISTRY", {})
    try:
        with pytest.raises(ConfigError) as e:
            extend.make_env(PENDULUM, {})
        msg = str(e.value)
        assert "\n" not in msg and msg.startswith(f"env: env '{PENDULUM}' needs the optional")
        assert 'pip install -e ".[gymnax]"' in msg
    finally:
        gymnax_adapter.load_gymnax_env.cache_clear()
        gymnax_adapter.env_class.cache_clear()


def test_importing_the_packages_does_not_import_gymnax():
    code = ("import sys, envs_jax, corerl_jax, corerl_jax.sweep, corerl_jax.priors.from_sim;"
            " assert envs_jax.is_scheme_name('gymnax:Pendulum-v1');"
            " assert not envs_jax.is_import_path('gymnax:Pendulum-v1');"
            " assert 'gymnax' not in sys.modules, 'gymnax imported'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


@needs_gymnax
def test_sizes_params_bounds_and_errors():
    env = envs_jax.make(PENDULUM)
    assert (env.obs_size, env.act_size, env.physical_state_size, env.episode_steps) == (3, 1, 2,
                                                                                     200)
    assert env.name == PENDULUM and type(env.params).__name__ == "EnvParams"
    np.testing.assert_array_equal(env.action_low, [-2.0])
    np.testing.assert_array_equal(env.action_high, [2.0])
    # overrides of the TRUE system are EnvParams fields; the bounds follow gymnax's space
    heavy = envs_jax.make(PENDULUM, m=1.5, max_torque=3.0, episode_steps=50)
    assert (heavy.params.m, heavy.episode_steps, heavy.params.max_steps_in_episode) == (1.5, 50,
                                                                                       50)
    np.testing.assert_array_equal(heavy.action_high, [3.0])
    crude = from_sim.crude_env(env, 0.6, 0.3)  # the crude model is params.replace(...)
    assert (crude.params.m, crude.params.l, crude.params.g) == (1.6, 1.3, env.params.g)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['mass'\]"):
        envs_jax.make(PENDULUM, mass=2.0)
    with pytest.raises(ValueError, match="the time limit is episode_steps"):
        envs_jax.make(PENDULUM, max_steps_in_episode=10)
    with pytest.raises(ValueError, match="episode_steps must be a positive integer"):
        envs_jax.make(PENDULUM, episode_steps=0)
    with pytest.raises(ValueError, match=r"only continuous \(Box\) action spaces"):
        envs_jax.make("gymnax:CartPole-v1")
    with pytest.raises(ValueError, match="gymnax: unknown env 'Pendulum-v9'"):
        envs_jax.make("gymnax:Pendulum-v9")
    car = envs_jax.make(CAR)
    assert (car.obs_size, car.act_size, car.physical_state_size, car.episode_steps) == (2, 1, 2,
                                                                                        999)
    extend.check_env(car, CAR)


def _parity(name: str, steps: int, seed: int):
    """gymnax's own step (auto-reset) and ours on the same random actions: per step
    (obs, reward, terminated, truncated) of each, ours re-synced only at gymnax's resets."""
    env = envs_jax.make(name)
    gx, params = env.gymnax_env, env.params
    high = float(env.action_high[0])

    def run(key):
        k0, key = jax.random.split(key)
        _, gs = gx.reset(k0, params)
        ours = env.reset(k0)

        def step(carry, key):
            gs, ours = carry
            ka, ks = jax.random.split(key)
            u = jax.random.uniform(ka, (env.act_size,), minval=-1.5 * high, maxval=1.5 * high)
            _, gs, r, term, trunc, info = gx.step(ks, gs, u, params)
            ours = env.step(ours, u)
            theirs = (info["final_observation"], r, term.astype(jnp.float32),
                      trunc.astype(jnp.float32))
            mine = (ours.obs, ours.reward, ours.done * (1 - ours.info["truncation"]),
                    ours.info["truncation"])
            # after gymnax's reset, ours starts from the same state (the learners reset)
            ours = jax.lax.cond(ours.done > 0, lambda: env.reset_to(env.state_vector(gs)),
                                lambda: ours)
            return (gs, ours), (theirs, mine)

        return jax.lax.scan(step, (gs, ours), jax.random.split(key, steps))[1]

    return jax.jit(run)(jax.random.PRNGKey(seed))


@needs_gymnax
@pytest.mark.parametrize("name", [PENDULUM, CAR])
def test_steps_match_gymnax_on_random_actions(name):
    steps = 450 if name == PENDULUM else 1100  # past the time limit (200, 999) twice / once
    theirs, mine = _parity(name, steps, seed=3)
    for what, a, b in zip(("obs", "reward", "terminated", "truncated"), theirs, mine,
                          strict=True):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-6, atol=1e-6,
                                   err_msg=what)
    assert float(np.sum(mine[3])) == steps // envs_jax.make(name).episode_steps
    # the initial distribution is gymnax's reset
    env = envs_jax.make(name)
    key = jax.random.PRNGKey(5)
    np.testing.assert_array_equal(env.sample_initial_state(key),
                                  env.state_vector(env.gymnax_env.reset(key, env.params)[1]))
    np.testing.assert_array_equal(env.reset(key).obs, env.gymnax_env.reset(key, env.params)[0])


@needs_gymnax
def test_mountain_car_reaching_the_goal_terminates_and_no_linear_prior_is_built():
    car = envs_jax.make(CAR)
    s = car.step(car.reset_to(jnp.array([0.44, 0.06])), jnp.array([1.0]))
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 0.0  # terminated
    assert float(s.reward) > 99.0 and float(car.terminated(s.pipeline_state)) == 1.0
    for kind in ("lqr_from_sim", "hinf_from_sim"):
        with pytest.raises(ConfigError) as e:
            extend.make_prior(CAR, car, kind, {})
        msg = str(e.value)
        assert "\n" not in msg and "has no equilibrium worth stabilizing" in msg, msg
    zero = extend.make_prior(CAR, car, "zero", {})  # other priors still work
    np.testing.assert_array_equal(zero(s.obs), [0.0])


@needs_gymnax
def test_lqr_from_sim_balances_the_pendulum_from_near_upright_but_cannot_swing_it_up():
    env = envs_jax.make(PENDULUM)
    # H-infinity's larger gain, designed on a 60% crude model (actuator 4x too weak),
    # destabilizes the true loop; at 30% it stabilizes
    assert from_sim.synthesize(env, "hinf", check_states=2).report.closed_loop_radius > 1.0
    for kind, model_error in (("lqr", 0.6), ("hinf", 0.3)):
        d = from_sim.synthesize(env, kind, model_error=model_error, check_states=16)
        np.testing.assert_allclose(d.x_eq, [0.0, 0.0], atol=1e-4)  # upright, u* = 0
        assert d.open_loop_radius > 1.1 and d.report.closed_loop_radius < 1.0
        assert not d.report.ok  # gymnax's starts (angle uniform in [-pi, pi]) need a swing-up
        x0s = jax.random.uniform(jax.random.PRNGKey(0), (32, 2), minval=-0.3, maxval=0.3)

        def roll(x0, prior=d.prior):
            def f(s, _):
                s = env.step(s, prior(s.obs))
                return s, s.pipeline_state
            return jax.lax.scan(f, env.reset_to(x0), None, length=env.episode_steps)[1]

        xs = np.asarray(jax.jit(jax.vmap(roll))(x0s))
        assert np.all(np.abs(xs[:, -1]) < 1e-3), (kind, np.abs(xs[:, -1]).max())
    with pytest.raises(ValueError, match="does NOT stabilize the true simulator"):
        from_sim.lqr_from_sim(env, {"check_states": 16})


@needs_gymnax
def test_a_gymnax_pendulum_sweep_by_config(tmp_path):
    cfg = tmp_path / "pendulum.yaml"
    text = (ROOT / "configs" / "pendulum_gymnax_ddpg_cpu.yaml").read_text()
    small = text.replace("seeds: 6", "seeds: 1").replace("lams: [0, 1, 2, 4, 8, 16]",
                                                         "lams: [0]")
    small = (small.replace("episodes: 150", "episodes: 2").replace("chunk_episodes: 10",
                                                                    "chunk_episodes: 1")
             .replace("eval_every: 10", "eval_every: 1")
             .replace("episode_steps: 200", "episode_steps: 20").replace("[64, 64]", "[8, 8]")
             .replace("check_states: 64", "check_states: 4"))
    assert small != text
    cfg.write_text(small)
    out = tmp_path / "out"
    assert sweep_lib.main([str(cfg), "--out", str(out), "--no-progress", "--no-figures"]) == 0
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 2 and {r["env"] for r in rows} == {PENDULUM}
    returns = [float(r["episode_return"]) for r in rows]
    assert all(np.isfinite(r) and r <= 0 for r in returns)  # Pendulum's reward is <= 0
    assert all(np.isfinite(float(r["max_abs_angle"])) for r in rows)
