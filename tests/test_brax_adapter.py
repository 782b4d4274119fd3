"""brax tasks as PureEnvs (envs_jax.brax_adapter) and their simulator-synthesized priors.

Compiling a brax step takes tens of seconds on a small CPU: the rollout comparisons, the
prior checks and the sweep are marked slow.
"""

from __future__ import annotations

import csv
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from corerl_jax import sweep as sweep_lib
from corerl_jax.priors import from_sim
from envs_jax import brax_adapter

ROOT = Path(__file__).resolve().parents[1]


def test_sizes_options_and_errors():
    ip = envs_jax.make("inverted_pendulum")
    assert (ip.obs_size, ip.act_size, ip.physical_state_size, ip.episode_steps) == (4, 1, 4,
                                                                                     1000)
    dp = envs_jax.make("inverted_double_pendulum", episode_steps=200)
    assert (dp.obs_size, dp.act_size, dp.physical_state_size, dp.episode_steps) == (8, 1, 6, 200)
    np.testing.assert_array_equal(dp.action_low, [-1.0])
    with pytest.raises(ValueError, match="episode_steps must be a positive integer"):
        envs_jax.make("inverted_pendulum", episode_steps=0)
    with pytest.raises(ValueError, match="env is fixed to 'inverted_pendulum'"):
        envs_jax.make("inverted_pendulum", env="hopper")
    with pytest.raises(ValueError, match="brax: unknown env 'pendulum_x'"):
        brax_adapter.BraxEnv(env="pendulum_x")
    with pytest.raises(ValueError, match="backend must be one of"):
        envs_jax.make("inverted_pendulum", backend="warp")
    # any brax task by name through the generic class
    assert brax_adapter.BraxEnv(env="inverted_pendulum").name == "brax_inverted_pendulum"


def test_scale_physics_scales_masses_inertias_and_lengths():
    sys = envs_jax.make("inverted_double_pendulum").params
    crude = brax_adapter.scale_physics(sys, mass_error=0.5, length_error=0.2)
    np.testing.assert_allclose(crude.link.inertia.mass, 1.5 * sys.link.inertia.mass, rtol=1e-6)
    np.testing.assert_allclose(crude.link.inertia.i, 1.5 * 1.44 * sys.link.inertia.i,
                               rtol=1e-6)
    np.testing.assert_allclose(crude.link.transform.pos, 1.2 * sys.link.transform.pos,
                               rtol=1e-6)
    np.testing.assert_allclose(crude.gravity, sys.gravity)
    with pytest.raises(ValueError, match="must be > -1"):
        brax_adapter.scale_physics(sys, mass_error=-1.0)


def test_a_step_is_braxs_step_and_termination_is_not_truncation():
    env = envs_jax.make("inverted_pendulum", episode_steps=5)
    native = brax_adapter.load_brax_env("inverted_pendulum")
    key = jax.random.PRNGKey(3)
    # resets jitted: brax's, run op by op, compile some 200 tiny programs (8 s)
    s, b = jax.jit(env.reset)(key), jax.jit(native.reset)(key)
    np.testing.assert_array_equal(s.obs, b.obs)
    u = jnp.array([0.7])
    step = jax.jit(env.step)
    s1, b1 = step(s, u), jax.jit(native.step)(b, u)
    np.testing.assert_allclose(s1.obs, b1.obs, rtol=1e-6, atol=1e-7)
    assert float(s1.reward) == float(b1.reward) == 1.0
    assert float(s1.done) == 0.0
    # past brax's |angle| > 0.2: terminated (done 1, no truncation), as brax's done says
    fallen = jax.jit(env.reset_to)(jnp.array([0.0, 0.21, 0.0, 0.5]))
    f1 = step(fallen, jnp.zeros(1))
    assert float(f1.done) == 1.0 and float(f1.info["truncation"]) == 0.0
    assert float(env.terminated(f1.pipeline_state)) == 1.0
    # the time limit: done 1 with truncation 1 (bootstrapped), and the counter restarts
    late = s.replace(info={**s.info, "episode_step": jnp.int32(4)})
    l1 = step(late, jnp.zeros(1))
    assert float(l1.done) == 1.0 and float(l1.info["truncation"]) == 1.0
    assert int(l1.info["episode_step"]) == 0


@pytest.mark.slow
@pytest.mark.parametrize(("name", "model_error"), [("inverted_pendulum", 0.3),
                                                    ("inverted_double_pendulum", 0.6)])
def test_sim_prior_stabilizes_and_the_closed_loop_matches_braxs_own_rollout(name, model_error):
    env = envs_jax.make(name, episode_steps=200)
    d = from_sim.synthesize(env, "lqr", model_error=model_error)
    assert d.open_loop_radius > 1.15  # upright is unstable (1.20 and 1.19)
    assert d.report.ok, d.report.summary()
    assert d.report.n_terminated == 0 and d.report.closed_loop_radius < 0.99
    # the prior in closed loop on brax's own env (pipeline state carried, not rebuilt)
    native = brax_adapter.load_brax_env(name)

    def roll(step_fn, state):
        def f(s, _):
            s = step_fn(s, jnp.clip(d.prior(s.obs), -1.0, 1.0))
            return s, s.obs
        return jax.lax.scan(f, state, None, length=200)[1]

    key = jax.random.PRNGKey(7)
    ours = jax.jit(lambda k: roll(env.step, env.reset(k)))(key)
    theirs = jax.jit(lambda k: roll(native.step, native.reset(k)))(key)
    np.testing.assert_allclose(ours, theirs, atol=2e-4)


@pytest.mark.slow
def test_hinf_at_60_percent_error_is_refused_on_the_double_pendulum():
    env = envs_jax.make("inverted_double_pendulum", episode_steps=200)
    with pytest.raises(ValueError, match="does NOT stabilize the true simulator"):
        from_sim.hinf_from_sim(env, {"model_error": 0.6, "check_states": 16})


@pytest.mark.slow
def test_a_brax_sweep_by_config(tmp_path):
    cfg = tmp_path / "ip.yaml"
    text = (ROOT / "configs" / "inverted_pendulum_ddpg_cpu.yaml").read_text()
    text = (text.replace("seeds: 6", "seeds: 1").replace("lams: [0, 1, 2, 4, 8, 16]", "lams: [0]")
            .replace("episodes: 150", "episodes: 2").replace("chunk_episodes: 10",
                                                             "chunk_episodes: 1")
            .replace("episode_steps: 200", "episode_steps: 20").replace("[64, 64]", "[8, 8]"))
    cfg.write_text(text)
    out = tmp_path / "out"
    assert sweep_lib.main([str(cfg), "--out", str(out), "--no-progress", "--no-figures"]) == 0
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 2 and {r["env"] for r in rows} == {"inverted_pendulum"}
    # the stabilizing prior survives the whole (20-step) episode: return 20
    assert {float(r["prior_return"]) for r in rows} == {20.0}
    assert all(np.isfinite(float(r["max_abs_angle"])) for r in rows)
