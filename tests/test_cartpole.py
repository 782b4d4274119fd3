"""The cartpole against an independent NumPy port of gym's equations, and its contract."""

import contextlib
import io

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from envs_jax import cartpole


def gym_step_numpy(s, force, g=9.8, mc=1.0, mp=0.1, l=0.5, fmax=10.0, tau=0.02):
    """gym CartPole-v1's `step` (euler) with a continuous, saturated force, float64."""
    x, x_dot, th, th_dot = s
    f = min(max(force, -fmax), fmax)
    total = mc + mp
    pml = mp * l
    temp = (f + pml * th_dot**2 * np.sin(th)) / total
    den = l * (4.0 / 3.0 - mp * np.cos(th) ** 2 / total)
    th_acc = (g * np.sin(th) - np.cos(th) * temp) / den
    x_acc = temp - pml * th_acc * np.cos(th) / total
    return np.array(
        [x + tau * x_dot, x_dot + tau * x_acc, th + tau * th_dot, th_dot + tau * th_acc]
    )


def test_dynamics_match_numpy_reference_float64_including_saturation():
    rng = np.random.default_rng(0)
    states = rng.uniform([-2, -3, -1.2, -4], [2, 3, 1.2, 4], size=(200, 4))
    forces = rng.uniform(-30, 30, size=200)  # a third of them saturate
    with jax.enable_x64(True):
        step = jax.jit(jax.vmap(cartpole.dynamics, in_axes=(None, 0, 0)))
        got = np.asarray(step(cartpole.Params(), jnp.asarray(states), jnp.asarray(forces)[:, None]))
    want = np.stack([gym_step_numpy(s, f) for s, f in zip(states, forces, strict=True)])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    # saturation really happens: +30 N acts like +10 N, not like +30 N
    with jax.enable_x64(True):
        s = jnp.asarray(states[0])
        np.testing.assert_allclose(cartpole.dynamics(cartpole.Params(), s, jnp.array([30.0])),
                                   cartpole.dynamics(cartpole.Params(), s, jnp.array([10.0])))
        assert not np.allclose(cartpole.dynamics(cartpole.Params(), s, jnp.array([9.0])),
                               cartpole.dynamics(cartpole.Params(), s, jnp.array([10.0])))


def test_dynamics_with_other_params_match_reference():
    s = np.array([0.1, -0.2, 0.3, 0.4])
    p = cartpole.make_params(masspole=0.3, length=0.7, masscart=2.0, gravity=9.0)
    with jax.enable_x64(True):
        got = np.asarray(cartpole.dynamics(p, jnp.asarray(s), jnp.array([2.5])))
    np.testing.assert_allclose(got, gym_step_numpy(s, 2.5, g=9.0, mc=2.0, mp=0.3, l=0.7),
                               rtol=1e-12)


def test_reward_is_paper_formula():
    x = jnp.array([0.5, 9.0, -0.2, 7.0])
    assert float(cartpole.reward(x)) == pytest.approx(-100 * 0.2 - 2 * 0.25, rel=1e-6)


def test_episode_is_100_steps_with_truncation_not_termination():
    env = envs_jax.make("cartpole")
    s = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    dones = []
    for _ in range(cartpole.EPISODE_STEPS):
        # a large force tips the pole far past any gym angle limit: still no termination
        s = step(s, jnp.array([10.0]))
        dones.append(float(s.done))
        if len(dones) < cartpole.EPISODE_STEPS:
            assert float(s.info["truncation"]) == 0.0
    assert dones[:-1] == [0.0] * (cartpole.EPISODE_STEPS - 1)
    assert dones[-1] == 1.0 and float(s.info["truncation"]) == 1.0
    assert int(s.info["episode_step"]) == 0  # restarts on the step that ends the episode
    assert abs(float(s.obs[2])) > 0.21  # beyond gym's 12 degree termination angle


def test_reset_to_state_and_reward_on_next_state():
    env = envs_jax.make("cartpole")
    x0 = jnp.array([0.1, 0.0, 0.2, 0.0])
    s = env.reset_to(x0)
    np.testing.assert_array_equal(s.obs, x0)
    s1 = env.step(s, jnp.array([1.0]))
    np.testing.assert_allclose(s1.obs, gym_step_numpy(np.asarray(x0, np.float64), 1.0), rtol=1e-5)
    assert float(s1.reward) == pytest.approx(float(cartpole.reward(s1.obs)))


def test_initial_distribution_bounds():
    x0 = jax.vmap(cartpole.sample_initial_state)(jax.random.split(jax.random.PRNGKey(1), 4000))
    x0 = np.asarray(x0)
    assert np.all(np.abs(x0[:, [0, 1, 3]]) <= 0.01) and np.all(np.abs(x0[:, 2]) <= 0.5)
    assert x0[:, 2].min() < -0.45 and x0[:, 2].max() > 0.45  # covers the whole range
    assert np.std(x0[:, 2]) == pytest.approx(1 / np.sqrt(12), rel=0.05)


def test_linearize_matches_hand_derived_model():
    p = cartpole.Params()
    g, mc, mp, l, tau = p.gravity, p.masscart, p.masspole, p.length, p.tau
    M = mc + mp
    den = 4.0 / 3.0 - mp / M
    a_tt = g / (l * den)  # d theta_acc / d theta
    a_xt = -mp * g / (M * den)  # d x_acc / d theta
    b_t = -1.0 / (M * l * den)
    b_x = (1.0 + mp / (M * den)) / M
    A = np.eye(4) + tau * np.array([[0, 1, 0, 0], [0, 0, a_xt, 0], [0, 0, 0, 1], [0, 0, a_tt, 0]])
    B = tau * np.array([[0.0], [b_x], [0.0], [b_t]])
    with jax.enable_x64(True):
        A_j, B_j = cartpole.linearize(p)
    np.testing.assert_allclose(np.asarray(A_j), A, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.asarray(B_j), B, rtol=1e-12, atol=1e-14)


def test_vmap_over_params_equals_loop():
    params = [cartpole.make_params(masspole=m, length=l)
              for m, l in [(0.1, 0.5), (0.3, 0.2), (1.0, 1.0)]]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *params)
    x = jnp.array([0.1, 0.2, 0.3, -0.4])
    u = jnp.array([3.0])

    def env_step(p, x, u):
        env = cartpole.CartPoleEnv(params=p)
        return env.step(env.reset_to(x), u).obs

    batched = jax.vmap(env_step, in_axes=(0, None, None))(stacked, x, u)
    for i, p in enumerate(params):
        np.testing.assert_allclose(batched[i], env_step(p, x, u), rtol=1e-6)
    assert not np.allclose(batched[0], batched[1])


def test_bad_input_errors_name_the_field():
    with pytest.raises(ValueError, match="unknown env 'cartpol'"):
        envs_jax.make("cartpol")
    with pytest.raises(ValueError, match="polemass"):
        envs_jax.make("cartpole", polemass=0.2)
    with pytest.raises(ValueError, match=r"'length'.*> 0"):
        envs_jax.make("cartpole", length=-1.0)
    with pytest.raises(ValueError, match=r"'tau'.*finite"):
        envs_jax.make("cartpole", tau=float("nan"))
    env = envs_jax.make("cartpole")
    s = env.reset(jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"action must have shape \(1,\)"):
        env.step(s, jnp.array([1.0, 2.0]))
    with pytest.raises(ValueError, match=r"initial state must have shape \(4,\)"):
        env.reset_to(jnp.zeros(3))


def test_brax_registration_and_training_wrappers():
    with contextlib.redirect_stdout(io.StringIO()):
        from brax import envs as brax_envs
    envs_jax.register_with_brax()  # explicit: importing envs_jax imports no brax
    env = brax_envs.get_environment("corerl_cartpole", masspole=0.2)
    assert isinstance(env, cartpole.CartPoleEnv) and env.params.masspole == 0.2
    assert env.observation_size == 4 and env.action_size == 1
    # brax's own training wrappers (vmap + episode + autoreset) run our env
    wrapped = brax_envs.training.wrap(env, episode_length=100, action_repeat=1)
    s = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), 3))
    s = jax.jit(wrapped.step)(s, jnp.zeros((3, 1)))
    assert s.obs.shape == (3, 4) and s.reward.shape == (3,)
    # an episode under brax's EpisodeWrapper lasts exactly 100 steps (a shared step
    # counter once made both wrappers count each step: episodes ended after 50)
    step = jax.jit(wrapped.step)
    dones = []
    for _ in range(250):
        s = step(s, jnp.zeros((3, 1)))
        dones.append(float(s.done[0]))
    # the first step above was step 1 of 100; autoreset episodes last 100 steps too
    assert [i for i, d in enumerate(dones) if d] == [98, 198]
