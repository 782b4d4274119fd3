"""The car-following env (reward, dynamics, push, follower, contract) and its priors."""

import contextlib
import io

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.io

import envs_jax
from corerl_jax.learners import hparams
from corerl_jax.learners.ddpg import DDPG, DDPGConfig
from corerl_jax.priors import car_following as car_priors
from envs_jax import car_data as cd
from envs_jax import car_following as cf

DT = 0.1
dynamics = jax.jit(cf.dynamics)  # params as an argument: one compile for every test


def constant_chain(headways=(20.0, 20.0, 20.0, 20.0), speed=10.0, n=1):
    """``n`` identical episodes ``[n, 100, 15]``: five cars at one speed, fixed headways."""
    t = np.arange(100) * DT
    x_front = np.concatenate([[0.0], -np.cumsum(headways)])  # [5], car 1 first
    ep = np.zeros((100, 15))
    for c in range(5):
        ep[:, cd.column(c + 1, "x")] = x_front[c] + speed * t
        ep[:, cd.column(c + 1, "v")] = speed
    return np.repeat(ep[None], n, axis=0)


def state(t=0, x4=0.0, v4=10.0, a4=0.0, x5=-20.0, v5=10.0, a5=0.0, seed=0, ep=0):
    return jnp.array([ep, t, x4, v4, a4, x5, v5, a5, seed], jnp.float32)


@pytest.fixture(scope="module")
def chain_params():
    """Car 4 at 0, car 3 at +20 m, car 5 at -20 m at t = 0 (car 4's frame), 10 m/s."""
    return cf.make_params(cd.check_episodes(constant_chain(), "test"), random_push=False)


@pytest.fixture(scope="module")
def env():
    """The default env: 1920 generated episodes."""
    return envs_jax.make("car_following")


@pytest.fixture(scope="module")
def small_env(env):
    """The same task on 64 of those episodes (smaller constants: quicker compiles)."""
    return cf.CarFollowingEnv(params=env.params.replace(episodes=env.params.episodes[:64]))


# --- reward: each branch of appendix E ---------------------------------------------------
def _reward_at(params, x4, v4, a4, x5):
    """Reward of a hand-made new state at t = 0 (car 3 at +20 m)."""
    return float(cf.reward(params, state(x4=x4, v4=v4, a4=a4, x5=x5)))


def test_reward_fuel_term_only_when_accelerating(chain_params):
    # headways 20 and 20: no proximity terms
    assert _reward_at(chain_params, 0.0, 10.0, 1.5, -20.0) == pytest.approx(-15.0)
    assert _reward_at(chain_params, 0.0, -4.0, 2.0, -20.0) == pytest.approx(-8.0)  # |v|
    assert _reward_at(chain_params, 0.0, 10.0, -3.0, -20.0) == 0.0  # braking is free
    assert _reward_at(chain_params, 0.0, 10.0, 0.0, -20.0) == 0.0


def test_reward_near_and_collision_penalties_front_and_back(chain_params):
    # front headway 20 - x4; back headway x4 - x5
    assert _reward_at(chain_params, 15.0, 0.0, 0.0, -20.0) == pytest.approx(-100 / 5)
    assert _reward_at(chain_params, 0.0, 0.0, 0.0, -8.0) == pytest.approx(-100 / 8)
    assert _reward_at(chain_params, 12.0, 0.0, 0.0, 4.0) == pytest.approx(-2 * 100 / 8)
    # exactly 10 m: no penalty (strict <), exactly 2 m: near penalty, no collision
    assert _reward_at(chain_params, 10.0, 0.0, 0.0, -20.0) == 0.0
    assert _reward_at(chain_params, 18.0, 0.0, 0.0, -20.0) == pytest.approx(-50.0)
    # collisions: < 2 m costs 50 on top of 100/|h|
    assert _reward_at(chain_params, 18.5, 0.0, 0.0, -20.0) == pytest.approx(-50 - 100 / 1.5)
    assert _reward_at(chain_params, 0.0, 0.0, 0.0, -1.0) == pytest.approx(-50 - 100.0)
    # overtaken (negative headway): the original's |100 / h|
    assert _reward_at(chain_params, 23.0, 0.0, 0.0, -20.0) == pytest.approx(-50 - 100 / 3)
    # zero headway: |h| floored at 1 cm instead of dividing by 0
    assert _reward_at(chain_params, 20.0, 0.0, 0.0, -20.0) == pytest.approx(-50 - 1e4)
    # all terms at once: fuel + front collision + back near
    r = _reward_at(chain_params, 19.0, 5.0, 2.0, 13.0)
    assert r == pytest.approx(-10.0 - 50 - 100 / 1.0 - 100 / 6.0, rel=1e-5)


def test_step_stats_count_collisions_and_fuel(chain_params):
    s = cf.step_stats(chain_params, state(x4=19.0, v4=5.0, a4=2.0, x5=17.5))
    assert float(s["collisions"]) == 2.0  # front 1 m and back 1.5 m
    assert float(s["min_front_headway"]) == pytest.approx(1.0)
    assert float(s["min_back_headway"]) == pytest.approx(1.5)
    assert float(s["fuel"]) == pytest.approx(10.0)
    assert set(s) == set(cf.CarFollowingEnv.step_stat_reductions)


# --- observation and dynamics --------------------------------------------------------------
def test_observation_is_headways_relative_to_the_car_in_front(chain_params):
    obs = cf.observe(chain_params, state(x4=1.0, v4=9.0, x5=-15.0, v5=11.0))
    np.testing.assert_allclose(obs, [20.0, 10.0, 19.0, 9.0, 16.0, 11.0], atol=1e-5)


def numpy_step(episode, x, u, push_normals, *, reactive=False, push_on=True):
    """Independent float64 re-derivation of one step of the original's car_dat.py.

    ``episode [100, 15]``; ``x = [ep, t, x4, v4, a4, x5, v5, a5, seed]``; ``push_normals``
    the two standard normals of this step (the env's ``fold_in(PRNGKey(seed), t)``).
    """
    t = int(x[1])
    row_next = episode[t + 1]
    x4, v4, x5, v5 = x[2], x[3], x[5], x[6]
    if reactive:
        frac = min(max((x4 - x5 - 5.0) / 30.0, 0.0), 1.0)
        a5 = 0.6 * (15.0 * (1 - np.cos(np.pi * frac)) - v5) + 0.9 * (v4 - v5)
        a5 = min(max(a5, -8.0), 2.5)
        v5n = max(v5 + a5 * DT, 0.0)
        car5 = [x5 + v5 * DT, v5n, (v5n - v5) / DT]
    else:
        car5 = list(row_next[12:15])
    a = u
    if push_on and row_next[6] - x4 <= 6.0:
        a -= 2.0 + push_normals[0]
    if push_on and x4 - car5[0] <= 6.0:
        a += 2.0 + push_normals[1]
    a = min(max(a, -7.0), 3.0)
    return np.array([x[0], t + 1, x4 + v4 * DT, v4 + a * DT, a, *car5, x[8]])


def _push_normals(x):
    key = jax.random.fold_in(jax.random.PRNGKey(int(x[8])), int(x[1]))
    return np.asarray(jax.random.normal(key, (2,)), np.float64)


@pytest.mark.parametrize("follower", ["replay", "reactive"])
def test_dynamics_match_numpy_rederivation(small_env, follower):
    p = small_env.params.replace(reactive_follower=float(follower == "reactive"))
    step = jax.jit(lambda x, u: cf.dynamics(p, x, u))
    rng = np.random.default_rng(0)
    pushed = 0
    for k in range(6):
        x = cf.sample_initial_state(p, jax.random.PRNGKey(k))
        # start car 4 close behind car 3 on some episodes so that the push happens
        if k % 2:
            row0 = p.episodes[int(x[0]), 0]
            x = x.at[cf.S_X4].set(row0[cd.column(3, "x")] - 4.0)
        episode = np.asarray(p.episodes[int(x[0])], np.float64)
        xn = np.asarray(x, np.float64)
        for _ in range(10):
            u = float(rng.uniform(-9.0, 5.0))  # some actions saturate
            want = numpy_step(episode, xn, u, _push_normals(xn),
                              reactive=follower == "reactive")
            got = np.asarray(step(jnp.asarray(xn, jnp.float32), jnp.array([u])), np.float64)
            np.testing.assert_allclose(got, want, rtol=1e-5, atol=2e-4)
            pushed += float(episode[int(xn[1]) + 1, 6] - xn[2]) <= 6.0
            xn = want
    assert pushed > 5  # the push branch was exercised


def test_random_push_off_and_on(chain_params):
    close = state(x4=16.0, x5=-20.0, seed=7)  # front headway 4 m <= 6 m: pushed back
    far = state(x4=0.0, x5=-20.0, seed=7)
    u = jnp.array([1.0])
    p_off = chain_params
    p_on = chain_params.replace(random_push=1.0)
    assert float(dynamics(p_off, close, u)[cf.S_A4]) == pytest.approx(1.0)
    a_on = float(dynamics(p_on, close, u)[cf.S_A4])
    z = _push_normals(np.asarray(close))
    assert a_on == pytest.approx(1.0 - (2.0 + z[0]), abs=1e-5)
    assert float(dynamics(p_on, far, u)[cf.S_A4]) == pytest.approx(1.0)  # far: no push
    # the push is a function of (seed, t): same state -> same push, other seeds differ
    assert float(dynamics(p_on, close, u)[cf.S_A4]) == a_on
    others = [float(dynamics(p_on, close.at[cf.S_SEED].set(s), u)[cf.S_A4])
              for s in range(1, 6)]
    assert len({*others, a_on}) == 6
    # pushes over many seeds: mean 2, std 1 (the original's np.random.normal(2.0))
    pushes = jax.vmap(lambda s: cf.dynamics(p_on, close.at[cf.S_SEED].set(s), u)[cf.S_A4])(
        jnp.arange(4000.0))
    pushes = 1.0 - np.asarray(pushes)
    pushes = pushes[(pushes > -1.9) & (pushes < 7.9)]  # not saturated
    assert abs(pushes.mean() - 2.0) < 0.1 and abs(pushes.std() - 1.0) < 0.1
    # back headway <= 6 pushes forward
    behind = state(x4=-14.0, x5=-20.0, seed=7)  # replayed car 5 at -19 m next: 5 m
    assert float(dynamics(p_on, behind, u)[cf.S_A4]) == pytest.approx(
        min(1.0 + 2.0 + z[1], 3.0), abs=1e-5)


def test_replay_and_reactive_follower(small_env):
    """Replay: car 5 is its recording whatever car 4 does; reactive: it reacts to car 4."""
    p_replay = small_env.params.replace(random_push=0.0)
    p_react = p_replay.replace(reactive_follower=1.0)
    x0 = cf.sample_initial_state(p_replay, jax.random.PRNGKey(3))
    ep = np.asarray(p_replay.episodes[int(x0[0])])

    def roll(p, accel):
        def body(x, _):
            x = cf.dynamics(p, x, jnp.array([accel]))
            return x, x

        return np.asarray(jax.lax.scan(body, x0, None, length=30)[1])

    brake_replay, brake_react = roll(p_replay, -7.0), roll(p_react, -7.0)
    np.testing.assert_allclose(brake_replay[:, cf.S_X5], ep[1:31, cd.column(5, "x")], atol=1e-4)
    np.testing.assert_allclose(brake_replay[:, cf.S_V5], ep[1:31, cd.column(5, "v")], atol=1e-4)
    # reactive car 5 starts from the recorded state, then brakes behind the braking car 4
    assert not np.allclose(brake_react[:, cf.S_V5], brake_replay[:, cf.S_V5])
    assert brake_react[-1, cf.S_V5] < ep[0, cd.column(5, "v")] - 3.0
    assert np.all(np.diff(brake_react[5:, cf.S_V5]) <= 1e-4)  # slowing down
    assert np.all(brake_react[:, cf.S_V5] >= 0.0)
    # ... and speeds up behind an accelerating car 4 compared with a braking one
    assert roll(p_react, 3.0)[-1, cf.S_V5] > brake_react[-1, cf.S_V5] + 3.0


def test_replaying_recorded_accelerations_reproduces_car4():
    """With the noise-free generated data, car 4 driven by its own recorded accelerations
    follows its recording: the env's Euler step is the generator's (x first, old v)."""
    s = cd.GeneratorSettings(n_platoons=1, duration_s=20.0, noise_x=0.0, noise_v=0.0,
                             noise_a=0.0)
    _, clean = cd.generate_episodes(jax.random.PRNGKey(5), s, with_clean=True)
    p = cf.make_params(cd.check_episodes(clean, "clean"), random_push=False)

    @jax.jit
    def replay(ep):  # ep: int32 scalar
        row0 = p.episodes[ep, 0]
        x = state(x4=row0[9], v4=row0[10], x5=row0[12], v5=row0[13], ep=ep)

        def body(x, a):
            x = cf.dynamics(p, x, a[None])
            return x, x[jnp.array([cf.S_X4, cf.S_V4])]

        return jax.lax.scan(body, x, p.episodes[ep, :99, cd.column(4, "a")])[1]

    xv = jax.vmap(replay)(jnp.arange(len(clean)))  # [N, 99, 2]
    np.testing.assert_allclose(xv, p.episodes[:, 1:, 9:11], atol=2e-3)


# --- the env contract ------------------------------------------------------------------------
def test_episode_contract(env):
    assert env.observation_size == 6 and env.action_size == 1
    assert env.physical_state_size == 9 and env.episode_steps == 99
    np.testing.assert_array_equal(env.action_low, [-7.0]) and np.testing.assert_array_equal(
        env.action_high, [3.0])
    s = env.reset(jax.random.PRNGKey(0))
    x0 = np.asarray(s.pipeline_state)
    row = np.asarray(env.params.episodes[int(x0[0]), 0])
    np.testing.assert_allclose(s.obs, [row[3] - row[6], row[7], row[6] - row[9], row[10],
                                       row[9] - row[12], row[13]], atol=1e-5)
    step = jax.jit(env.step)
    for k in range(env.episode_steps):
        s = step(s, jnp.array([0.0]))
        assert float(s.done) == (k == env.episode_steps - 1)
    assert float(s.info["truncation"]) == 1.0 and int(s.pipeline_state[1]) == 99


def test_initial_states_cover_the_data(env):
    x0 = np.asarray(jax.jit(jax.vmap(env.sample_initial_state))(
        jax.random.split(jax.random.PRNGKey(1), 3000)))
    assert np.all(x0[:, 1] == 0)
    assert x0[:, 0].min() >= 0 and x0[:, 0].max() <= env.n_data_episodes - 1
    assert len(np.unique(x0[:, 0])) > 1000
    np.testing.assert_array_equal(x0[:, [0, 8]], np.round(x0[:, [0, 8]]))  # exact integers
    np.testing.assert_array_equal(x0[:, 2], 0.0)  # car 4 starts at the origin


def test_vmapped_steps_equal_single_steps(small_env):
    env = small_env
    keys = jax.random.split(jax.random.PRNGKey(2), 16)
    states = jax.jit(jax.vmap(env.reset))(keys)
    actions = jax.random.uniform(jax.random.PRNGKey(3), (16, 1), minval=-8.0, maxval=4.0)
    batched = jax.jit(jax.vmap(env.step))(states, actions)
    single_step = jax.jit(env.step)
    for i in range(16):
        single = single_step(jax.tree.map(lambda a: a[i], states), actions[i])
        np.testing.assert_allclose(batched.pipeline_state[i], single.pipeline_state, rtol=1e-6)
        np.testing.assert_allclose(batched.obs[i], single.obs, rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(batched.reward[i], single.reward, rtol=1e-5)


def test_options_and_errors_name_the_option(tmp_path):
    with pytest.raises(ValueError, match=r"follower: expected one of \['reactive', 'replay'\]"):
        envs_jax.make("car_following", follower="idm")
    with pytest.raises(ValueError, match="random_push: expected true or false"):
        envs_jax.make("car_following", random_push="yes")
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['dtt'\]"):
        envs_jax.make("car_following", dtt=0.1)
    with pytest.raises(ValueError, match=r"'near_headway' must be finite and > 0"):
        envs_jax.make("car_following", near_headway=-1.0)
    with pytest.raises(ValueError, match=r"car_following: data: expected one of"):
        envs_jax.make("car_following", data="csv:x")
    with pytest.raises(ValueError, match="data_seed"):
        envs_jax.make("car_following", data_seed=-1)
    p = cf.make_params(constant_chain(), follower="reactive", random_push=False,
                       near_penalty=50.0)
    assert (p.reactive_follower, p.random_push, p.near_penalty) == (1.0, 0.0, 50.0)
    assert "car_following" in envs_jax.names()
    with contextlib.redirect_stdout(io.StringIO()):
        from brax import envs as brax_envs
    envs_jax.register_with_brax()  # explicit: importing envs_jax imports no brax
    scipy.io.savemat(tmp_path / "three.mat", {"car_dat": constant_chain(n=3)})
    via_brax = brax_envs.get_environment("corerl_car_following",
                                         data=f"mat:{tmp_path / 'three.mat'}")
    assert isinstance(via_brax, cf.CarFollowingEnv) and via_brax.n_data_episodes == 3


# --- priors ------------------------------------------------------------------------------------
def _obs(front=20.0, back=20.0, v3=10.0, v4=10.0, v5=10.0):
    return jnp.array([20.0, v3, front, v4, back, v5])


def test_bang_bang_prior_branches():
    bb = car_priors.make_car_prior("bang_bang")
    assert float(bb(_obs(front=25.0, back=15.0))[0]) == 2.5  # ds = 10 > 0
    assert float(bb(_obs(front=15.0, back=25.0))[0]) == -5.0  # ds < 0
    assert float(bb(_obs())[0]) == 0.0  # balanced: exactly 0
    # velocities: dv = (v3 - v4) - (v4 - v5) = 2 at ds = 0
    assert float(bb(_obs(v3=12.0))[0]) == 2.5
    assert float(bb(_obs(v5=7.0))[0]) == -5.0
    # Kp ds + Kd dv = 0.4 * (-2.5) + 0.5 * 2 = 0 exactly: 0
    assert float(bb(_obs(front=18.75, back=21.25, v3=12.0))[0]) == 0.0
    assert bb(_obs()).shape == (1,)


def test_pd_prior_is_the_saturated_signal():
    pd = car_priors.make_car_prior("pd", gain=2.0)
    # g = 0.4 * 1 + 0.5 * 0.5 = 0.65 -> 1.3
    assert float(pd(_obs(front=20.5, back=19.5, v3=10.5))[0]) == pytest.approx(1.3)
    assert float(pd(_obs(front=40.0))[0]) == pytest.approx(2.5)  # saturated high
    assert float(pd(_obs(back=40.0))[0]) == pytest.approx(-5.0)  # saturated low
    assert float(pd(_obs())[0]) == 0.0


def test_priors_are_jit_and_vmap_arguments():
    obs = jax.random.uniform(jax.random.PRNGKey(0), (32, 6), minval=0.0, maxval=30.0)
    for kind in car_priors.KINDS:
        prior = car_priors.make_car_prior(kind)
        u = jax.jit(jax.vmap(lambda p, o: p(o), in_axes=(None, 0)))(prior, obs)
        assert u.shape == (32, 1)
        np.testing.assert_allclose(u[3], prior(obs[3]))
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *[car_priors.make_car_prior("pd", gain=g)
                                                      for g in (0.5, 1.0, 2.0)])
    u = jax.vmap(lambda p: p(obs[0]))(stacked)
    assert u.shape == (3, 1) and len(set(np.asarray(u).ravel().tolist())) == 3


def test_make_car_prior_errors():
    with pytest.raises(ValueError, match=r"prior.kind: expected one of \['bang_bang', 'pd'\]"):
        car_priors.make_car_prior("hinf")
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['gain'\] for kind 'bang_bang'"):
        car_priors.make_car_prior("bang_bang", gain=2.0)
    with pytest.raises(ValueError, match=r"prior.options.gain: expected a value > 0"):
        car_priors.make_car_prior("pd", gain=0.0)
    with pytest.raises(ValueError, match=r"prior.options.kp: expected a number"):
        car_priors.make_car_prior("pd", kp="fast")
    with pytest.raises(ValueError, match="accel_low < 0 < accel_high"):
        car_priors.make_car_prior("bang_bang", accel_low=1.0)
    with pytest.raises(ValueError, match=r"obs must have shape \(6,\)"):
        car_priors.make_car_prior("pd")(jnp.zeros(4))


def test_priors_on_generated_data(env):
    """The smooth PD prior spends less fuel and earns more than the bang-bang; neither
    crashes often on human traffic (the numbers are in docs/car_following.md)."""
    keys = jax.random.split(jax.random.PRNGKey(0), 128)
    res = {k: car_priors.evaluate_prior(env, car_priors.make_car_prior(k), keys)
           for k in car_priors.KINDS}
    bb, pd = res["bang_bang"], res["pd"]
    assert float(pd["return"].mean()) > float(bb["return"].mean()) + 500.0
    assert float(pd["fuel"].mean()) < 0.5 * float(bb["fuel"].mean())
    for r in res.values():
        assert float(r["collisions"].mean()) < 0.1
        assert np.all(np.isfinite(np.asarray(r["return"])))


# --- learner -------------------------------------------------------------------------------------
def test_tiny_ddpg_trains_on_car_following(small_env):
    agent = DDPG(small_env, DDPGConfig.create(hidden=(8, 8), buffer_size=1000, batch_size=16),
                 eval_every=0, n_probe_states=4)
    hp = hparams(agent.config, lam=5.0, adaptive=0.0, lam_max=7.0, lam_c=0.2, lam_warmup=6.0,
                 warmup_episodes=1.0, actor_lr=1e-4, critic_lr=1e-3, gamma=0.99,
                 tau=0.001, noise_sigma=0.3, noise_theta=0.15, noise_dt=0.01)
    prior = car_priors.make_car_prior("bang_bang")
    _, m = jax.jit(agent.train, static_argnums=3)(jax.random.PRNGKey(0), hp, prior, 2)
    for name in ("episode_return", "prior_return", "collisions", "prior_collisions", "fuel",
                 "prior_fuel", "min_front_headway", "prior_min_back_headway",
                 "max_abs_gap_imbalance", "critic_loss"):
        assert m[name].shape == (2,) and np.all(np.isfinite(np.asarray(m[name]))), name
    assert np.all(np.asarray(m["collisions"]) >= 0)


def test_the_sweep_reads_the_episodes_as_an_input_with_the_same_results(small_env):
    """The recorded episodes are an input of the sweep's chunk program, not a literal baked
    into it (megabytes of literal slow XLA's compile), and the env computes the same."""
    from corerl_jax import sweep

    agent = DDPG(small_env, DDPGConfig.create(hidden=(8, 8), buffer_size=500, batch_size=16),
                 eval_every=0, n_probe_states=2)
    hp = hparams(agent.config, lam=5.0, adaptive=0.0, lam_max=7.0, lam_c=0.2, lam_warmup=6.0,
                 warmup_episodes=1.0, actor_lr=1e-4, critic_lr=1e-3, gamma=0.99,
                 tau=0.001, noise_sigma=0.3, noise_theta=0.15, noise_dt=0.01)
    hp = jax.tree.map(lambda x: jnp.asarray(x)[None], hp)
    prior = car_priors.make_car_prior("bang_bang")
    prog = sweep.compile_sweep(agent, 1)
    assert set(prog.env_data) == {"episodes"}
    state = jax.eval_shape(prog.init, np.uint32(0), np.zeros(1, np.int32), hp)
    args = (hp, prior, np.arange(2, dtype=np.int32), np.int32(2))
    baked = jax.jit(jax.vmap(agent.run_chunk, in_axes=(0, 0, None, None, None)))
    text = prog.chunk.lower(state, *args, prog.env_data).as_text()
    # the baked program carries them as a hex literal, two characters a byte
    assert len(baked.lower(state, *args).as_text()) - len(text) > small_env.params.episodes.nbytes
    # an env reading its episodes as an input steps exactly as the one holding them
    es = small_env.reset(jax.random.PRNGKey(3))

    def rollout(env, es):
        def step(es, u):
            es = env.step(es, u)
            return es, (es.obs, es.reward)
        return jax.lax.scan(step, es, jnp.linspace(-3.0, 2.0, 40)[:, None])[1]

    want = jax.jit(lambda es: rollout(small_env, es))(es)
    got = jax.jit(lambda d, es: rollout(small_env.with_data(d), es))(small_env.data(), es)
    jax.tree.map(np.testing.assert_array_equal, got, want)
    with pytest.raises(ValueError, match="episodes"):
        small_env.with_data({})
