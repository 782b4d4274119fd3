"""DDPG learner: vmap consistency, mixing in the executed action, target updates, learning."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from corerl_jax import config as config_lib
from corerl_jax import grid as grid_lib
from corerl_jax.learners import hparams, replay
from corerl_jax.learners.ddpg import DDPG, DDPGConfig
from corerl_jax.priors.cartpole import cartpole_prior

HP = {"lam": 4.0, "adaptive": 0.0, "lam_max": 15.0, "lam_c": 0.3, "lam_warmup": 10.0,
      "warmup_episodes": 1.0, "actor_lr": 1e-3, "critic_lr": 1e-3, "gamma": 0.99, "tau": 0.01,
      "noise_sigma": 0.3, "noise_theta": 0.15, "noise_dt": 0.01}


@pytest.fixture(scope="module")
def setup():
    env = envs_jax.make("cartpole")
    # the struct of tests/configs/tiny.yaml: its grid and the single runs share one program
    agent = DDPG(env, config_lib.load("tests/configs/tiny.yaml").learner, eval_every=2)
    return env, agent, cartpole_prior("hinf")


def make_hparams(**values):
    """One run's traced values on the tiny config's struct (static sizes as the agent's)."""
    return hparams(config_lib.load("tests/configs/tiny.yaml").learner, **values)


N_EP = 2  # every test trains this many episodes, so the jitted single run compiles once


@pytest.fixture(scope="module")
def single_train(setup):
    _, agent, _ = setup
    return jax.jit(agent.train, static_argnums=3)


def test_grid_element_equals_single_unvmapped_run(setup, single_train):
    _env, agent, prior = setup
    cfg = config_lib.load("tests/configs/tiny.yaml")
    vs = grid_lib.variants(cfg)  # lam=0, lam=4, adaptive
    S = cfg.sweep.seeds
    hp = grid_lib.hparams(cfg, vs)
    keys = grid_lib.keys(cfg, len(vs))
    n_ep = N_EP
    train = jax.jit(jax.vmap(agent.train, in_axes=(0, 0, None, None)), static_argnums=3)
    _, grid_metrics = train(keys, hp, prior, n_ep)
    single = single_train
    for v in range(len(vs)):
        for s in range(S):
            g = v * S + s
            hp_g = jax.tree.map(lambda x, g=g: x[g], hp)
            _, m = single(keys[g], hp_g, prior, n_ep)
            for name in ("episode_return", "prior_return", "lam_mean", "max_abs_theta"):
                np.testing.assert_allclose(grid_metrics[name][g], m[name], rtol=2e-3, atol=1e-3,
                                           err_msg=f"{vs[v].name} seed {s} {name}")
    # paired design: same seed index => same initial states => same prior returns
    pr = np.asarray(grid_metrics["prior_return"]).reshape(len(vs), S, n_ep)
    np.testing.assert_allclose(pr[0], pr[1], rtol=1e-6)
    assert not np.allclose(pr[0, 0], pr[0, 1])
    # variants differ (lambda is traced, not closed over)
    ret = np.asarray(grid_metrics["episode_return"]).reshape(len(vs), S, n_ep)
    assert not np.allclose(ret[0], ret[1])
    lam_mean = np.asarray(grid_metrics["lam_mean"]).reshape(len(vs), S, n_ep)
    np.testing.assert_allclose(lam_mean[1], 4.0, rtol=1e-6)
    np.testing.assert_allclose(lam_mean[0], 0.0)


def _buffer_after_training(train, prior, **hp_overrides):
    hp = make_hparams(**{**HP, **hp_overrides})
    ts, _ = train(jax.random.PRNGKey(3), hp, prior, N_EP)
    n = int(ts.buffer.size)
    return jax.tree.map(lambda x: np.asarray(x[:n]), ts.buffer.data)


def test_huge_lambda_executes_the_prior_and_zero_lambda_the_rl_action(setup, single_train):
    env, _, prior = setup
    data = _buffer_after_training(single_train, prior, lam=1e9)
    assert data.reward.shape[0] == N_EP * env.episode_steps
    np.testing.assert_allclose(data.action, np.clip(data.u_prior, -10, 10), atol=1e-5)
    assert not np.allclose(data.u_rl, data.u_prior)
    # the stored prior action is the prior evaluated on the stored observation
    np.testing.assert_allclose(data.u_prior, jax.vmap(prior)(data.obs), rtol=1e-5, atol=1e-5)
    data0 = _buffer_after_training(single_train, prior, lam=0.0)
    np.testing.assert_allclose(data0.action, np.clip(data0.u_rl, -10, 10), atol=1e-6)
    # executed = clip(u_rl/(1+lam) + lam/(1+lam) u_prior) for an intermediate lambda
    d4 = _buffer_after_training(single_train, prior, lam=4.0)
    np.testing.assert_allclose(d4.action, np.clip(d4.u_rl / 5 + 0.8 * d4.u_prior, -10, 10),
                               rtol=1e-5, atol=1e-5)


def test_adaptive_lambda_uses_warmup_constant_then_td_rule(setup, single_train):
    _, _, prior = setup
    hp = make_hparams(**{**HP, "adaptive": 1.0, "warmup_episodes": 1.0, "lam_warmup": 7.0})
    _, m = single_train(jax.random.PRNGKey(0), hp, prior, N_EP)
    lam = np.asarray(m["lam_mean"])
    assert lam[0] == pytest.approx(7.0)  # warm-up episode: the constant
    assert lam[1] != pytest.approx(7.0) and 0 <= lam[1] < 15.0  # then lam_max(1-exp(-C|td|))


def test_learn_step_soft_target_update_arithmetic(setup):
    _env, agent, _prior = setup
    hp = make_hparams(**HP)
    ts = agent.init(jax.random.PRNGKey(0), hp)
    # fill the buffer with random transitions
    k = jax.random.split(jax.random.PRNGKey(1), 4)
    obs = jax.random.normal(k[0], (32, 4))
    u = jax.random.normal(k[1], (32, 1))
    data = replay.Transition(obs, u, u, u, -jnp.ones(32), obs * 0.9, jnp.zeros(32))
    filled = jax.tree.map(lambda store, x: store.at[:32].set(x), ts.buffer.data, data)
    ts = ts.replace(buffer=ts.buffer.replace(data=filled, ptr=jnp.int32(32), size=jnp.int32(32)))
    # make the targets differ from the online networks first
    ts = ts.replace(target_actor=jax.tree.map(lambda x: x + 0.1, ts.target_actor))
    learn = jax.jit(agent.learn)
    new, _, _ = learn(ts, hp, jax.random.PRNGKey(2), jnp.array(True))
    tau = HP["tau"]
    for online, old_t, new_t in [(new.actor, ts.target_actor, new.target_actor),
                                 (new.critic, ts.target_critic, new.target_critic)]:
        expect = jax.tree.map(lambda o, t: tau * o + (1 - tau) * t, online, old_t)
        jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7),
                     new_t, expect)
    assert not jax.tree.all(jax.tree.map(jnp.array_equal, new.critic, ts.critic))
    # a masked update changes nothing
    same, _, _ = learn(ts, hp, jax.random.PRNGKey(2), jnp.array(False))
    assert jax.tree.all(jax.tree.map(jnp.array_equal, same.actor, ts.actor))
    assert jax.tree.all(jax.tree.map(jnp.array_equal, same.critic_opt, ts.critic_opt))


def test_critic_target_bootstraps_through_truncation_not_termination(setup):
    _, agent, _ = setup
    hp = make_hparams(**{**HP, "gamma": 0.5})
    ts = agent.init(jax.random.PRNGKey(0), hp)
    obs = jnp.ones((3, 4))
    act = jnp.zeros((3, 1))
    batch = replay.Transition(obs, act, act, act, jnp.zeros(3), obs, jnp.array([0.0, 1.0, 0.0]))
    q_next = agent.target_value(ts, obs)
    _, q = agent.critic_loss(ts.critic, ts, batch, hp)
    # loss gradient direction reveals the target: recompute the target by hand
    y = 0.5 * q_next * jnp.array([1.0, 0.0, 1.0])
    loss, _ = agent.critic_loss(ts.critic, ts, batch, hp)
    assert float(loss) == pytest.approx(float(jnp.mean((q - y) ** 2)), rel=1e-5)


@pytest.mark.slow
def test_lambda_4_improves_on_the_prior():
    """A few hundred episodes on 2 seeds: the mixed policy beats the prior by the end."""
    env = envs_jax.make("cartpole")
    agent = DDPG(env, DDPGConfig.create(hidden=(64, 64), buffer_size=100_000, batch_size=64),
                 eval_every=0)
    prior = cartpole_prior("hinf")
    hp = hparams(agent.config, **{**HP, "actor_lr": 1e-4, "critic_lr": 1e-3, "tau": 1e-3})
    hp = jax.tree.map(lambda x: jnp.stack([x, x]), hp)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    train = jax.jit(jax.vmap(agent.train, in_axes=(0, 0, None, None)), static_argnums=3)
    _, m = train(keys, hp, prior, 300)
    final = np.asarray(m["improvement"])[:, -50:].mean()
    assert final > 0, f"lambda=4 did not improve on the prior: {final}"


def test_probe_points_are_the_seeded_initial_states_drawn_once_per_env_content():
    from corerl_jax.learners import episode as episode_lib

    env = envs_jax.make("cartpole", masspole=0.11)  # an env no other test draws probes of
    states, obs = episode_lib.probe_points(env, 5)
    keys = jax.random.split(jax.random.PRNGKey(episode_lib.PROBE_SEED), 5)
    np.testing.assert_array_equal(states, jax.vmap(env.sample_initial_state)(keys))
    np.testing.assert_array_equal(obs, jax.vmap(env.observe)(states))
    # an equal env, another learner: the same arrays, neither traced nor compiled again
    again = DDPG(envs_jax.make("cartpole", masspole=0.11), DDPGConfig(), n_probe_states=5)
    assert again.probe_states is states and again.probe_obs is obs
    other = episode_lib.probe_points(envs_jax.make("cartpole", masspole=0.12), 5)[0]
    assert other is not states  # another env's content: drawn again


def _count_env_steps(monkeypatch, env) -> list:
    """Patch ``type(env).step`` to record each call made while tracing."""
    calls, step = [], type(env).step

    def counted(self, *args, **kwargs):
        calls.append(1)
        return step(self, *args, **kwargs)

    monkeypatch.setattr(type(env), "step", counted)
    return calls


def test_an_episode_traces_the_env_step_twice_for_training_the_prior_and_evaluation(
        setup, monkeypatch):
    """PRIOR and EVAL run through one rollout body, TRAIN through its own: the env step
    (about 70 XLA kernels on the racecar) is traced twice per episode program, not three
    times. The PRIOR kind is the standalone prior rollout (to float32 rounding: the shared
    body is fused differently), computes nothing of the learner's, and neither it nor EVAL
    changes the learner's state."""
    from corerl_jax.learners.rollout import EVAL, PRIOR, prior_rollout

    env, agent, prior = setup
    hp = make_hparams(**HP)
    ts = agent.init(jax.random.PRNGKey(4), hp)
    calls = _count_env_steps(monkeypatch, env)
    jax.make_jaxpr(agent.run_episode)(ts, hp, prior, jnp.int32(1))  # an evaluated episode
    assert len(calls) == 2
    monkeypatch.undo()

    x0 = env.sample_initial_state(jax.random.PRNGKey(5))
    keys = jax.random.split(jax.random.PRNGKey(6), env.episode_steps)
    rollout = jax.jit(agent._rollout)  # the kind traced, as in the episode's loop
    for kind in (PRIOR, EVAL):
        after, acc = rollout(ts, hp, prior, x0, keys, jnp.int32(1), jnp.int32(kind))
        for a, b in zip(jax.tree.leaves(after), jax.tree.leaves(ts), strict=True):
            np.testing.assert_array_equal(a, b, err_msg=f"kind {kind} changed the state")
        if kind == PRIOR:
            ret, stats = jax.jit(lambda x: prior_rollout(env, prior, x, agent.low,
                                                         agent.high))(x0)
            np.testing.assert_allclose(acc["ep"]["ret"], ret, rtol=1e-6)
            for name in stats:
                np.testing.assert_allclose(acc["ep"]["stats"][name], stats[name], rtol=1e-6)
            # a PRIOR step skips the learner's action and its TD error (a real branch on
            # the kind): zeros in their place, which only this rollout's unused sums see
            assert float(acc["ep"]["td_abs"]) == 0.0 and float(acc["ep"]["udiff"]) == 0.0
        else:  # the deterministic mixed policy: not the prior's return
            assert float(acc["ep"]["td_abs"]) > 0.0
            assert float(acc["ep"]["ret"]) != float(ret)
